"""Simulated training windows for the WATCH network (numpy; torch only in torch_dataset).

A window is what the network would see while a camera films a mocap clip: noisy 2D keypoints and
boxes, the gyro / VO / lm3d cues, and the ground truth of every output (core.window_spec). See
docs/SIMULATION.md.
"""

from .augment import augment_motion, cut_window, mirror_motion, rotate_heading, scale_body
from .cameras import CAMERA_KIND_NAMES, CameraTrack, Intrinsics, sample_camera, sample_intrinsics
from .config import SimConfig
from .motion import Motion, MotionClip
from .targets import CONTACT_JOINTS, CONTACT_MIRROR, build_targets, contact_labels
from .windows import (
    ClipPool,
    collate_windows,
    film_motion,
    sample_window,
    simulate_window,
    window_for_seed,
    window_keys,
)

__all__ = [
    "CAMERA_KIND_NAMES",
    "CONTACT_JOINTS",
    "CONTACT_MIRROR",
    "CameraTrack",
    "ClipPool",
    "Intrinsics",
    "Motion",
    "MotionClip",
    "SimConfig",
    "augment_motion",
    "build_targets",
    "collate_windows",
    "contact_labels",
    "cut_window",
    "mirror_motion",
    "rotate_heading",
    "sample_camera",
    "sample_intrinsics",
    "sample_window",
    "scale_body",
    "simulate_window",
    "film_motion",
    "window_for_seed",
    "window_keys",
]
