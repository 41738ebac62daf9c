"""SMPL-X skeleton definition and forward kinematics (core.skeleton)."""

import numpy as np

from watch_blender.core import geometry, skeleton


def test_names_and_parents_follow_design():
    assert len(skeleton.JOINT_NAMES) == 55 == len(set(skeleton.JOINT_NAMES))
    assert skeleton.PARENTS[0] == -1
    assert all(skeleton.PARENTS[j] < j for j in range(1, 55))
    P = dict(zip(skeleton.JOINT_NAMES, skeleton.PARENTS))
    n = skeleton.JOINT_NAMES
    assert n[skeleton.PARENTS[skeleton.JOINT_INDEX["left_wrist"]]] == "left_elbow"
    assert n[P["head"]] == "neck" and n[P["jaw"]] == "head" and n[P["left_collar"]] == "spine3"
    assert n[25] == "left_index1" and P["left_index1"] == 20 and n[P["left_index3"]] == "left_index2"
    assert n[40] == "right_index1" and P["right_thumb1"] == 21 and n[54] == "right_thumb3"
    assert n[skeleton.MIRROR_INDEX[skeleton.JOINT_INDEX["left_knee"]]] == "right_knee"
    assert np.array_equal(skeleton.MIRROR_INDEX[skeleton.MIRROR_INDEX], np.arange(55))


def _rest(rng):
    return rng.normal(0, 0.3, (55, 3))


def test_fk_at_rest_returns_rest_joints_shifted():
    rng = np.random.default_rng(0)
    rest = _rest(rng)
    rot = np.broadcast_to(np.eye(3), (4, 55, 3, 3))
    root = rng.normal(size=(4, 3))
    g, pos = skeleton.forward_kinematics(rot, rest, root)
    assert np.allclose(pos, rest - rest[0] + root[:, None])
    assert np.allclose(g, np.eye(3))


def test_fk_matches_a_direct_chain_and_inverts():
    rng = np.random.default_rng(1)
    rest = _rest(rng)
    local = geometry.random_rotations(3 * 55, rng).reshape(3, 55, 3, 3)
    root = rng.normal(size=(3, 3))
    g, pos = skeleton.forward_kinematics(local, rest, root)
    # walk the chain of the left wrist by hand
    chain = [0, 3, 6, 9, 13, 16, 18, 20]
    R = local[:, 0]
    p = root.copy()
    for a, b in zip(chain[:-1], chain[1:]):
        p = p + np.einsum("tij,j->ti", R, rest[b] - rest[a])
        R = R @ local[:, b]
    assert np.allclose(pos[:, 20], p) and np.allclose(g[:, 20], R)
    assert np.allclose(skeleton.local_from_global(g), local)


def test_fk_body_only_22_joints():
    rng = np.random.default_rng(2)
    rest = _rest(rng)
    local = geometry.random_rotations(22, rng)
    g22, p22 = skeleton.forward_kinematics(local, rest, np.zeros(3))
    full = np.broadcast_to(np.eye(3), (55, 3, 3)).copy()
    full[:22] = local
    g55, p55 = skeleton.forward_kinematics(full, rest, np.zeros(3))
    assert p22.shape == (22, 3) and np.allclose(p22, p55[:22]) and np.allclose(g22, g55[:22])
