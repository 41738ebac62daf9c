"""The default (MakeHuman CC0) skeleton and body asset, and linear blend skinning on it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from watch_blender.core.default_body import default_height, default_rest_joints, load_default_body
from watch_blender.core.geometry import axis_angle_to_matrix, rot_y
from watch_blender.core.skeleton import (
    JOINT_INDEX,
    JOINT_NAMES,
    MIRROR_INDEX,
    NUM_JOINTS,
    PARENTS,
    forward_kinematics,
)
from watch_blender.core.skinning import lbs, lbs_dense

REPO = Path(__file__).resolve().parents[1]
ASSET = REPO / "watch_blender" / "core" / "assets" / "default_body.npz"
MAKEHUMAN = REPO.parent / "shared" / "data" / "makehuman"
J = JOINT_INDEX


@pytest.fixture(scope="module")
def body():
    return load_default_body()


def _identity(n: int = NUM_JOINTS, lead: tuple[int, ...] = ()) -> np.ndarray:
    return np.broadcast_to(np.eye(3), lead + (n, 3, 3)).copy()


def _pose(body, local_rot, root=None):
    root = body.rest_joints[0] if root is None else root
    g, p = forward_kinematics(local_rot, body.rest_joints, root)
    return g, p, lbs(body.vertices, body.rest_joints, g, p, body.joint_index, body.joint_weight)


# ---------------------------------------------------------------- skeleton


def test_rest_joints_shape_and_copy():
    a = default_rest_joints()
    assert a.shape == (NUM_JOINTS, 3) and a.dtype == np.float64
    a[:] = 0  # a copy: the cached body must not change
    assert np.abs(default_rest_joints()).max() > 0.5


def test_skeleton_frame_convention(body):
    j = body.rest_joints
    np.testing.assert_allclose(j[0, [0, 2]], 0.0, atol=1e-9)  # pelvis at x = z = 0
    assert abs(body.vertices[:, 1].min()) < 1e-6  # soles on the ground
    assert abs(default_height() - 1.70) < 0.01
    assert abs(body.vertices[:, 1].max() - default_height()) < 0.01
    for name in JOINT_NAMES:
        if name.startswith("left_"):
            assert j[J[name], 0] > 0.01, name  # the body's left is +X
            assert j[J[name.replace("left_", "right_")], 0] < -0.01, name
    # upright, head up, facing +Z (the nose and toes are in front)
    assert j[J["head"], 1] > j[J["neck"], 1] > j[J["spine3"], 1] > j[J["spine2"], 1] > j[J["spine1"], 1]
    assert j[J["spine1"], 1] > j[J["pelvis"], 1] > j[J["left_knee"], 1] > j[J["left_ankle"], 1] > 0
    assert j[J["left_foot"], 2] > j[J["left_ankle"], 2] + 0.05
    assert j[J["left_eye_smplhf"], 2] > j[J["head"], 2] + 0.05


def test_skeleton_is_mirror_symmetric(body):
    j = body.rest_joints
    mirrored = j[MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(mirrored - j).max() < 0.01


def test_t_pose_arms_horizontal(body):
    j = body.rest_joints
    for side, sign in (("left", 1), ("right", -1)):
        chain = [J[f"{side}_{n}"] for n in ("shoulder", "elbow", "wrist")]
        for a, b in zip(chain[:-1], chain[1:]):
            d = j[b] - j[a]
            d /= np.linalg.norm(d)
            assert sign * d[0] > np.cos(np.radians(3.0)), (side, d)  # along +-X within 3 degrees
        # palms down: the fingertips' plane lies flat, the thumb points forward
        assert j[J[f"{side}_thumb3"], 2] > j[J[f"{side}_pinky3"], 2] + 0.05
        mcp = j[[J[f"{side}_{f}1"] for f in ("index", "middle", "ring", "pinky")]]
        assert np.ptp(mcp[:, 1]) < 0.015


def test_legs_straight_under_hips(body):
    j = body.rest_joints
    for side in ("left", "right"):
        hip, ankle = j[J[f"{side}_hip"]], j[J[f"{side}_ankle"]]
        assert abs(hip[0] - ankle[0]) < 0.01
        assert 0.7 < hip[1] - ankle[1] < 0.95


def test_face_joints_in_the_head(body):
    j = body.rest_joints
    head = j[J["head"]]
    for name in ("jaw", "left_eye_smplhf", "right_eye_smplhf"):
        assert np.linalg.norm(j[J[name]] - head) < 0.15, name
    assert abs(j[J["left_eye_smplhf"], 0] - 0.032) < 0.01  # pupils ~6 cm apart


# ---------------------------------------------------------------- mesh asset


def test_asset_compact_and_well_formed(body):
    assert ASSET.stat().st_size < 5e6
    V = len(body.vertices)
    assert V == 13380 and body.faces.shape[1] == 3 and body.faces.max() < V and body.faces.min() >= 0
    assert len(np.unique(body.faces)) == V  # no stray vertices
    assert body.joint_index.shape == (V, 4) and body.joint_weight.shape == (V, 4)
    assert body.joint_index.max() < NUM_JOINTS
    np.testing.assert_allclose(body.joint_weight.sum(axis=1), 1.0, atol=1e-9)
    assert body.joint_weight.min() >= 0
    assert body.face_uvs.shape == body.faces.shape and body.face_uvs.max() < len(body.uvs)
    # every joint that the network animates drives some skin
    used = np.unique(body.joint_index[body.joint_weight > 0.05])
    assert set(range(22)) <= set(used.tolist())


def test_mesh_mirror_symmetric_and_outward(body):
    from scipy.spatial import cKDTree

    v = body.vertices
    d, _ = cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))
    assert d.max() < 0.005
    # triangles wind outward: the signed volume is positive and about a person's (60-90 litres)
    tri = v[body.faces]
    vol = np.einsum("fi,fi->f", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    assert 0.04 < vol < 0.1, vol


def test_hands_reach_past_wrists(body):
    v = body.vertices
    j = body.rest_joints
    assert v[:, 0].max() > j[J["left_wrist"], 0] + 0.12
    # T-pose: the widest vertices are fingertips at shoulder height
    tip = v[np.argmax(v[:, 0])]
    assert abs(tip[1] - j[J["left_shoulder"], 1]) < 0.06


# ---------------------------------------------------------------- skinning


def test_rest_pose_skins_to_rest_mesh(body):
    _, _, v = _pose(body, _identity())
    np.testing.assert_allclose(v, body.vertices, atol=1e-6)


def test_rest_pose_translated(body):
    shift = np.array([0.3, -0.2, 1.5])
    _, _, v = _pose(body, _identity(), body.rest_joints[0] + shift)
    np.testing.assert_allclose(v, body.vertices + shift, atol=1e-6)


def test_lbs_needs_every_weighted_joint(body):
    g, p = forward_kinematics(_identity(22), body.rest_joints, body.rest_joints[0])
    with pytest.raises(ValueError, match="22 joints"):
        lbs(body.vertices, body.rest_joints, g, p, body.joint_index, body.joint_weight)


def test_global_rotation_rotates_whole_mesh(body):
    R = axis_angle_to_matrix(np.array([0.3, -1.1, 0.4]))
    L = _identity()
    L[0] = R
    root = np.array([1.0, 2.0, 3.0])
    _, _, v = _pose(body, L, root)
    expected = (body.vertices - body.rest_joints[0]) @ R.T + root
    np.testing.assert_allclose(v, expected, atol=1e-9)


def test_elbow_bend_moves_forearm_not_thigh(body):
    L = _identity()
    L[J["left_elbow"]] = rot_y(np.pi / 2)  # forearm swings from +X to -Z (backwards)
    g, p, v = _pose(body, L)
    moved = np.linalg.norm(v - body.vertices, axis=1)
    rest = body.vertices
    elbow = body.rest_joints[J["left_elbow"]]
    forearm = (rest[:, 0] > elbow[0] + 0.1) & (rest[:, 0] < body.rest_joints[J["left_wrist"], 0])
    thigh = (rest[:, 1] > 0.5) & (rest[:, 1] < 0.8) & (rest[:, 0] > 0)
    assert forearm.sum() > 50 and thigh.sum() > 50
    # a forearm vertex at distance d from the elbow moves by about sqrt(2) d
    d = np.linalg.norm(rest[forearm] - elbow, axis=1)
    np.testing.assert_allclose(moved[forearm], np.sqrt(2) * d, rtol=0.05)
    assert moved[thigh].max() < 1e-9
    # the other arm stays
    right = rest[:, 0] < -0.2
    assert moved[right].max() < 1e-9
    # the forearm now points backwards from the elbow
    assert np.all(v[forearm, 2] < elbow[2] - 0.05)


def test_sparse_and_dense_lbs_agree(body):
    rng = np.random.default_rng(0)
    L = axis_angle_to_matrix(rng.normal(scale=0.4, size=(2, NUM_JOINTS, 3)))
    g, p = forward_kinematics(L, body.rest_joints, rng.normal(size=(2, 3)))
    W = np.zeros((len(body.vertices), NUM_JOINTS))
    np.put_along_axis(W, body.joint_index, body.joint_weight, axis=1)
    a = lbs(body.vertices, body.rest_joints, g, p, body.joint_index, body.joint_weight)
    b = lbs_dense(body.vertices, body.rest_joints, g, p, W)
    assert a.shape == (2, len(body.vertices), 3)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_weights_follow_the_limbs(body):
    """The dominant joint of a vertex is on the right limb (folding kept MakeHuman's segmentation)."""
    v, top = body.vertices, body.joint_index[:, 0]
    j = body.rest_joints
    hand = v[:, 0] > j[J["left_wrist"], 0] + 0.02
    hand_joints = {J["left_wrist"]} | {
        i for i, n in enumerate(JOINT_NAMES) if n.startswith("left_") and n[-1] in "123"
    }
    assert np.isin(top[hand], list(hand_joints)).mean() > 0.98
    shin = (v[:, 1] > 0.15) & (v[:, 1] < 0.35) & (v[:, 0] > 0)
    assert np.all(top[shin] == J["left_knee"])
    head = v[:, 1] > j[J["head"], 1] + 0.05
    assert np.isin(top[head], [J["head"], J["jaw"]]).all()
    assert PARENTS[J["jaw"]] == J["head"]


# ---------------------------------------------------------------- the build script


def _load_script():
    spec = importlib.util.spec_from_file_location(
        "build_default_body", REPO / "scripts" / "build_default_body.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not (MAKEHUMAN / "base.obj").exists(), reason="MakeHuman data folder not present")
def test_build_script_reproduces_asset():
    arrays = _load_script().build(MAKEHUMAN)
    with np.load(ASSET) as z:
        assert set(z.files) == set(arrays)
        for k in z.files:
            if np.issubdtype(z[k].dtype, np.floating):  # last-bit BLAS differences between machines
                np.testing.assert_allclose(z[k], arrays[k], atol=1e-5, err_msg=k)
            else:
                np.testing.assert_array_equal(z[k], arrays[k], err_msg=k)
