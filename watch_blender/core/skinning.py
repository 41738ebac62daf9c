"""Linear blend skinning (LBS) of a rest mesh by posed joints.

The skinning transform of joint j takes a rest point to its posed place as if rigidly attached to
the joint: ``G_j x = R_j x + (p_j - R_j rest_j)`` with R_j, p_j the joint's global rotation and
position from core.skeleton.forward_kinematics. A vertex moves by the weighted sum of its joints'
transforms. Two weight layouts, one formula: sparse (top-K joint indices + weights per vertex, the
default body) and dense (V, J) (SMPL-X model files).
"""

from __future__ import annotations

import numpy as np


def skinning_transforms(
    rest_joints: np.ndarray, global_rot: np.ndarray, positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint skinning rotation and translation.

    rest_joints (J,3) or (...,J,3), global_rot (...,J,3,3), positions (...,J,3)
    -> (R (...,J,3,3), t (...,J,3)) with t_j = p_j - R_j rest_j.
    """
    R = np.asarray(global_rot, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    rest = np.asarray(rest_joints, dtype=np.float64)[..., : R.shape[-3], :]
    return R, p - np.einsum("...jab,...jb->...ja", R, rest)


def _apply(A: np.ndarray, b: np.ndarray, vertices_rest: np.ndarray) -> np.ndarray:
    # per-vertex blended affine map: x' = A x + b
    v = np.asarray(vertices_rest, dtype=np.float64)
    return np.einsum("...vab,...vb->...va", A, v) + b


def lbs(
    vertices_rest: np.ndarray,
    rest_joints: np.ndarray,
    global_rot: np.ndarray,
    positions: np.ndarray,
    joint_index: np.ndarray,
    joint_weight: np.ndarray,
) -> np.ndarray:
    """Skin with K joints per vertex.

    vertices_rest (V,3) or (...,V,3); rest_joints (J,3); global_rot (...,J,3,3); positions (...,J,3);
    joint_index (V,K) int, each < J; joint_weight (V,K) summing to 1 per vertex. -> (...,V,3).
    """
    R, t = skinning_transforms(rest_joints, global_rot, positions)
    idx = np.asarray(joint_index)
    w = np.asarray(joint_weight, dtype=np.float64)
    if idx.max() >= R.shape[-3]:
        raise ValueError(
            f"joint_index refers to joint {int(idx.max())} but only {R.shape[-3]} joints are posed"
        )
    A = np.einsum("vk,...vkab->...vab", w, R[..., idx, :, :])
    b = np.einsum("vk,...vka->...va", w, t[..., idx, :])
    return _apply(A, b, vertices_rest)


def lbs_dense(
    vertices_rest: np.ndarray,
    rest_joints: np.ndarray,
    global_rot: np.ndarray,
    positions: np.ndarray,
    weights: np.ndarray,
) -> np.ndarray:
    """Skin with a dense weight matrix.

    vertices_rest (V,3) or (...,V,3); rest_joints (J,3) or (...,J,3); global_rot (...,J,3,3);
    positions (...,J,3); weights (V,J) summing to 1 per vertex. -> (...,V,3).
    """
    R, t = skinning_transforms(rest_joints, global_rot, positions)
    W = np.asarray(weights, dtype=np.float64)
    A = np.einsum("vj,...jab->...vab", W, R)
    b = np.einsum("vj,...ja->...va", W, t)
    return _apply(A, b, vertices_rest)
