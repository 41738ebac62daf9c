"""File > Import > Video Motion (WATCH), File > Import > WATCH Result (.npz), and cancel.

In the UI the video import runs the pipeline in a worker thread (addon.job_runner) and
polls it from a modal timer, with progress in the window manager's progress bar and the status
bar; Esc cancels and leaves the scene untouched. In background mode the same operator runs
synchronously. The scene is built on the main thread, in one undo step.
"""

from __future__ import annotations

import os
import time

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..addon import api, job_runner, preferences
from ..core import errors, frames
from ..core import import_options as options_mod

VIDEO_GLOB = ";".join("*" + e for e in api.VIDEO_EXTENSIONS)
_TIMER_S = 0.1

FOCAL_ITEMS = [
    (
        "ESTIMATE",
        "Estimate",
        "Estimate the focal length (or use the scene camera's lens with Scene Camera motion)",
    ),
    ("FOV", "Field of View", "Horizontal field of view in degrees"),
    ("FOCAL", "Focal Length (px)", "Focal length in pixels"),
]
CAMERA_ITEMS = [
    ("ESTIMATE", "Estimate", "Measure the camera's motion from the video"),
    ("STATIC", "Static", "The camera does not move"),
    (
        "SCENE_CAMERA",
        "Scene Camera",
        "Use an existing scene camera's animation (scene frame 1 = first imported frame)",
    ),
    ("GYRO", "Gyro CSV", "Camera rotation rates from a gyro CSV file"),
]
PERSON_ITEMS = [
    ("LARGEST", "Largest", "The largest person (with a keypoint file: large, clearly seen, present longest)"),
    ("CENTRAL", "Most Central", "The person nearest the picture's centre on the first frame with anyone"),
    ("INDEX", "By Position", "The N-th person from the left (0 = leftmost) on the first frame with anyone"),
]


def _analyse(path: str, opts: options_mod.ImportOptions, info, progress_fn, cancel):
    """(the video's VideoInfo, its Result): the video probed here unless import_options did (the
    scene camera), then passed down to the pipeline and to the scene, so an import probes it once."""
    from ..core.perception import video

    if info is None:
        info = video.probe_local_video(path, "video file")
    return info, api.analyse_video(path, opts, progress_fn, cancel, info=info)


def person_option(mode: str, index: int) -> str | int:
    """ImportOptions.person from the operator's Person menu and index: 'largest', 'central' or the index."""
    return index if mode == "INDEX" else mode.lower()


def person_menu(person: str | int) -> tuple[str, int]:
    """The operator's (Person menu, index) for an ImportOptions.person value (for its defaults)."""
    from ..core.perception import person_track

    person = person_track.parse_person(person)
    return ("INDEX", person) if isinstance(person, int) else (person.upper(), 0)


DEFAULT_PERSON_MODE, DEFAULT_PERSON_INDEX = person_menu(options_mod.ImportOptions.person)


class _SceneOptions:
    mesh: EnumProperty(name="Mesh", items=preferences.MESH_ITEMS, default=preferences.DEFAULT_MESH)
    collection: StringProperty(
        name="Collection",
        description="Put the import's collection inside this one (empty: the scene collection)",
    )


class WATCH_OT_import_video(bpy.types.Operator, ImportHelper, _SceneOptions):
    """Turn a video of a person into an animated SMPL-X armature and a keyframed camera"""

    bl_idname = "import_scene.watch_video"
    bl_label = "Import Video Motion (WATCH)"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=VIDEO_GLOB, options={"HIDDEN"})
    frame_start: IntProperty(name="First Frame", description="First video frame (0-based)", min=0, default=0)
    frame_end: IntProperty(
        name="End Frame",
        description="Video frame after the last one imported (0: to the end)",
        min=0,
        default=0,
    )
    focal_mode: EnumProperty(name="Focal Length", items=FOCAL_ITEMS, default="ESTIMATE")
    fov_deg: FloatProperty(
        name="Field of View", min=1.0, max=179.0, default=60.0, description="Horizontal, degrees"
    )
    focal_px: FloatProperty(name="Focal (px)", min=1.0, default=1000.0)
    camera_motion: EnumProperty(
        name="Camera Motion", items=CAMERA_ITEMS, default=preferences.DEFAULT_CAMERA_MOTION
    )
    camera_object: StringProperty(name="Camera", description="The scene camera whose animation to use")
    gyro_csv: StringProperty(name="Gyro CSV", subtype="FILE_PATH")
    foot_lock: BoolProperty(
        name="Foot Locking",
        default=preferences.DEFAULT_FOOT_LOCK,
        description="Move the body so that feet the model says are static do not slide",
    )
    pin_feet: BoolProperty(
        name="Pin Feet (Leg IK)",
        default=preferences.DEFAULT_PIN_FEET,
        description="Also bend the legs so planted feet stay still: less sliding, a less exact leg pose",
    )

    camera_fusion: BoolProperty(
        name="Camera Fusion",
        default=preferences.DEFAULT_CAMERA_FUSION,
        description="Solve the body's and the camera's paths with where the video shows the body, so the "
        "body stays on the video (off: the model's trajectory alone, which drifts)",
    )

    person_mode: EnumProperty(
        name="Person",
        items=PERSON_ITEMS,
        default=DEFAULT_PERSON_MODE,
        description="Who is tracked when several people are in view",
    )
    person_index: IntProperty(
        name="Index",
        description="Which person, counted from the left from 0, on the first frame with anyone in view",
        min=0,
        default=DEFAULT_PERSON_INDEX,
    )

    _job = None
    _timer = None
    _opts = None
    _info = None  # the video's VideoInfo: probed once per import (import_options or _analyse)
    _t0 = 0.0

    def draw(self, context):
        lay = self.layout
        lay.use_property_split = True
        col = lay.column(heading="Frames")
        col.prop(self, "frame_start")
        col.prop(self, "frame_end")
        lay.prop(self, "focal_mode")
        if self.focal_mode == "FOV":
            lay.prop(self, "fov_deg")
        elif self.focal_mode == "FOCAL":
            lay.prop(self, "focal_px")
        lay.prop(self, "camera_motion")
        if self.camera_motion == "SCENE_CAMERA":
            lay.prop_search(self, "camera_object", bpy.data, "objects")
        elif self.camera_motion == "GYRO":
            lay.prop(self, "gyro_csv")
        lay.prop(self, "person_mode")
        if self.person_mode == "INDEX":
            lay.prop(self, "person_index")
        lay.prop(self, "mesh")
        lay.prop(self, "foot_lock")
        row = lay.row()
        row.enabled = self.foot_lock
        row.prop(self, "pin_feet")
        lay.prop(self, "camera_fusion")
        lay.prop_search(self, "collection", bpy.data, "collections")

    def invoke(self, context, event):
        self.mesh = preferences.default_mesh()
        self.foot_lock = preferences.default_foot_lock()
        self.pin_feet = preferences.default_pin_feet()
        self.camera_fusion = preferences.default_camera_fusion()
        self.camera_motion = preferences.default_camera_motion()
        if context.scene.camera is not None:
            self.camera_object = context.scene.camera.name
        elif self.camera_motion == "SCENE_CAMERA":
            self.camera_motion = "ESTIMATE"
        return ImportHelper.invoke(self, context, event)

    def import_options(self, context) -> options_mod.ImportOptions:
        """The dialog's options; with the scene camera, its track over the import's frame range
        (the video is probed for it: ``_info``, passed down so that the import probes it once)."""
        self._info = None
        opts = options_mod.ImportOptions(
            frame_start=self.frame_start,
            frame_end=self.frame_end or None,
            focal_px=self.focal_px if self.focal_mode == "FOCAL" else None,
            fov_deg=self.fov_deg if self.focal_mode == "FOV" else None,
            camera_motion=self.camera_motion,
            gyro_csv=bpy.path.abspath(self.gyro_csv) if self.gyro_csv else None,
            mesh=self.mesh,
            smplx_model_path=preferences.smplx_model_path() or None,
            foot_lock=self.foot_lock,
            pin_feet=self.foot_lock and self.pin_feet,
            camera_fusion=self.camera_fusion,
            collection_name=self.collection or None,
            threads=preferences.threads(),
            person=person_option(self.person_mode, self.person_index),
        )
        if self.camera_motion == "SCENE_CAMERA":
            cam = bpy.data.objects.get(self.camera_object)
            if cam is None or cam.type != "CAMERA":
                raise errors.InputFormatError(
                    f"'{self.camera_object}' is not a camera object; pick the scene camera."
                )
            from ..core import pipeline
            from ..core.perception import video

            info = self._info = video.probe_video(self.filepath)
            start, end = pipeline.frame_range_from_options(opts, info.frame_count)
            opts.camera_rotations_w, opts.camera_positions_w = api.scene_camera_track(cam, end - start)
            if opts.focal_px is None and opts.fov_deg is None:
                opts.focal_px = frames.lens_to_focal(cam.data.lens, info.width, cam.data.sensor_width)
        return opts.validate()

    def _build(self, context, analysed):
        video_info, result = analysed
        info = api.import_result(
            result,
            video_path=self.filepath,
            video_info=video_info,
            mesh=self._opts.mesh,
            smplx_model_path=self._opts.smplx_model_path,
            collection_name=self._opts.collection_name,
            camera_source=self._opts.camera_motion,
            seconds_before=time.monotonic() - self._t0,
        )
        for w in info.get("warnings", []):
            self.report({"WARNING"}, f"WATCH: {w}")
        self.report(
            {"INFO"}, f"WATCH: imported {result.num_frames} frames from {os.path.basename(self.filepath)}"
        )

    def execute(self, context):
        self._t0 = time.monotonic()
        try:
            self._opts = self.import_options(context)
            if bpy.app.background or context.window is None:
                printer = job_runner.ProgressPrinter()
                try:
                    analysed = _analyse(self.filepath, self._opts, self._info, printer, None)
                finally:
                    printer.end()
                self._build(context, analysed)
                return {"FINISHED"}
        except errors.WatchError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        path, opts, info = self.filepath, self._opts, self._info
        self._job = job_runner.Job(lambda p, c: _analyse(path, opts, info, p, c)).start()
        job_runner.ACTIVE_JOBS.append(self._job)
        wm = context.window_manager
        self._timer = wm.event_timer_add(_TIMER_S, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        if self._job in job_runner.ACTIVE_JOBS:
            job_runner.ACTIVE_JOBS.remove(self._job)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            self._cleanup(context)
            self.report({"INFO"}, "WATCH: import cancelled; the scene was not changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        state, stage, fraction = self._job.poll()
        pct = int(round(100 * fraction))
        context.window_manager.progress_update(pct)
        if context.workspace is not None:
            context.workspace.status_text_set(f"WATCH: {stage} {pct}%  (Esc to cancel)")
        if state == job_runner.RUNNING:
            return {"PASS_THROUGH"}
        self._cleanup(context)
        if state == job_runner.CANCELLED:
            self.report({"INFO"}, "WATCH: import cancelled; the scene was not changed")
            return {"CANCELLED"}
        if state == job_runner.FAILED:
            err = self._job.error
            msg = (
                str(err) if isinstance(err, errors.WatchError) else f"WATCH failed: {err!r} (see the console)"
            )
            if not isinstance(err, errors.WatchError):
                print(self._job.error_trace)
            self.report({"ERROR"}, msg)
            return {"CANCELLED"}
        try:
            self._build(context, self._job.value)
        except errors.WatchError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
            self._cleanup(context)


class WATCH_OT_import_result(bpy.types.Operator, ImportHelper, _SceneOptions):
    """Build the scene of a WATCH Result file (.npz): armature, camera and video background"""

    bl_idname = "import_scene.watch_result"
    bl_label = "Import WATCH Result (.npz)"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})
    video_path: StringProperty(
        name="Video", subtype="FILE_PATH",
        description="The source video (empty: the Result's source, or a file of that name beside the .npz)",
    )  # fmt: skip

    def draw(self, context):
        lay = self.layout
        lay.use_property_split = True
        lay.prop(self, "video_path")
        lay.prop(self, "mesh")
        lay.prop_search(self, "collection", bpy.data, "collections")

    def invoke(self, context, event):
        self.mesh = preferences.default_mesh()
        return ImportHelper.invoke(self, context, event)

    def execute(self, context):
        try:
            info = api.import_result(
                self.filepath,
                video_path=bpy.path.abspath(self.video_path) if self.video_path else None,
                mesh=self.mesh,
                collection_name=self.collection or None,
            )
        except errors.WatchError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for w in info.get("warnings", []):
            self.report({"WARNING"}, f"WATCH: {w}")
        self.report({"INFO"}, f"WATCH: imported {info['frames']} frames into '{info['collection']}'")
        return {"FINISHED"}


class WATCH_OT_cancel_import(bpy.types.Operator):
    """Cancel the running WATCH import (the scene is left as it was)"""

    bl_idname = "watch.cancel_import"
    bl_label = "Cancel WATCH Import"

    @classmethod
    def poll(cls, context):
        return bool(job_runner.ACTIVE_JOBS)

    def execute(self, context):
        for job in list(job_runner.ACTIVE_JOBS):
            job.cancel()
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(WATCH_OT_import_video.bl_idname, text="Video Motion (WATCH)")
    self.layout.operator(WATCH_OT_import_result.bl_idname, text="WATCH Result (.npz)")


CLASSES = (WATCH_OT_import_video, WATCH_OT_import_result, WATCH_OT_cancel_import)
