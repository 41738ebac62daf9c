"""The 21-keypoint layout and keypoints_3d on the default body."""

from __future__ import annotations

import numpy as np
import pytest

from watch_blender.core import keypoint_layout as kl
from watch_blender.core.default_body import load_default_body
from watch_blender.core.geometry import axis_angle_to_matrix, random_rotations
from watch_blender.core.skeleton import JOINT_INDEX, JOINT_NAMES, MIRROR_INDEX, NUM_JOINTS, forward_kinematics
from watch_blender.core.skinning import lbs

K = kl.KEYPOINT_INDEX
FLIP_X = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def rest():
    body = load_default_body()
    L = np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3))
    g, p = forward_kinematics(L, body.rest_joints, body.rest_joints[0])
    return body, g, p, kl.keypoints_3d(g, p)


def test_layout_tables():
    assert len(kl.KEYPOINT_NAMES) == kl.NUM_KEYPOINTS == 21
    assert kl.KEYPOINT_NAMES[:5] == ("nose", "left_eye", "right_eye", "left_ear", "right_ear")
    assert kl.KEYPOINT_NAMES[15:] == (
        "left_ankle",
        "right_ankle",
        "left_heel",
        "right_heel",
        "left_toe",
        "right_toe",
    )
    assert kl.KEYPOINT_PARENT.shape == (21,) and kl.KEYPOINT_PARENT.max() < 22
    assert kl.KEYPOINT_OFFSET.shape == (21, 3)
    # MIRROR is an involution that swaps left and right names
    np.testing.assert_array_equal(kl.MIRROR[kl.MIRROR], np.arange(21))
    for i, n in enumerate(kl.KEYPOINT_NAMES):
        m = kl.KEYPOINT_NAMES[kl.MIRROR[i]]
        assert m == n.replace("left", "@").replace("right", "left").replace("@", "right")
        # mirrored keypoints hang off mirrored joints
        assert MIRROR_INDEX[kl.KEYPOINT_PARENT[i]] == kl.KEYPOINT_PARENT[kl.MIRROR[i]]
    for side in ("left", "right"):
        for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            i = K[f"{side}_{part}"]
            assert JOINT_NAMES[kl.KEYPOINT_PARENT[i]] == f"{side}_{part}"
            np.testing.assert_array_equal(kl.KEYPOINT_OFFSET[i], 0.0)


def test_rest_keypoints_plausible(rest):
    body, _, p, kp = rest
    head = p[JOINT_INDEX["head"]]
    assert kp[K["nose"], 2] > head[2] + 0.1  # in front of the head
    assert kp[K["nose"], 2] > kp[K["left_eye"], 2] > kp[K["left_ear"], 2]
    assert kp[K["left_eye"], 1] > kp[K["nose"], 1]  # eyes above the nose tip
    assert 0.05 < kp[K["left_eye"], 0] - kp[K["right_eye"], 0] < 0.08
    assert 0.12 < kp[K["left_ear"], 0] - kp[K["right_ear"], 0] < 0.2
    for side in ("left", "right"):
        ankle = p[JOINT_INDEX[f"{side}_ankle"]]
        heel, toe = kp[K[f"{side}_heel"]], kp[K[f"{side}_toe"]]
        assert heel[2] < ankle[2] - 0.03 and heel[1] < ankle[1]  # heels behind and below ankles
        assert toe[2] > ankle[2] + 0.12 and toe[1] < 0.05  # toes in front, on the ground
    # every surface keypoint lies on (within 5 mm of) the mesh surface
    from scipy.spatial import cKDTree

    surface = [
        K[n] for n in ("nose", "left_ear", "right_ear", "left_heel", "right_heel", "left_toe", "right_toe")
    ]
    d, _ = cKDTree(body.vertices).query(kp[surface])
    assert d.max() < 0.005


def test_rest_keypoints_mirror_symmetric(rest):
    kp = rest[3]
    np.testing.assert_allclose(kp[kl.MIRROR] * FLIP_X, kp, atol=0.005)


def test_keypoints_follow_the_skinned_mesh():
    """Posed keypoints stay on the posed skin: the nearest rest vertex of each keypoint moves with it."""
    from scipy.spatial import cKDTree

    body = load_default_body()
    rng = np.random.default_rng(3)
    L = axis_angle_to_matrix(rng.normal(scale=0.35, size=(NUM_JOINTS, 3)))
    L[0] = random_rotations(1, rng)[0]
    g, p = forward_kinematics(L, body.rest_joints, np.array([0.5, 1.0, -2.0]))
    kp = kl.keypoints_3d(g, p)
    g0, p0 = forward_kinematics(np.broadcast_to(np.eye(3), L.shape), body.rest_joints, body.rest_joints[0])
    kp0 = kl.keypoints_3d(g0, p0)
    _, nearest = cKDTree(body.vertices).query(kp0)
    v = lbs(
        body.vertices[nearest], body.rest_joints, g, p, body.joint_index[nearest], body.joint_weight[nearest]
    )
    d0 = np.linalg.norm(body.vertices[nearest] - kp0, axis=1)
    assert np.all(np.linalg.norm(v - kp, axis=1) < d0 + 0.02)


def test_22_joints_give_the_same_keypoints(rest):
    body, g, p, kp = rest
    rng = np.random.default_rng(1)
    L = axis_angle_to_matrix(rng.normal(scale=0.5, size=(4, NUM_JOINTS, 3)))
    g, p = forward_kinematics(L, body.rest_joints, rng.normal(size=(4, 3)))
    full = kl.keypoints_3d(g, p)
    g22, p22 = forward_kinematics(L[:, :22], body.rest_joints, p[:, 0])
    np.testing.assert_allclose(kl.keypoints_3d(g22, p22), full, atol=1e-12)
    assert full.shape == (4, 21, 3)


def test_scale_scales_offsets_only(rest):
    body, g, p, kp = rest
    scales = np.array([0.8, 1.0, 1.25])
    g3 = np.broadcast_to(g, (3,) + g.shape)
    p3 = np.broadcast_to(p, (3,) + p.shape)
    out = kl.keypoints_3d(g3, p3, scales)
    parents = p[kl.KEYPOINT_PARENT]
    for s, o in zip(scales, out):
        np.testing.assert_allclose(o - parents, s * (kp - parents), atol=1e-12)
    np.testing.assert_allclose(kl.keypoints_3d(g, p, 1.25), out[2], atol=1e-12)


def test_too_few_joints_rejected(rest):
    _, g, p, _ = rest
    with pytest.raises(ValueError, match="22 joints"):
        kl.keypoints_3d(g[:16], p[:16])
