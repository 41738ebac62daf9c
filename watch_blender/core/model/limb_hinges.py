"""Knees and elbows as hinges: the predicted limbs re-posed so that they bend about their flexion axes.

The network's joint positions are good (PA-MPJPE) while its local rotations often are not: it can
twist a thigh 50 deg about its own axis and bend the knee sideways to make up for it, which puts
hip, knee and ankle in the right places but turns a skinned knee and a retargeted rig's leg
(docs/MODEL_CARD.md, LocalRot). The training motion never does that: every knee turns about its
local X, the left elbow about -Y and the right one about +Y (axes about 4 deg off on average on
the training clips). :func:`hinge_limbs` keeps the predicted parent, hinge and end positions and
the end's W orientation and re-solves the limb so that its hinge has only the flexion turn: the
hinge angle reproduces the predicted angle between the two bones, and the parent's rotation is the
one that points both bones where the prediction has them; a foot keeps its predicted W
orientation. A nearly straight limb has no plane to point into: there parent and hinge keep their
predicted turns (blended over ``STRAIGHT_DEG`` ..
``BENT_DEG``, so that nothing jumps and the joints stay where they were).

Pure numpy; rotations (T, 22, 3, 3) local, joint 0 = body-to-W.
"""

from __future__ import annotations

import numpy as np

from ..geometry import (
    axis_angle_to_matrix,
    best_rotation,
    matrix_to_quat,
    quat_to_matrix,
    slerp_quat,
    turns_to_dot,
)
from ..skeleton import PARENTS, forward_kinematics

# (parent, hinge, end, flexion axis in the hinge's local frame, end keeps its W orientation): a
# foot's is seen (heel and toe keypoints), a hand's is not, so a hand follows its forearm instead
HINGES: tuple[tuple[int, int, int, tuple[float, float, float], bool], ...] = (
    (1, 4, 7, (1.0, 0.0, 0.0), True),  # left hip, knee, ankle
    (2, 5, 8, (1.0, 0.0, 0.0), True),
    (16, 18, 20, (0.0, -1.0, 0.0), False),  # left shoulder, elbow, wrist
    (17, 19, 21, (0.0, 1.0, 0.0), False),
)
STRAIGHT_DEG = 8.0  # bend between the bones below which the limb's plane is noise
BENT_DEG = 20.0  # above which the re-solved parent turn is used in full
_EPS = 1e-9


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


def _slerp(R0: np.ndarray, R1: np.ndarray, w: np.ndarray) -> np.ndarray:
    return quat_to_matrix(slerp_quat(matrix_to_quat(R0), matrix_to_quat(R1), w))


def twist_angle(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angle (T,) of the turn of rotations R (T, 3, 3) about the unit ``axis`` (swing-twist)."""
    q = matrix_to_quat(R)  # w first
    return 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])


def hinge_angle(
    u: np.ndarray, v: np.ndarray, axis: np.ndarray, cos_target: np.ndarray, near: np.ndarray
) -> np.ndarray:
    """The turn theta (T,) about ``axis`` of the bone v (3,) that makes the angle between u (3,)
    and R_axis(theta) v have cosine ``cos_target`` (T,) (clamped into what the turn can reach); of
    the two such turns, the one nearer ``near`` (T,)."""
    target = cos_target * np.linalg.norm(u) * np.linalg.norm(v)
    roots = turns_to_dot(u, v, axis, target)  # (T, 2)
    roots = (roots - near[:, None] + np.pi) % (2 * np.pi) - np.pi + near[:, None]
    pick = np.argmin(np.abs(roots - near[:, None]), -1)
    return np.take_along_axis(roots, pick[:, None], -1)[:, 0]


def hinge_limbs(local_rot: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """Local rotations (T, 22, 3, 3) with knees and elbows turned only about their flexion axes.

    rest_joints (22, 3) in S. The parent (hip, shoulder) local rotation is re-solved so that the
    hinge and the end joint stay where they were in W, up to what a hinge can reach; a foot keeps
    its W orientation (the ankle's local rotation is re-solved), a hand its local rotation. Joints
    above the parents are untouched.
    """
    local = np.array(local_rot, dtype=np.float64, copy=True)
    rest = np.asarray(rest_joints, dtype=np.float64)[:22]
    G, _ = forward_kinematics(local, rest, np.zeros((len(local), 3)))
    for p, h, e, ax, end_in_world in HINGES:
        axis = np.asarray(ax)
        u_r, v_r = rest[h] - rest[p], rest[e] - rest[h]  # bones in the parent's / hinge's frame at rest
        u = np.einsum("tij,j->ti", G[:, p], u_r)
        v = np.einsum("tij,j->ti", G[:, h], v_r)
        cos_bend = np.einsum("ti,ti->t", _unit(u), _unit(v))
        theta = hinge_angle(u_r, v_r, axis, cos_bend, twist_angle(local[:, h], axis))
        hinge = axis_angle_to_matrix(theta[:, None] * axis)
        src = np.stack([np.broadcast_to(u_r, u.shape), np.einsum("tij,j->ti", hinge, v_r)], 1)
        solved = best_rotation(src, np.stack([u, v], 1))
        bend = np.degrees(np.arccos(np.clip(cos_bend, -1.0, 1.0)))
        w = np.clip((bend - STRAIGHT_DEG) / (BENT_DEG - STRAIGHT_DEG), 0.0, 1.0)
        G_p = _slerp(G[:, p], solved, w)
        local_h = _slerp(local[:, h], hinge, w)
        G_h = G_p @ local_h
        local[:, p] = np.swapaxes(G[:, PARENTS[p]], -1, -2) @ G_p
        local[:, h] = local_h
        if end_in_world:
            local[:, e] = np.swapaxes(G_h, -1, -2) @ G[:, e]
        G[:, p], G[:, h] = G_p, G_h
    return local
