"""The options of one video import, shared by the Blender operator, the CLI and the Python API.

A plain dataclass: the Blender side fills it from the operator's properties or from argparse, the
pipeline (core.pipeline.run_pipeline) and the scene builder read it. ``validate()`` names the
first option that is wrong and how to fix it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .errors import InputFormatError, ModelFileError
from .perception.person_track import parse_person

FOV_DEG_RANGE = (5.0, 170.0)  # as core.result.FOV_DEG_RANGE: what Blender's camera lens can match
MIN_FOCAL_PX = 0.5  # 170 degrees on a 16 px image is 0.7 px
MAX_FOCAL_PX = 200_000.0  # 5 degrees on a 16384 px image is 187 000 px


def _is_real(x) -> bool:
    return (
        isinstance(x, int | float | np.floating | np.integer) and not isinstance(x, bool) and np.isfinite(x)
    )


def check_focal_for_width(focal_px: float, width: int) -> float:
    """focal_px if its horizontal field of view on a ``width`` px image is within FOV_DEG_RANGE."""
    import math

    fov = math.degrees(2 * math.atan(width / (2 * focal_px)))
    lo, hi = FOV_DEG_RANGE
    if not (lo <= fov <= hi):
        raise InputFormatError(
            f"A focal length of {focal_px:g} px on this {width} px wide video is a {fov:.3g} degree field of view; "
            f"it must be {lo:g}..{hi:g} degrees ({width / 2 / math.tan(math.radians(hi) / 2):.4g}.."
            f"{width / 2 / math.tan(math.radians(lo) / 2):.4g} px). Check --focal, or give --fov."
        )
    return float(focal_px)


CAMERA_MOTION_MODES = ("ESTIMATE", "STATIC", "SCENE_CAMERA", "GYRO")
MESH_MODES = ("NONE", "DEFAULT", "SMPLX")


@dataclass
class ImportOptions:
    """What the user chose for one import.

    Frames are video frame numbers, 0-based, as a half-open range like a Python slice:
    ``frame_start=100, frame_end=200`` imports video frames 100..199 (``frame_end=None``: to the end).
    The focal length is ``focal_px`` if given, else from ``fov_deg`` (horizontal field of view),
    else estimated. ``camera_motion``:

    - ``ESTIMATE``: measure the camera's motion from the video.
    - ``STATIC``: the camera does not move.
    - ``SCENE_CAMERA``: the camera poses are given in ``camera_rotations_w`` (T, 3, 3) camera-to-W
      and ``camera_positions_w`` (T, 3), one per imported frame (the Blender side samples an existing
      scene camera's animation into these with core.frames.camera_blender_to_w).
    - ``GYRO``: camera rotation rates from ``gyro_csv``.

    ``mesh``: ``NONE`` (armature only), ``DEFAULT`` (the bundled CC0 body), ``SMPLX`` (the user's
    SMPL-X model file ``smplx_model_path``). ``collection_name`` None: a new collection named after
    the video. ``foot_lock``: the pelvis moved so that feet the model calls static do not slide;
    ``pin_feet`` (with it): the legs also bent by IK so planted feet stay still (core.model.foot_lock).
    ``camera_fusion``: the body's and the camera's paths solved together with where the picture puts
    the body in the camera (core.model.trajectory_fusion), so the body stays on the video plate; off:
    the paper's soft decoding alone.

    ``keypoints_file``: 2D keypoints from another detector (core.perception.keypoint_files) used
    instead of BlazePose. ``model_path``: a WATCH ONNX model other than the bundled one.
    ``person``: who is tracked when several people are in view (core.perception.person_track):
    ``"largest"``, ``"central"`` (nearest the picture's centre) or an index k >= 0 (int or digit
    string: the k-th person from the left, 0 = leftmost, on the first frame with anyone in view).
    ``threads``: CPU threads for onnxruntime and OpenCV (0: their defaults, all cores).
    """

    frame_start: int = 0
    frame_end: int | None = None
    focal_px: float | None = None
    fov_deg: float | None = None
    camera_motion: str = "ESTIMATE"
    gyro_csv: str | None = None
    camera_rotations_w: np.ndarray | None = field(default=None, repr=False)
    camera_positions_w: np.ndarray | None = field(default=None, repr=False)
    mesh: str = "DEFAULT"
    smplx_model_path: str | None = None
    foot_lock: bool = True
    pin_feet: bool = False
    camera_fusion: bool = True
    collection_name: str | None = None
    keypoints_file: str | None = None
    model_path: str | None = None
    person: str | int = "largest"
    threads: int = 0

    def validate(self) -> ImportOptions:
        """Raise InputFormatError naming the first wrong option; return self when all are fine."""
        if self.frame_start < 0:
            raise InputFormatError(
                f"frame_start must be >= 0 (a 0-based video frame), got {self.frame_start}."
            )
        if self.frame_end is not None and self.frame_end <= self.frame_start:
            raise InputFormatError(
                f"The frame range {self.frame_start}:{self.frame_end} is empty; the end must be after the start."
            )
        lo, hi = FOV_DEG_RANGE
        if self.focal_px is not None and not (
            _is_real(self.focal_px) and MIN_FOCAL_PX <= self.focal_px <= MAX_FOCAL_PX
        ):
            raise InputFormatError(
                f"focal_px must be a focal length in pixels that gives a {lo:g}..{hi:g} degree field of view "
                f"(at most {MAX_FOCAL_PX:g}, at least {MIN_FOCAL_PX:g} px), got {self.focal_px}. Give the "
                "field of view instead (--fov), or leave both empty to estimate it."
            )
        if self.fov_deg is not None and not (_is_real(self.fov_deg) and lo <= self.fov_deg <= hi):
            raise InputFormatError(
                f"fov_deg must be a horizontal field of view between {lo:g} and {hi:g} degrees, got "
                f"{self.fov_deg}; Blender's camera cannot match a wider or narrower one."
            )
        if self.camera_motion not in CAMERA_MOTION_MODES:
            raise InputFormatError(
                f"camera_motion '{self.camera_motion}' is unknown; use one of {', '.join(CAMERA_MOTION_MODES)}."
            )
        if self.camera_motion == "GYRO" and not (self.gyro_csv and os.path.isfile(self.gyro_csv)):
            raise InputFormatError(
                f"camera_motion GYRO needs a gyro CSV file; '{self.gyro_csv}' was not found. "
                "Give its path, or choose another camera motion source."
            )
        if self.camera_motion == "GYRO":
            from .perception.camera_sources import read_gyro_csv

            read_gyro_csv(self.gyro_csv)  # a bad file fails now, before the video is read
        if self.camera_motion == "SCENE_CAMERA":
            R, c = self.camera_rotations_w, self.camera_positions_w
            if R is None or c is None:
                raise InputFormatError(
                    "camera_motion SCENE_CAMERA needs the scene camera's poses; pick a scene with an animated camera."
                )
            R, c = np.asarray(R), np.asarray(c)
            if R.ndim != 3 or R.shape[1:] != (3, 3) or c.shape != (R.shape[0], 3):
                raise InputFormatError(
                    f"scene camera poses must be (T,3,3) rotations and (T,3) positions, got {R.shape} and {c.shape}."
                )
        if self.mesh not in MESH_MODES:
            raise InputFormatError(f"mesh '{self.mesh}' is unknown; use one of {', '.join(MESH_MODES)}.")
        if self.mesh == "SMPLX" and not (self.smplx_model_path and os.path.isfile(self.smplx_model_path)):
            raise InputFormatError(
                f"mesh SMPLX needs an SMPL-X model file (.npz); '{self.smplx_model_path}' was not found. "
                "Set it in the add-on preferences (or pass --smplx-model), or choose the default body."
            )
        if self.keypoints_file is not None and not os.path.isfile(self.keypoints_file):
            raise InputFormatError(
                f"The keypoint file '{self.keypoints_file}' was not found. Give its path, or leave it empty "
                "to detect keypoints in the video."
            )
        if self.model_path is not None and not os.path.isfile(self.model_path):
            raise ModelFileError(
                f"The WATCH model file '{self.model_path}' was not found. Give its path, or leave it empty "
                "for the bundled model."
            )
        parse_person(self.person)  # InputFormatError naming the allowed values
        if not (isinstance(self.threads, int | np.integer) and 0 <= self.threads <= 1024):
            raise InputFormatError(
                f"threads must be a whole number >= 0 (0: all cores), got {self.threads!r}."
            )
        return self

    def with_changes(self, **changes) -> ImportOptions:
        """A copy with some options changed (unknown names raise TypeError)."""
        return replace(self, **changes)

    @classmethod
    def from_kwargs(cls, **kwargs) -> ImportOptions:
        """Build from keyword options, naming any unknown option (for the Python API)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise InputFormatError(
                f"Unknown import option(s): {', '.join(unknown)}. Known options: {', '.join(sorted(known))}."
            )
        return cls(**kwargs)
