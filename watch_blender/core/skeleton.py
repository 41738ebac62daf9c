"""The SMPL-X skeleton: 55 joint names and parents (DESIGN.md) and batched forward kinematics.

Rest joint positions live in the body frame S (Y up, Z forward, X to the body's left).
The default rest skeleton (no SMPL-X file needed) is in :mod:`core.default_body`.
"""

from __future__ import annotations

import numpy as np

_BODY = [
    ("pelvis", -1), ("left_hip", 0), ("right_hip", 0), ("spine1", 0), ("left_knee", 1),
    ("right_knee", 2), ("spine2", 3), ("left_ankle", 4), ("right_ankle", 5), ("spine3", 6),
    ("left_foot", 7), ("right_foot", 8), ("neck", 9), ("left_collar", 9), ("right_collar", 9),
    ("head", 12), ("left_shoulder", 13), ("right_shoulder", 14), ("left_elbow", 16),
    ("right_elbow", 17), ("left_wrist", 18), ("right_wrist", 19), ("jaw", 15),
    ("left_eye_smplhf", 15), ("right_eye_smplhf", 15),
]  # fmt: skip
_FINGERS = ["index", "middle", "pinky", "ring", "thumb"]


def _hand(side: str, wrist: int, first: int) -> list[tuple[str, int]]:
    out = []
    for k, finger in enumerate(_FINGERS):
        base = first + 3 * k
        out += [(f"{side}_{finger}1", wrist), (f"{side}_{finger}2", base), (f"{side}_{finger}3", base + 1)]
    return out


_ALL = _BODY + _hand("left", 20, 25) + _hand("right", 21, 40)
JOINT_NAMES: tuple[str, ...] = tuple(n for n, _ in _ALL)
PARENTS: np.ndarray = np.array([p for _, p in _ALL], dtype=np.int64)
NUM_JOINTS = 55
NUM_BODY_JOINTS = 22  # pelvis..right_wrist: what the network animates
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

# Left/right pairs for mirroring (index -> index of the other side).
MIRROR_INDEX: np.ndarray = np.array(
    [JOINT_INDEX.get(n.replace("left", "@").replace("right", "left").replace("@", "right"), i)
     for i, n in enumerate(JOINT_NAMES)],
    dtype=np.int64,
)  # fmt: skip


def rest_offsets(rest_joints: np.ndarray, parents: np.ndarray = PARENTS) -> np.ndarray:
    """Bone offsets from parent (J, 3); the root's offset is its rest position."""
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    J = rest_joints.shape[-2]
    par = parents[:J]
    off = rest_joints.copy()
    off[..., 1:, :] -= rest_joints[..., par[1:], :]
    return off


def forward_kinematics(
    local_rot: np.ndarray,
    rest_joints: np.ndarray,
    root_position: np.ndarray,
    parents: np.ndarray = PARENTS,
) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations and positions from local rotations.

    local_rot (..., J, 3, 3): joint 0 is the root orientation (S -> world), joints j > 0 rotate
    relative to their parent. rest_joints (J, 3) in S (or (..., J, 3) per frame).
    root_position (..., 3): the pelvis joint's world position.
    -> (global_rot (..., J, 3, 3), positions (..., J, 3)).
    J may be 22 (body only) or 55; parents must precede children.
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    J = local_rot.shape[-3]
    off = rest_offsets(rest_joints[..., :J, :], parents)
    off = np.broadcast_to(off, local_rot.shape[:-3] + (J, 3))
    g_rot = np.empty_like(local_rot)
    pos = np.empty(local_rot.shape[:-2] + (3,), dtype=np.float64)
    g_rot[..., 0, :, :] = local_rot[..., 0, :, :]
    pos[..., 0, :] = root_position
    for j in range(1, J):
        p = parents[j]
        g_rot[..., j, :, :] = g_rot[..., p, :, :] @ local_rot[..., j, :, :]
        pos[..., j, :] = pos[..., p, :] + np.einsum("...ij,...j->...i", g_rot[..., p, :, :], off[..., j, :])
    return g_rot, pos


def local_from_global(global_rot: np.ndarray, parents: np.ndarray = PARENTS) -> np.ndarray:
    """Inverse of the rotation part of FK: (..., J, 3, 3) global -> local."""
    global_rot = np.asarray(global_rot, dtype=np.float64)
    J = global_rot.shape[-3]
    local = global_rot.copy()
    par = parents[1:J]
    local[..., 1:, :, :] = np.swapaxes(global_rot[..., par, :, :], -1, -2) @ global_rot[..., 1:, :, :]
    return local
