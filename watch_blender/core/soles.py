"""Where the feet meet the floor: four sole points per body (each heel and each toe, lowered from
its keypoint by the keypoint's height above the sole at rest), in the Y-down world W.

The floor fit, the ground-contact solve and the plausibility harness all stand the body on these
points, so that "the soles on the floor" means the same thing in each.
"""

from __future__ import annotations

import functools

import numpy as np

from .default_body import default_rest_joints
from .keypoint_layout import KEYPOINT_INDEX, KEYPOINT_PARENT, keypoints_3d

SOLE_KEYPOINTS: tuple[int, ...] = tuple(
    KEYPOINT_INDEX[n] for n in ("left_heel", "left_toe", "right_heel", "right_toe")
)
SOLE_NAMES: tuple[str, ...] = ("left_heel", "left_toe", "right_heel", "right_toe")
# the joint each sole point hangs from (left ankle, left foot, right ankle, right foot)
SOLE_JOINTS: tuple[int, ...] = (7, 10, 8, 11)


@functools.lru_cache(maxsize=1)
def _rest_heights() -> tuple[float, ...]:
    from . import keypoint_layout

    idx = np.asarray(SOLE_KEYPOINTS)
    h = default_rest_joints()[KEYPOINT_PARENT[idx], 1] + keypoint_layout.KEYPOINT_OFFSET[idx, 1]
    return tuple(float(v) for v in h)


def rest_sole_heights() -> np.ndarray:
    """(4,) heights of the heel and toe keypoints above the soles of the default body at rest, m
    (its soles are at S y = 0)."""
    return np.array(_rest_heights())


def sole_points(global_rot: np.ndarray, positions: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Sole points (..., 4, 3) in W of a posed body: heel and toe keypoints moved down (W +Y) by
    their rest height above the sole times ``scale``.

    global_rot (..., J, 3, 3), positions (..., J, 3) from core.skeleton.forward_kinematics in W,
    J >= 22; scale the body's size relative to the default body.
    """
    kp = keypoints_3d(global_rot, positions, scale)[..., list(SOLE_KEYPOINTS), :]
    down = np.zeros(3)
    down[1] = 1.0
    return kp + scale * rest_sole_heights()[:, None] * down
