"""The 21 keypoints (DESIGN.md: COCO-17 order, then heels and toes) and where they sit on the body.

Each keypoint is rigidly attached to one SMPL-X joint (``KEYPOINT_PARENT``) at an offset in that
joint's local frame (``KEYPOINT_OFFSET``, metres at the default body's size). The offsets were taken
from the default body mesh at rest (scripts/build_default_body.py): surface points where a 2D
detector (MediaPipe BlazePose mapped to COCO) puts them: nose tip, centre of the eyelid opening,
centre of the ear, back of the heel, tip of the foot. Shoulders, elbows, wrists, hips, knees and
ankles are the joints themselves. Every parent is a body joint (< 22), so 22 joints suffice.
"""

from __future__ import annotations

import numpy as np

from .skeleton import JOINT_INDEX, NUM_BODY_JOINTS

KEYPOINT_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_toe", "right_toe",
)  # fmt: skip
NUM_KEYPOINTS = len(KEYPOINT_NAMES)
KEYPOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

_PARENT_NAME = {
    "nose": "head", "left_eye": "head", "right_eye": "head", "left_ear": "head", "right_ear": "head",
    "left_heel": "left_ankle", "right_heel": "right_ankle", "left_toe": "left_foot", "right_toe": "right_foot",
}  # fmt: skip
KEYPOINT_PARENT: np.ndarray = np.array(
    [JOINT_INDEX[_PARENT_NAME.get(n, n)] for n in KEYPOINT_NAMES], dtype=np.int64
)


def _swap_side(name: str) -> str:
    return name.replace("left", "@").replace("right", "left").replace("@", "right")


HIPS: tuple[int, int] = (KEYPOINT_INDEX["left_hip"], KEYPOINT_INDEX["right_hip"])


def hip_centred(kp: np.ndarray) -> np.ndarray:
    """Keypoints (..., 21, D) less their hips' midpoint: the origin of a 3D-landmark detector's
    output (BlazePose's world landmarks, the front end's lm3d), and of the 2D offsets whose
    articulation the simulation shrinks (D = 2 pixels, 3 metres)."""
    kp = np.asarray(kp, dtype=np.float64)
    return kp - kp[..., list(HIPS), :].mean(axis=-2, keepdims=True)


# keypoint index -> index of the same keypoint on the other side (for mirroring)
MIRROR: np.ndarray = np.array([KEYPOINT_INDEX[_swap_side(n)] for n in KEYPOINT_NAMES], dtype=np.int64)


def depth_mirrored(rel: np.ndarray) -> np.ndarray:
    """Hip-centred 3D keypoints in C (..., 21, 3) -> the body's mirror image in depth with left and
    right relabelled: what a detector that takes a body facing away for one facing the camera
    reports (the same picture). Its own inverse."""
    return np.asarray(rel, dtype=np.float64)[..., MIRROR, :] * np.array([1.0, 1.0, -1.0])


def __getattr__(name: str) -> np.ndarray:
    # KEYPOINT_OFFSET lives in the default body asset; read it on first use so that the build
    # script can import this module before the asset exists.
    if name == "KEYPOINT_OFFSET":
        from .default_body import load_default_body

        off = load_default_body().keypoint_offset.copy()
        off.flags.writeable = False
        globals()["KEYPOINT_OFFSET"] = off
        return off
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _default_offsets() -> np.ndarray:
    return globals()["KEYPOINT_OFFSET"] if "KEYPOINT_OFFSET" in globals() else __getattr__("KEYPOINT_OFFSET")


def keypoints_3d(
    global_rot: np.ndarray,
    positions: np.ndarray,
    scale: float | np.ndarray = 1.0,
    offsets: np.ndarray | None = None,
) -> np.ndarray:
    """3D keypoints of a posed body.

    global_rot (..., J, 3, 3) and positions (..., J, 3) from core.skeleton.forward_kinematics,
    J = 22 or 55 (only joints < 22 are used). scale: the body's size relative to the default body
    (float or (...) array; multiplies the offsets, the joints are already at the body's size).
    offsets (21, 3): defaults to KEYPOINT_OFFSET.
    -> (..., 21, 3) in the frame of ``positions``.
    """
    global_rot = np.asarray(global_rot, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if global_rot.shape[-3] < NUM_BODY_JOINTS or positions.shape[-2] < NUM_BODY_JOINTS:
        raise ValueError(
            f"keypoints_3d needs at least {NUM_BODY_JOINTS} joints; got rotations {global_rot.shape} "
            f"and positions {positions.shape}"
        )
    off = _default_offsets() if offsets is None else np.asarray(offsets, dtype=np.float64)
    scale = np.asarray(scale, dtype=np.float64)[..., None, None]
    R = global_rot[..., KEYPOINT_PARENT, :, :]
    return positions[..., KEYPOINT_PARENT, :] + scale * np.einsum("...kij,kj->...ki", R, off)
