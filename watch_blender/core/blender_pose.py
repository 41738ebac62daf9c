"""Armature rest layout and pose-bone channels for the SMPL-X armature in Blender (pure numpy).

The armature object has identity transform, so armature space is Blender's world B. Its rest
pose is the S rest joints mapped by ``A = R_x(+90 deg)`` (= W_TO_B @ R_x(180 deg), DESIGN.md): the
rest body stands on B's floor facing -Y. Every bone j has a rest matrix ``R_j`` (3, 3) (columns:
the bone's X, Y (head -> tail), Z axes in B) and head ``h_j = A J_j``.

Blender poses a bone with parent p as ``P_j = P_p (Rest_p^-1 Rest_j) Basis_j`` (4x4, armature
space), ``Basis_j = T(loc_j) R(q_j)``. We want the bone's posed frame to carry the body's joint
frame: ``rot(P_j) = G_j A^T R_j`` with ``G_j`` the joint's global rotation in B (S-local -> B).
Then ``rot(P_p)^T rot(P_j) = R_p^T A L_j A^T R_j`` (L_j = G_p^T G_j, the S-local rotation) and

    q_j = R_j^T A L_j A^T R_j                      (joints 1..54)
    q_0 = R_0^T A L_0 A^T R_0,  L_0 = A^T W_TO_B R_hw   (pelvis; its parent `root` stays at rest)
    loc_0 = R_0^T (pelvis_B - h_0)

and posed heads follow: ``head_j = head_p + rot(P_p) R_p^T (h_j - h_p) = head_p + G_p (J_j - J_p)``,
exactly core.skeleton.forward_kinematics mapped to B.
"""

from __future__ import annotations

import numpy as np

from . import frames, geometry, skeleton

REST_TO_B = geometry.rot_x(np.pi / 2.0)  # A: S -> B at rest (= W_TO_B @ R_x(pi))
ROOT_BONE = "root"
ROOT_BONE_LENGTH = 0.1  # metres; `root` sits at the origin and points up (+Z)
MIN_BONE_LENGTH = 0.01

# Joints with several children point at this one; the others point at their only child.
_PREFERRED_CHILD = {
    "pelvis": "spine1",
    "spine3": "neck",
    "left_wrist": "left_middle1",
    "right_wrist": "right_middle1",
}
_NO_TAIL_CHILD = {"head"}  # head points along neck -> head (up), not at the jaw or an eye

_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)


def _tail_child(parents: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(J,) index of the child each bone points at, -1 for leaves."""
    J = len(parents)
    index = {n: i for i, n in enumerate(names[:J])}
    out = np.full(J, -1, dtype=np.int64)
    for j in range(J):
        if names[j] in _NO_TAIL_CHILD:
            continue
        kids = [c for c in range(J) if parents[c] == j]
        pref = index.get(_PREFERRED_CHILD.get(names[j], ""), -1)
        if pref in kids:
            out[j] = pref
        elif len(kids) == 1:
            out[j] = kids[0]
    return out


def _min_rotation(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit u to unit v (v not opposite u)."""
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-12:
        return np.eye(3)
    return geometry.axis_angle_to_matrix(axis / s * np.arctan2(s, c))


def _axis_frame(s: np.ndarray) -> np.ndarray:
    """The axis-aligned rotation closest to A whose Y axis is the axis direction s."""
    a_y = REST_TO_B[:, 1]  # +Z in B
    if np.dot(a_y, s) < -0.5:  # opposite: turn about the body's left-right axis (B's X)
        return np.round(geometry.rot_x(np.pi) @ REST_TO_B)
    return np.round(_min_rotation(a_y, s) @ REST_TO_B)


def bone_rest_frame(direction: np.ndarray) -> np.ndarray:
    """Rest matrix (3, 3) of a bone along ``direction`` (3,) in B: Y = the direction, roll kept simple.

    The frame is the axis-aligned frame nearest the direction (a signed permutation close to A),
    turned by the smallest rotation onto the exact direction: straight bones get exact
    axis-aligned frames, and the roll never flips for bones that point nearly along an axis.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    s = _AXES[int(np.argmax(_AXES @ d))]
    return _min_rotation(s, d) @ _axis_frame(s)


def armature_layout(
    rest_joints: np.ndarray,
    parents: np.ndarray = skeleton.PARENTS,
    names: tuple[str, ...] = skeleton.JOINT_NAMES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest heads, tails and matrices of the joint bones in B.

    rest_joints (J, 3) in S -> (heads (J, 3), tails (J, 3), rest (J, 3, 3)); ``tails = heads +
    length * rest[:, :, 1]``. A bone points at its (preferred) child; a leaf continues its parent's
    direction at half the parent bone's length (at least MIN_BONE_LENGTH).
    """
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    J = rest_joints.shape[0]
    heads = rest_joints @ REST_TO_B.T
    child = _tail_child(parents[:J], names)
    dirs = np.zeros((J, 3))
    lengths = np.zeros(J)
    for j in range(J):  # parents precede children, so a leaf's parent is already laid out
        if child[j] >= 0:
            v = heads[child[j]] - heads[j]
            if np.linalg.norm(v) > MIN_BONE_LENGTH:
                dirs[j], lengths[j] = v / np.linalg.norm(v), np.linalg.norm(v)
                continue
        p = parents[j]
        v = heads[j] - heads[p] if p >= 0 else np.zeros(3)
        if np.linalg.norm(v) > 1e-6:
            dirs[j] = v / np.linalg.norm(v)
            lengths[j] = max(0.5 * np.linalg.norm(v), MIN_BONE_LENGTH)
        else:
            dirs[j] = dirs[p] if p >= 0 else REST_TO_B[:, 1]
            lengths[j] = max(0.5 * lengths[p], MIN_BONE_LENGTH) if p >= 0 else ROOT_BONE_LENGTH
    rest = np.stack([bone_rest_frame(d) for d in dirs])
    tails = heads + lengths[:, None] * rest[:, :, 1]
    return heads, tails, rest


def pose_bone_rotations(local_rot: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """Pose-bone quaternions (w-first, hemisphere-continuous in time) from body rotations.

    local_rot (T, J, 3, 3): joint 0 = R_hw (S -> W), joints 1.. S-local (core's convention).
    bone_rest (J, 3, 3): the bones' rest matrices in armature space (read back from Blender, or
    :func:`armature_layout`). -> (T, J, 4).
    """
    local = np.array(local_rot, dtype=np.float64)
    local[:, 0] = REST_TO_B.T @ frames.rotation_w_to_b(local[:, 0])
    conj = REST_TO_B.T @ np.asarray(bone_rest, dtype=np.float64)  # A^T R_j
    q_mat = np.swapaxes(conj, -1, -2)[None] @ local @ conj[None]
    return geometry.quat_continuous(geometry.matrix_to_quat(q_mat), axis=0)


def pelvis_locations(pelvis_w: np.ndarray, pelvis_head: np.ndarray, pelvis_rest: np.ndarray) -> np.ndarray:
    """The pelvis bone's location channel (T, 3): ``R_0^T (pelvis_B - h_0)``.

    pelvis_w (T, 3) in W, pelvis_head (3,) and pelvis_rest (3, 3) the bone's rest head and matrix in B.
    """
    d = frames.points_w_to_b(pelvis_w) - np.asarray(pelvis_head, dtype=np.float64)
    return d @ np.asarray(pelvis_rest, dtype=np.float64)


def joints_b(local_rot: np.ndarray, rest_joints: np.ndarray, pelvis_w: np.ndarray) -> np.ndarray:
    """(T, J, 3) joint positions in B by core FK (what the posed bone heads must equal)."""
    _, pos = skeleton.forward_kinematics(local_rot, rest_joints, pelvis_w)
    return frames.points_w_to_b(pos)


def blender_fps(fps: float) -> tuple[int, float]:
    """Video fps -> Blender's (render.fps, render.fps_base) with fps / fps_base == the video's rate.

    NTSC rates get Blender's own presets (29.97 -> (30, 1.001), 23.976 -> (24, 1.001)).
    """
    fps = float(fps)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    n = int(round(fps))
    if n >= 1 and abs(fps - n) < 1e-4 * fps:
        return n, 1.0
    ntsc = int(round(fps * 1.001))
    if abs(ntsc / 1.001 - fps) < 1e-4 * fps:
        return ntsc, 1.001
    n = max(1, int(np.ceil(fps)))
    return n, n / fps
