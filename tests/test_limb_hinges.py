"""core.model.limb_hinges: knees and elbows re-posed as hinges without moving the joints."""

from __future__ import annotations

import numpy as np

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.geometry import axis_angle_to_matrix, random_rotations, rotation_angle
from watch_blender.core.model.limb_hinges import BENT_DEG, HINGES, hinge_limbs, twist_angle
from watch_blender.core.skeleton import forward_kinematics

REST = default_rest_joints()[:22]


def _bent_pose(T: int, seed: int) -> np.ndarray:
    """An anatomical pose: random root and small random turns, knees and elbows bent 30-90 deg
    about their flexion axes only."""
    rng = np.random.default_rng(seed)
    local = axis_angle_to_matrix(rng.normal(0.0, 0.25, (T, 22, 3)))
    local[:, 0] = random_rotations(T, rng)
    for _, h, _, ax, _ in HINGES:
        local[:, h] = axis_angle_to_matrix(np.radians(rng.uniform(30, 90, T))[:, None] * np.asarray(ax))
    return local


def _twist_limbs(local: np.ndarray, angle_deg: float) -> np.ndarray:
    """Twist each hinge's parent about its own bone and undo it at the hinge: every joint stays
    where it was, but the hinge now turns sideways too (what the network does)."""
    out = local.copy()
    for p, h, _, _, _ in HINGES:
        bone = (REST[h] - REST[p]) / np.linalg.norm(REST[h] - REST[p])
        tw = axis_angle_to_matrix(np.radians(angle_deg) * bone)
        out[:, p] = local[:, p] @ tw
        out[:, h] = tw.T @ local[:, h]
    return out


def _joints(local: np.ndarray) -> np.ndarray:
    return forward_kinematics(local, REST, np.zeros((len(local), 3)))[1]


def test_twisted_limbs_come_back_to_their_hinges() -> None:
    truth = _bent_pose(40, 0)
    twisted = _twist_limbs(truth, 50.0)
    np.testing.assert_allclose(_joints(twisted), _joints(truth), atol=1e-9)  # the metrics cannot see it
    fixed = hinge_limbs(twisted, REST)
    np.testing.assert_allclose(_joints(fixed), _joints(truth), atol=1e-6)
    for p, h, e, _, _ in HINGES:
        for j in (p, h, e):
            err = np.degrees(rotation_angle(np.swapaxes(truth[:, j], -1, -2) @ fixed[:, j]))
            assert err.max() < 1e-4, (j, err.max())
    # a pose that already has hinges is left as it is
    np.testing.assert_allclose(hinge_limbs(truth, REST), truth, atol=1e-6)


def test_hinges_turn_about_their_flexion_axis_only_and_joints_stay() -> None:
    rng = np.random.default_rng(3)
    T = 60
    local = axis_angle_to_matrix(rng.normal(0.0, 0.6, (T, 22, 3)))  # any rotations, like a bad network
    fixed = hinge_limbs(local, REST)
    before, after = _joints(local), _joints(fixed)
    for p, h, e, ax, _ in HINGES:
        ax = np.asarray(ax)
        u, v = before[:, h] - before[:, p], before[:, e] - before[:, h]
        cos = np.einsum("ti,ti->t", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        bent = np.degrees(np.arccos(cos)) > BENT_DEG
        assert 10 < bent.sum() < T
        # a bent limb's hinge turns about its axis only; a nearly straight one blends towards the
        # prediction, which has no plane to put the axis in
        theta = twist_angle(fixed[bent][:, h], ax)
        np.testing.assert_allclose(fixed[bent][:, h], axis_angle_to_matrix(theta[:, None] * ax), atol=1e-9)
        # the hinge and its end stay where the prediction put them (as far as a hinge reaches:
        # the rest bones are not exactly perpendicular to the axis)
        assert np.abs(after[:, h] - before[:, h]).max() < 0.02
        assert np.median(np.linalg.norm(after[:, e] - before[:, e], axis=-1)) < 0.01
    untouched = [j for j in range(22) if j not in {x for c in HINGES for x in c[:3]}]
    np.testing.assert_allclose(fixed[:, untouched], local[:, untouched], atol=1e-12)
    # a foot keeps its W orientation, a hand its local rotation
    g0 = forward_kinematics(local, REST, np.zeros((T, 3)))[0]
    g1 = forward_kinematics(fixed, REST, np.zeros((T, 3)))[0]
    np.testing.assert_allclose(g1[:, 7], g0[:, 7], atol=1e-9)
    np.testing.assert_allclose(fixed[:, 20], local[:, 20], atol=1e-12)
