"""The paper's heading decomposition and trajectory integration (core.heading), supp. A."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from watch_blender.core import geometry, heading

seeds = st.integers(0, 2**31 - 1)


def _smooth_rotations(rng, T=200, rate=0.05):
    """A camera-like path: random smooth angular velocity, gravity-relative pitch/roll within +-80 deg."""
    w = np.cumsum(rng.normal(0, rate / 4, (T, 3)), axis=0) * 0.2 + rng.normal(0, rate, 3)
    dR = geometry.axis_angle_to_matrix(w)
    R0 = geometry.random_rotations(1, rng)[0]
    return heading.integrate_angular_velocity(dR, R0)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_decomposition_reconstructs_and_yaw_is_about_y(seed):
    R = geometry.random_rotations(64, np.random.default_rng(seed))
    R_yaw, R_rp = heading.decompose_heading(R)
    assert np.allclose(R_yaw @ R_rp, R, atol=1e-12)
    assert np.allclose(R_yaw[..., 1, :], [0, 1, 0]) and np.allclose(R_yaw[..., :, 1], [0, 1, 0])
    assert np.allclose(np.linalg.det(R_yaw), 1.0)
    # R_rp has no heading left: its forward axis lies in the YZ plane, pointing forward
    assert np.allclose(R_rp[..., 0, 2], 0.0, atol=1e-12)
    assert np.all(R_rp[..., 2, 2] >= -1e-12)
    assert np.allclose(heading.heading_of(R_rp), np.eye(3), atol=1e-9)
    assert np.allclose(heading.yaw_matrix(heading.yaw_angle(R_yaw)), R_yaw, atol=1e-12)


def test_heading_of_pure_yaw_is_itself():
    a = np.linspace(-np.pi, np.pi, 25)
    Y = geometry.rot_y(a)
    assert np.allclose(heading.heading_of(Y), Y, atol=1e-12)
    assert np.allclose(heading.heading_of(Y @ geometry.rot_x(0.4) @ geometry.rot_z(-0.3)), Y, atol=1e-12)


def test_looking_straight_up_or_down_gives_no_nan():
    R = np.stack([geometry.rot_x(np.pi / 2), geometry.rot_x(-np.pi / 2), geometry.rot_x(np.pi / 2 + 1e-9)])
    R_yaw, R_rp = heading.decompose_heading(R)
    assert np.all(np.isfinite(R_yaw)) and np.all(np.isfinite(R_rp))
    assert np.allclose(R_yaw @ R_rp, R, atol=1e-9)
    # the degenerate branch uses f_safe = e_x
    assert np.allclose(R_yaw[0, :, 2], [1, 0, 0])
    rates = heading.heading_rates(R_rp, heading.body_angular_velocity(R))
    assert np.all(np.isfinite(heading.integrate_heading(rates)))


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_integrating_heading_rates_reproduces_true_yaw(seed):
    rng = np.random.default_rng(seed)
    R = _smooth_rotations(rng)
    R_yaw, R_rp = heading.decompose_heading(R)
    dR = heading.body_angular_velocity(R)
    rates = heading.heading_rates(R_rp, dR, project=False)
    # eq. 2 with true roll-pitch is exactly a rotation about Y
    assert np.allclose(rates, heading.project_to_yaw(rates), atol=1e-9)
    R_yaw_hat = heading.integrate_heading(rates, R_yaw0=R_yaw[0])
    assert np.abs(R_yaw_hat - R_yaw).max() < 1e-9
    assert (
        np.abs(
            heading.camera_orientation(R_rp, dR) - heading.yaw_matrix(-heading.yaw_angle(R_yaw[0])) @ R
        ).max()
        < 1e-9
    )


@settings(max_examples=20, deadline=None)
@given(seeds, st.floats(-np.pi, np.pi))
def test_invariant_to_initial_heading(seed, yaw0):
    """Paper A.4: rotating the whole world about gravity changes nothing the network sees."""
    rng = np.random.default_rng(seed)
    R_cam = _smooth_rotations(rng, T=80)
    R_hc = geometry.random_rotations(80, rng)
    Y0 = geometry.rot_y(yaw0)
    outs = []
    for Rc in (R_cam, Y0 @ R_cam):
        R_rp = heading.strip_yaw(Rc)
        dR = heading.body_angular_velocity(Rc)
        R_dec = heading.camera_orientation(R_rp, dR)
        outs.append((R_rp, dR, R_dec, heading.world_orientation(np.eye(3), R_dec, R_hc)))
    for a, b in zip(outs[0], outs[1]):
        assert np.allclose(a, b, atol=1e-9)
    # decoded world orientation differs from the truth only by the frame-0 heading
    R_hw_true = R_cam @ R_hc
    Yinit = heading.heading_of(R_cam[0])
    assert np.allclose(Yinit @ outs[0][3], R_hw_true, atol=1e-9)


def test_predicted_roll_pitch_is_projected_onto_yaw():
    rng = np.random.default_rng(7)
    R = _smooth_rotations(rng, T=50)
    R_rp = heading.strip_yaw(R)
    noisy = geometry.axis_angle_to_matrix(rng.normal(0, 0.02, (50, 3))) @ R_rp
    rates = heading.heading_rates(noisy, heading.body_angular_velocity(R), project=True)
    assert np.allclose(rates[..., 1, :], [0, 1, 0]) and np.allclose(rates[..., :, 1], [0, 1, 0])
    assert np.allclose(np.linalg.det(rates), 1.0)


def test_body_angular_velocity_round_trip_and_padding():
    rng = np.random.default_rng(8)
    R = geometry.random_rotations(30, rng)
    dR = heading.body_angular_velocity(R)
    assert np.allclose(R[:-1] @ dR[:-1], R[1:])
    assert np.allclose(dR[-1], dR[-2])
    assert np.allclose(heading.integrate_angular_velocity(dR, R[0]), R)
    assert np.allclose(heading.body_angular_velocity(R[:1]), np.eye(3))


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_velocity_integration_inverts_extraction(seed):
    rng = np.random.default_rng(seed)
    T = 100
    p = np.cumsum(rng.normal(0, 0.05, (T, 3)), axis=0) + rng.normal(size=3)
    R = geometry.random_rotations(T, rng)
    v = heading.local_velocity(p, R)
    assert np.allclose(v[-1], v[-2])
    assert np.allclose(heading.integrate_velocity(v, R, p[0]), p, atol=1e-12)
    # batched over joints: (T, J, 3)
    pj = np.repeat(p[:, None], 4, axis=1)
    Rj = np.repeat(R[:, None], 4, axis=1)
    assert np.allclose(heading.integrate_velocity(heading.local_velocity(pj, Rj), Rj, pj[0]), pj)
    assert heading.local_velocity(p[:1], R[:1]).shape == (1, 3)
    assert np.allclose(heading.integrate_velocity(np.zeros((1, 3)), R[:1], p[0]), p[:1])


def test_long_heading_integration_stays_orthonormal():
    rates = heading.yaw_matrix(np.full(100_000, 0.013))
    R = heading.integrate_heading(rates)
    assert np.allclose(R[-1] @ R[-1].T, np.eye(3), atol=1e-12)
    assert np.isclose(heading.yaw_angle(R[-1]), np.angle(np.exp(1j * 0.013 * 99_999)), atol=1e-6)
