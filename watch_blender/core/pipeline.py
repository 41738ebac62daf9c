"""Video -> Result: the one function the Blender side, the CLI and scripts call.

Stages (each reports progress and honours the cancel token): probe the video, measure the person
and the camera (core.perception), run the bundled network and the analytical decoder
(core.model), and build the Result (core.result). Nothing here touches bpy or writes files.
"""

from __future__ import annotations

import os

from .errors import InputFormatError
from .frames import fov_to_focal
from .import_options import ImportOptions
from .model.model_file import ModelFile
from .model.onnx_runner import WatchRunner
from .model.predict import predict
from .ort_quiet import import_onnxruntime
from .perception import camera_sources
from .perception.camera_motion import CameraMotion
from .perception.frontend import Observations, run_frontend
from .perception.intrinsics import resolve_focal_px
from .perception.video import VideoInfo, probe_video, resolve_frame_range
from .progress import CancelToken, ProgressFn, no_progress, scaled
from .result import Result, result_from_world

_PERCEPTION_SHARE = 0.9  # of the progress bar; the network and decoding take the rest


def focal_from_options(options: ImportOptions, width: int, height: int) -> float | None:
    """The user's focal length in pixels (given directly or as a horizontal FOV), else None."""
    if options.focal_px is not None:
        from .import_options import check_focal_for_width

        return check_focal_for_width(float(options.focal_px), width)
    if options.fov_deg is not None:
        import math

        return fov_to_focal(math.radians(float(options.fov_deg)), width)
    return None


def frame_range_from_options(options: ImportOptions, frame_count: int) -> tuple[int, int]:
    """The import's video frames (start, stop), stop exclusive: the options' frame_start..frame_end
    (None: to the end) clipped to the video's ``frame_count``; VideoError for an empty range.

    The one place a range is decided (observe, and the scene-camera operator, which samples the
    camera over it before the import runs); everything below takes the answer as given.
    """
    end = options.frame_end if options.frame_end is not None else frame_count
    return resolve_frame_range(frame_count, (options.frame_start, end))


def camera_source_from_options(
    options: ImportOptions, num_frames: int, fps: float, focal_px: float, first_frame: int
) -> str | CameraMotion:
    """What run_frontend should use for the camera: 'estimate', 'static' or a CameraMotion."""
    kind = options.camera_motion.upper()
    if kind == "ESTIMATE":
        return "estimate"
    if kind == "STATIC":
        return "static"
    if kind == "GYRO":
        if not options.gyro_csv:
            raise InputFormatError(
                "Camera motion 'gyro' needs a gyro CSV file; choose one or pick 'estimate'."
            )
        return camera_sources.from_gyro_csv(options.gyro_csv, num_frames, fps, focal_px, first_frame)
    if kind == "SCENE_CAMERA":
        if options.camera_rotations_w is None:
            raise InputFormatError(
                "Camera motion 'scene camera' needs a camera; select one or pick 'estimate'."
            )
        R = options.camera_rotations_w
        if len(R) != num_frames:
            raise InputFormatError(
                f"The scene camera was sampled for {len(R)} frames but the video range has {num_frames}; "
                "set the frame range to match the camera's animation."
            )
        return camera_sources.from_camera_rotations(R, focal_px, options.camera_positions_w, "scene_camera")
    raise InputFormatError(
        f"Unknown camera motion source {options.camera_motion!r}; use ESTIMATE, STATIC, GYRO or SCENE_CAMERA."
    )


def observe(
    video_path: str | os.PathLike,
    options: ImportOptions,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    keypoints_file: str | None = None,
    info: VideoInfo | None = None,
) -> Observations:
    """The perception stage with the user's options: focal length, frame range, camera source, person.

    info: the video's probe_video when the caller has it (the import probes the file once); else
    probed here. The frame range and the focal length are decided here and passed down.
    """
    video_path = os.fspath(video_path)
    info = info if info is not None else probe_video(video_path)
    start, stop = frame_range_from_options(options, info.frame_count)
    # the focal length is decided here once: the camera sources and the front end take it as given
    focal = resolve_focal_px(focal_from_options(options, info.width, info.height), info.width, info.height)
    source = camera_source_from_options(options, stop - start, info.fps, focal[0], start)
    return run_frontend(
        video_path,
        frame_range=(start, stop),
        focal=focal,
        camera_source=source,
        keypoints_file=keypoints_file,
        progress=progress,
        cancel=cancel,
        info=info,  # probed once
        person=options.person,
    )


def run_pipeline(
    video_path: str | os.PathLike,
    options: ImportOptions | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    model: ModelFile | str | os.PathLike | None = None,
    keypoints_file: str | None = None,
    info: VideoInfo | None = None,
) -> Result:
    """The whole chain for one video. Raises a core.errors.WatchError subclass on bad input.

    ``info``: the video's probe_video when the caller has it already (addon.api's imports, the
    scene-camera operator), so that an import probes the file once.

    ``options.threads`` (0: all cores) sets OpenCV's threads for the call (restored afterwards) and
    the network's onnxruntime threads when ``model`` is not an opened ModelFile. The Result is a
    function of the video and the options: the same on every run whatever the machine's load, and
    with another thread count the same to float rounding (tests/test_determinism.py).
    """
    options = options or ImportOptions()
    options.validate()
    cancel = cancel or CancelToken()
    import_onnxruntime()  # before anything loads it: no '.ses' file in the temp folder
    threads = int(options.threads or 0)
    if not threads:
        return _run(video_path, options, progress, cancel, model, keypoints_file, info)
    import cv2

    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        return _run(video_path, options, progress, cancel, model, keypoints_file, info)
    finally:
        cv2.setNumThreads(cv_threads)


def _run(
    video_path,
    options: ImportOptions,
    progress: ProgressFn,
    cancel: CancelToken,
    model,
    keypoints_file,
    info: VideoInfo | None,
):
    perception = scaled(progress, 0.0, _PERCEPTION_SHARE)
    obs = observe(video_path, options, perception, cancel, keypoints_file, info)
    cancel.check()
    runner = WatchRunner(model, threads=int(options.threads or 0))
    kwargs = predict(
        obs,
        runner,
        foot_lock=options.foot_lock,
        pin_feet=options.pin_feet,
        fuse=options.camera_fusion,
        progress=scaled(progress, _PERCEPTION_SHARE, 1.0),
        cancel=cancel,
    )
    # the front end's warnings are stored in the Result (its 'warnings' key): a Result read back
    # from its .npz still has them (core.import_warnings.warnings_of)
    result = result_from_world(
        **kwargs, source=os.path.basename(os.fspath(video_path)), warnings=list(obs.warnings)
    )
    progress("done", 1.0)
    return result
