"""Build the Blender scene of one Result: armature, animation, camera, video background, properties.

Thin by design: every array comes from core (core.blender_pose, core.frames); this module only
writes them into Blender. Everything created is tracked, and any error (or a cancel) removes it
all and restores the scene settings, so a failed import leaves the file as it was.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import bpy
import numpy as np

from ..core import blender_pose, errors, frames, geometry, progress, skeleton
from ..core import result as result_io
from . import body_mesh
from .animation_keys import ActionWriter

if TYPE_CHECKING:  # the video reader (OpenCV) is loaded when an import needs it, not with the add-on
    from ..core.perception.video import VideoInfo

SENSOR_WIDTH_MM = frames.DEFAULT_SENSOR_WIDTH_MM
PROP_CONFIDENCE = "watch_confidence"
PROP_CONTACT_PREFIX = "watch_contact_"
_IDENTITY_TOL = 1e-8  # radians: a joint this still over the whole clip gets no keys (it stays at rest)


@dataclass
class BuiltScene:
    """What one import made (names are Blender's, which may have a .001 suffix)."""

    collection: bpy.types.Collection
    armature: bpy.types.Object
    camera: bpy.types.Object
    clip: bpy.types.MovieClip | None = None
    body: bpy.types.Object | None = None
    backdrop: bpy.types.Object | None = None
    frame_start: int = 1
    frame_end: int = 1

    def summary(self) -> dict:
        return {
            "collection": self.collection.name,
            "armature": self.armature.name,
            "camera": self.camera.name,
            "clip": self.clip.name if self.clip else None,
            "body": self.body.name if self.body else None,
            "frame_start": self.frame_start,
            "frame_end": self.frame_end,
        }


@dataclass
class _Tracker:
    """Every data-block an import created, so that a failure can remove them all."""

    ids: list = field(default_factory=list)

    def __call__(self, id_block):
        self.ids.append(id_block)
        return id_block

    def remove_all(self) -> None:
        alive = []
        for i in self.ids:
            try:
                i.name  # noqa: B018  (raises ReferenceError for a removed block)
                alive.append(i)
            except ReferenceError:
                pass
        if alive:
            bpy.data.batch_remove(alive)
        self.ids.clear()


_SCENE_SETTINGS = (
    "render.fps", "render.fps_base", "frame_start", "frame_end", "frame_current", "render.resolution_x",
    "render.resolution_y", "render.resolution_percentage", "render.pixel_aspect_x", "render.pixel_aspect_y",
    "camera",
)  # fmt: skip


def _get(obj, path):
    for p in path.split("."):
        obj = getattr(obj, p)
    return obj


def _set(obj, path, value):
    *head, last = path.split(".")
    for p in head:
        obj = getattr(obj, p)
    setattr(obj, last, value)


def video_stem(result: result_io.Result) -> str:
    stem = os.path.splitext(os.path.basename(result.source or "watch"))[0]
    return stem or "watch"


def resolve_video(
    result: result_io.Result,
    video_path: str | None,
    result_path: str | None = None,
    info: VideoInfo | None = None,
) -> str | None:
    """The video file behind a Result: the given path (it must be a local video file: VideoError
    otherwise), else ``source`` if it is one, else a file of that name beside the Result file; None
    when none is found (the scene is built without a plate). A ``source`` is untrusted (it comes
    from the file): it is used only if it is an existing regular local file that decodes as video,
    never a network (UNC) path or URL (core.safe_paths).

    info: video_path's probe (core.perception.video.probe_local_video) when the import has it: the file
    decoded already, so it is only checked to be a local file, not probed a second time.
    """
    from ..core import safe_paths as safe
    from ..core.perception import video

    if video_path:
        path = safe.check_local_file(video_path, "video", errors.VideoError)  # no UNC path or URL
        if info is not None and os.path.abspath(info.path) == path:
            return path
        return video.check_local_video(path)
    beside = None
    if result_path and result.source and not safe.is_remote_path(result.source):
        name = os.path.basename(result.source.replace("\\", "/"))
        beside = os.path.join(os.path.dirname(os.path.abspath(result_path)), name)
    for cand in (result.source, beside):
        found = video.local_video_or_none(cand)
        if found:
            return found
    return None


def body_rest_joints(result: result_io.Result, mesh: str, smplx_model_path: str | None):
    """The skeleton the scene is built on, and the body mesh arrays when a mesh is wanted."""
    if mesh == "SMPLX":
        body = body_mesh.smplx_body_arrays(smplx_model_path, result.betas)
        return body.rest_joints, body
    if mesh == "DEFAULT":
        body = body_mesh.default_body_arrays(result.body_scale)
        return body.rest_joints, body
    from ..core import default_body

    rest = default_body.default_rest_joints() * float(result.body_scale)
    return rest, None


def _object_mode() -> None:
    if bpy.context.mode != "OBJECT" and bpy.context.view_layer.objects.active is not None:
        bpy.ops.object.mode_set(mode="OBJECT")


def _build_armature(name, rest_joints, collection, track) -> bpy.types.Object:
    heads, tails, rest = blender_pose.armature_layout(rest_joints)
    arm = track(bpy.data.armatures.new(name))
    arm.display_type = "OCTAHEDRAL"
    obj = track(bpy.data.objects.new(name, arm))
    collection.objects.link(obj)
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    _object_mode()
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        from mathutils import Matrix

        root = arm.edit_bones.new(blender_pose.ROOT_BONE)
        root.head, root.tail = (0.0, 0.0, 0.0), (0.0, 0.0, blender_pose.ROOT_BONE_LENGTH)
        root.roll = 0.0
        bones = []
        for j, n in enumerate(skeleton.JOINT_NAMES):
            eb = arm.edit_bones.new(n)
            eb.head, eb.tail = heads[j].tolist(), tails[j].tolist()
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = rest[j], heads[j]
            eb.matrix = Matrix(m.tolist())  # sets the roll; keeps head and length
            eb.use_connect = False
            eb.parent = root if j == 0 else bones[skeleton.PARENTS[j]]
            bones.append(eb)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = prev_active
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return obj


def _bone_rest(obj) -> tuple[np.ndarray, np.ndarray]:
    """Rest matrices (J,3,3) and heads (J,3) of the joint bones as Blender stores them."""
    bones = obj.data.bones
    mats = np.array([np.array(bones[n].matrix_local)[:3, :3] for n in skeleton.JOINT_NAMES])
    heads = np.array([np.array(bones[n].head_local) for n in skeleton.JOINT_NAMES])
    return mats, heads


def _moving_joints(result) -> np.ndarray:
    """Indices of joint 0 and of the joints that leave rest at some frame (the angle of an
    axis-angle rotation is its norm), so that still joints (often 33 of 55) cost no memory."""
    aa = result.poses.reshape(result.num_frames, skeleton.NUM_JOINTS, 3)[:, 1:]
    moving = np.linalg.norm(aa, axis=-1).max(axis=0) >= _IDENTITY_TOL
    return np.concatenate([[0], 1 + np.flatnonzero(moving)])


def _animate_armature(obj, result, scene_frames, rest_mats, rest_heads, legacy, track) -> None:
    joints = _moving_joints(result)
    local = geometry.axis_angle_to_matrix(result.poses.reshape(result.num_frames, -1, 3)[:, joints])
    local[:, 0] = result.R_hw
    quats = blender_pose.pose_bone_rotations(local, rest_mats[joints])
    del local
    loc = blender_pose.pelvis_locations(result.pelvis_w, rest_heads[0], rest_mats[0])
    writer = ActionWriter(obj, f"{obj.name} Action", legacy=legacy)
    track(writer.action)
    pelvis = skeleton.JOINT_NAMES[0]
    writer.write_array(f'pose.bones["{pelvis}"].location', scene_frames, loc, group=pelvis)
    for k, j in enumerate(joints):
        n = skeleton.JOINT_NAMES[j]
        writer.write_array(f'pose.bones["{n}"].rotation_quaternion', scene_frames, quats[:, k], group=n)
    _animate_properties(obj, writer, result, scene_frames)


def _animate_properties(obj, writer, result, scene_frames) -> None:
    channels = {PROP_CONTACT_PREFIX + n: result.contact[:, k] for k, n in enumerate(result_io.CONTACT_NAMES)}
    channels[PROP_CONFIDENCE] = result.confidence()
    for prop, values in channels.items():
        obj[prop] = float(values[0])
        ui = obj.id_properties_ui(prop)
        ui.update(min=0.0, max=1.0, soft_min=0.0, soft_max=1.0, description=_PROP_DESCRIPTIONS.get(prop, ""))
        writer.write(f'["{prop}"]', 0, scene_frames, values, group="WATCH")
    obj["watch_source"] = result.source
    obj["watch_result_version"] = int(result.version)
    obj["watch_body_scale"] = float(result.body_scale)
    obj["watch_video_frame_start"] = int(result.frame_index[0])


_PROP_DESCRIPTIONS = {
    PROP_CONFIDENCE: "Mean 2D keypoint confidence of the frame (0 where no person was seen)",
    **{PROP_CONTACT_PREFIX + n: f"Probability that the {n.replace('_', ' ')} is static (in contact)"
       for n in result_io.CONTACT_NAMES},
}  # fmt: skip


def add_camera(
    name: str,
    focal_px: float,
    image_width: int,
    cam_R: np.ndarray,
    cam_t: np.ndarray,
    scene_frames: np.ndarray,
    collection: bpy.types.Collection,
    *,
    clip_end: float = 1000.0,
    legacy: bool | None = None,
    track: Callable = lambda id_block: id_block,
) -> bpy.types.Object:
    """A camera object in ``collection`` that films like the W camera ``cam_R (T, 3, 3)``
    (camera-to-W, OpenCV axes), ``cam_t (T, 3)``, keyed at ``scene_frames (T,)``.

    Its lens shows ``focal_px`` over ``image_width`` pixels (horizontal sensor fit, SENSOR_WIDTH_MM),
    so a render at that width has the pinhole the arrays describe. The one camera construction:
    imports and the training renderers (training/render) both call it. ``track`` receives every
    data-block made (build_scene's undo list).
    """
    cam = track(bpy.data.cameras.new(name))
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = SENSOR_WIDTH_MM
    cam.lens = frames.focal_to_lens(focal_px, int(image_width), SENSOR_WIDTH_MM)
    cam.clip_start = 0.05
    cam.clip_end = float(clip_end)
    obj = track(bpy.data.objects.new(name, cam))
    collection.objects.link(obj)
    obj.rotation_mode = "QUATERNION"
    R_obj, loc = frames.camera_w_to_blender(cam_R, cam_t)
    q = geometry.quat_continuous(geometry.matrix_to_quat(R_obj), axis=0)
    obj.location, obj.rotation_quaternion = loc[0].tolist(), q[0].tolist()
    writer = ActionWriter(obj, f"{name} Action", legacy=legacy)
    track(writer.action)
    writer.write_array("location", scene_frames, loc, group="Object Transforms")
    writer.write_array("rotation_quaternion", scene_frames, q, group="Object Transforms")
    return obj


def _build_camera(name, result, collection, scene_frames, legacy, track) -> bpy.types.Object:
    depth = float(np.max(result.transl_c[:, 2])) if result.num_frames else 10.0
    return add_camera(
        name,
        result.focal_px,
        int(result.image_size[0]),
        result.cam_R,
        result.cam_t,
        scene_frames,
        collection,
        clip_end=max(1000.0, 4.0 * depth),
        legacy=legacy,
        track=track,
    )


def _add_background(camera_obj, video_path, result, track) -> bpy.types.MovieClip:
    try:
        clip = track(bpy.data.movieclips.load(video_path, check_existing=False))
    except RuntimeError as e:
        raise errors.VideoError(
            f"Blender could not open the video '{video_path}' as a movie clip: {e}"
        ) from e
    # scene frame 1 shows video frame frame_index[0] (clip frames count from 1)
    clip.frame_start = 1 - int(result.frame_index[0])
    cam = camera_obj.data
    cam.show_background_images = True
    bg = cam.background_images.new()
    bg.source = "MOVIE_CLIP"
    bg.clip = clip
    bg.alpha = 1.0
    bg.frame_method = "FIT"
    return clip


def _add_backdrop(camera_obj, video_path, result, collection, track) -> bpy.types.Object:
    """A plane parented to the camera that fills its view with the video, for renders (camera
    background images are viewport-only). Workbench shows it with color_type 'TEXTURE'."""
    name = f"{camera_obj.name} Backdrop"
    W, H = (float(v) for v in result.image_size)
    depth = max(5.0, 2.0 * float(np.max(result.transl_c[:, 2])) + 2.0)
    w, h = depth * W / result.focal_px, depth * H / result.focal_px
    mesh = track(bpy.data.meshes.new(name))
    mesh.from_pydata(
        [(-w / 2, -h / 2, -depth), (w / 2, -h / 2, -depth), (w / 2, h / 2, -depth), (-w / 2, h / 2, -depth)],
        [],
        [(0, 1, 2, 3)],
    )
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    image = track(bpy.data.images.load(video_path, check_existing=False))
    image.source = "MOVIE"
    mat = track(bpy.data.materials.new(name))
    if bpy.app.version < (5, 0, 0):  # 5.0 materials always use nodes (the flag is deprecated)
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    iu = tex.image_user
    iu.frame_duration = max(1, int(result.frame_index[-1] - result.frame_index[0] + 1))
    iu.frame_start = 1
    iu.frame_offset = int(result.frame_index[0])
    iu.use_auto_refresh = True
    nodes.active = tex
    bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is not None:
        mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    mesh.materials.append(mat)
    obj = track(bpy.data.objects.new(name, mesh))
    collection.objects.link(obj)
    obj.parent = camera_obj
    obj.hide_select = True
    obj.hide_viewport = True  # the camera's background image shows the video in the viewport
    return obj


def build_scene(
    result: result_io.Result,
    *,
    video_path: str | None = None,
    mesh: str = "NONE",
    smplx_model_path: str | None = None,
    parent_collection: str | None = None,
    backdrop: bool = False,
    legacy_actions: bool | None = None,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
    after_build: Callable[[BuiltScene], None] | None = None,
) -> BuiltScene:
    """Build the scene of ``result`` in the current scene; on any error remove all it made and re-raise.

    video_path: the source video for the camera background (None: no background). mesh: 'NONE',
    'DEFAULT' or 'SMPLX' (with ``smplx_model_path``). parent_collection: the name of a collection
    to put the import's collection in (created under the scene collection if absent).
    backdrop: also add a render-visible plane with the video behind the body (for previews).
    after_build: called with the finished BuiltScene inside the same guard (summary, exports), so
    that its failure, too, leaves the file as it was.
    """
    result.validate()
    if mesh not in ("NONE", "DEFAULT", "SMPLX"):
        raise errors.InputFormatError(f"mesh '{mesh}' is unknown; use NONE, DEFAULT or SMPLX.")
    if backdrop and video_path is None:
        raise errors.InputFormatError("A backdrop needs the source video; give its path.")
    scene = bpy.context.scene
    saved = {k: _get(scene, k) for k in _SCENE_SETTINGS}
    track = _Tracker()
    check = cancel.check if cancel is not None else (lambda: None)
    try:
        progress_fn("scene", 0.0)
        rest_joints, body = body_rest_joints(result, mesh, smplx_model_path)
        stem = video_stem(result)
        parent = scene.collection
        if parent_collection:
            parent = bpy.data.collections.get(parent_collection)
            if parent is None:
                parent = track(bpy.data.collections.new(parent_collection))
                scene.collection.children.link(parent)
        coll = track(bpy.data.collections.new(stem))
        parent.children.link(coll)
        check()

        arm_obj = _build_armature(f"{stem} SMPL-X", rest_joints, coll, track)
        rest_mats, rest_heads = _bone_rest(arm_obj)
        scene_frames = 1.0 + (result.frame_index - result.frame_index[0]).astype(np.float64)
        progress_fn("scene", 0.2)
        check()
        _animate_armature(arm_obj, result, scene_frames, rest_mats, rest_heads, legacy_actions, track)
        progress_fn("scene", 0.6)
        check()
        cam_obj = _build_camera(f"{stem} Camera", result, coll, scene_frames, legacy_actions, track)
        built = BuiltScene(coll, arm_obj, cam_obj, frame_start=1, frame_end=int(scene_frames[-1]))
        if video_path is not None:
            built.clip = _add_background(cam_obj, video_path, result, track)
        progress_fn("scene", 0.7)
        check()
        if body is not None:
            built.body = body_mesh.add_body_mesh(f"{stem} Body", body, arm_obj, coll, track)
        if backdrop:
            built.backdrop = _add_backdrop(cam_obj, video_path, result, coll, track)
        progress_fn("scene", 0.9)
        check()

        fps, fps_base = blender_pose.blender_fps(result.fps)
        scene.render.fps, scene.render.fps_base = fps, fps_base
        scene.render.resolution_x, scene.render.resolution_y = (int(v) for v in result.image_size)
        scene.render.resolution_percentage = 100
        scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
        scene.frame_start, scene.frame_end = built.frame_start, built.frame_end
        scene.camera = cam_obj
        scene.frame_set(built.frame_start)
        if after_build is not None:
            after_build(built)
        progress_fn("scene", 1.0)
        check()
        return built
    except BaseException:
        try:
            _object_mode()
        except RuntimeError:
            pass
        track.remove_all()
        for k, v in saved.items():
            try:
                _set(scene, k, v)
            except (ReferenceError, AttributeError, TypeError):
                pass
        raise
