"""Add-on preferences: the user's SMPL-X model file, import defaults, CPU threads, first-run checks.

The preferences live under the add-on's module name (the extension's package, e.g.
``bl_ext.user_default.watch_blender``); when the package is used outside an installed add-on
(tests, ``python -m watch_blender``) there are none and the getters return defaults.

The SMPL-X file is checked when it is chosen (core.body_model.load_smplx_model): the result is
kept in ``smplx_status`` and shown under the path, so a wrong file (SMPL, SMPL+H, a renamed
archive) is told at once rather than at the next import.
"""

from __future__ import annotations

import importlib.util
import os

import bpy

from ..core import import_options

# addon's parent package is the add-on: watch_blender in tests, bl_ext.<repo>.watch_blender installed
ADDON_NAME = __package__.rpartition(".")[0]

MESH_ITEMS = [
    ("NONE", "None", "Armature only"),
    ("DEFAULT", "Default Body", "The bundled CC0 body mesh, skinned to the armature"),
    ("SMPLX", "SMPL-X", "An SMPL-X body from the model file set in the preferences"),
]
# the one set of defaults (core.import_options.ImportOptions): preferences, operators, CLI and API read it
_DEFAULTS = import_options.ImportOptions
DEFAULT_MESH = _DEFAULTS.mesh
DEFAULT_CAMERA_MOTION = _DEFAULTS.camera_motion
DEFAULT_FOOT_LOCK = _DEFAULTS.foot_lock
DEFAULT_PIN_FEET = _DEFAULTS.pin_feet
DEFAULT_CAMERA_FUSION = _DEFAULTS.camera_fusion
# GYRO is left out: it needs a CSV recorded with each video, so it is never a sensible default
DEFAULT_CAMERA_ITEMS = [
    ("ESTIMATE", "Estimate", "Measure the camera's motion from the video"),
    ("STATIC", "Static", "The camera does not move (tripod)"),
    ("SCENE_CAMERA", "Scene Camera", "Use the scene camera's animation"),
]
OK_PREFIX = "OK: "


def check_smplx_file(path: str) -> str:
    """'' for no file, 'OK: ...' for a valid SMPL-X model, else the error message (what and how to fix)."""
    if not path:
        return ""
    path = bpy.path.abspath(path)
    if not os.path.isfile(path):
        return f"SMPL-X model file not found: '{path}'. Choose SMPLX_NEUTRAL.npz (or MALE/FEMALE) from smpl-x.is.tue.mpg.de."
    from ..core import body_model, errors

    try:
        model = body_model.load_smplx_model(path)
    except errors.ModelFileError as e:
        return str(e)
    return f"{OK_PREFIX}SMPL-X model with {model.v_template.shape[0]} vertices"


def _smplx_changed(self, context) -> None:
    self.smplx_status = check_smplx_file(self.smplx_model_path)


def first_run_checks() -> list[tuple[bool, str]]:
    """(ok, message) for what an import needs: the bundled network and the keypoint detector."""
    from ..core.model import model_file

    model = model_file.DEFAULT_MODEL
    checks = [
        (os.path.isfile(model), "WATCH network found" if os.path.isfile(model)
         else f"The bundled WATCH network is missing ({os.path.basename(model)}): reinstall the add-on"),
        (importlib.util.find_spec("mediapipe") is not None, "MediaPipe keypoint detector found"
         if importlib.util.find_spec("mediapipe") is not None
         else "MediaPipe is not installed: videos need a keypoint file, or install the add-on's wheels"),
    ]  # fmt: skip
    return checks


class WATCH_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_NAME

    smplx_model_path: bpy.props.StringProperty(
        name="SMPL-X Model File",
        description="Your SMPL-X model (.npz, e.g. SMPLX_NEUTRAL.npz from smpl-x.is.tue.mpg.de). Not bundled: "
        "its licence does not allow it",
        subtype="FILE_PATH",
        default="",
        update=_smplx_changed,
    )
    smplx_status: bpy.props.StringProperty(
        name="SMPL-X Check", description="What the last check of the SMPL-X file found", default=""
    )
    default_mesh: bpy.props.EnumProperty(name="Default Mesh", items=MESH_ITEMS, default=DEFAULT_MESH)
    default_camera_motion: bpy.props.EnumProperty(
        name="Default Camera Source", items=DEFAULT_CAMERA_ITEMS, default=DEFAULT_CAMERA_MOTION
    )
    default_foot_lock: bpy.props.BoolProperty(
        name="Foot Locking",
        description="Move the body so that feet the model says are static do not slide",
        default=DEFAULT_FOOT_LOCK,
    )
    default_pin_feet: bpy.props.BoolProperty(
        name="Pin Feet (Leg IK)",
        description="Also bend the legs so planted feet stay still: less sliding, a less exact leg pose",
        default=DEFAULT_PIN_FEET,
    )
    default_camera_fusion: bpy.props.BoolProperty(
        name="Camera Fusion",
        description="Solve the body's and the camera's paths with where the video shows the body",
        default=DEFAULT_CAMERA_FUSION,
    )
    threads: bpy.props.IntProperty(
        name="CPU Threads",
        description="Threads for the network (onnxruntime) and video processing (OpenCV); 0 uses all cores",
        min=0,
        max=256,
        default=0,
    )

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "smplx_model_path")
        if self.smplx_status:
            ok = self.smplx_status.startswith(OK_PREFIX)
            col.label(text=self.smplx_status, icon="CHECKMARK" if ok else "ERROR")
        col.prop(self, "default_mesh")
        col.prop(self, "default_camera_motion")
        col.prop(self, "default_foot_lock")
        col.prop(self, "default_pin_feet")
        col.prop(self, "default_camera_fusion")
        col.prop(self, "threads")
        box = self.layout.box()
        for ok, text in first_run_checks():
            box.label(text=text, icon="CHECKMARK" if ok else "ERROR")


def get() -> WATCH_AddonPreferences | None:
    addon = bpy.context.preferences.addons.get(ADDON_NAME)
    return addon.preferences if addon is not None else None


def smplx_model_path() -> str:
    prefs = get()
    return bpy.path.abspath(prefs.smplx_model_path) if prefs and prefs.smplx_model_path else ""


def default_mesh() -> str:
    prefs = get()
    return prefs.default_mesh if prefs else DEFAULT_MESH


def default_camera_motion() -> str:
    prefs = get()
    return prefs.default_camera_motion if prefs else DEFAULT_CAMERA_MOTION


def default_foot_lock() -> bool:
    prefs = get()
    return bool(prefs.default_foot_lock) if prefs else DEFAULT_FOOT_LOCK


def default_pin_feet() -> bool:
    prefs = get()
    return bool(prefs.default_pin_feet) if prefs else DEFAULT_PIN_FEET


def threads() -> int:
    prefs = get()
    return int(prefs.threads) if prefs else 0


CLASSES = (WATCH_AddonPreferences,)


def default_camera_fusion() -> bool:
    prefs = get()
    return bool(prefs.default_camera_fusion) if prefs else DEFAULT_CAMERA_FUSION
