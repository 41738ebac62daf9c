"""Rotation representations (core.geometry) and frame changes (core.frames)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from watch_blender.core import frames, geometry

finite = st.floats(-3.0, 3.0, allow_nan=False)


def _rng(seed=0):
    return np.random.default_rng(seed)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (4, 3), elements=finite))
def test_axis_angle_round_trip(aa):
    R = geometry.axis_angle_to_matrix(aa)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(geometry.axis_angle_to_matrix(geometry.matrix_to_axis_angle(R)), R, atol=1e-9)


def test_leading_shapes_are_kept():
    R = geometry.random_rotations(2 * 3 * 5, _rng()).reshape(2, 3, 5, 3, 3)
    assert geometry.matrix_to_axis_angle(R).shape == (2, 3, 5, 3)
    assert geometry.matrix_to_quat(R).shape == (2, 3, 5, 4)
    assert geometry.matrix_to_6d(R).shape == (2, 3, 5, 6)
    assert np.allclose(geometry.quat_to_matrix(geometry.matrix_to_quat(R)), R, atol=1e-12)
    assert np.allclose(geometry.sixd_to_matrix(geometry.matrix_to_6d(R)), R, atol=1e-12)


def test_closed_forms_match_scipy():
    from scipy.spatial.transform import Rotation

    rng = _rng(9)
    R = geometry.random_rotations(300, rng)
    q_ref = Rotation.from_matrix(R).as_quat(canonical=True, scalar_first=True)
    assert np.allclose(geometry.matrix_to_quat(R), q_ref, atol=1e-12)
    assert np.allclose(geometry.quat_to_matrix(q_ref * 3.0), R, atol=1e-12)
    aa = np.concatenate([rng.normal(0, 1, (100, 3)), rng.normal(0, 1e-8, (100, 3)), np.zeros((1, 3))])
    assert np.allclose(geometry.axis_angle_to_matrix(aa), Rotation.from_rotvec(aa).as_matrix(), atol=1e-12)
    # near 180 degrees, where w ~ 0 and another component carries Shepperd's pivot
    R180 = geometry.axis_angle_to_matrix(rng.normal(size=(20, 3)) * 0 + [0.0, np.pi - 1e-9, 0.0])
    assert np.allclose(geometry.quat_to_matrix(geometry.matrix_to_quat(R180)), R180, atol=1e-9)


def test_quaternion_is_w_first():
    q = geometry.matrix_to_quat(geometry.rot_z(np.pi / 2))
    assert np.allclose(q, [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])


def test_quat_continuous_keeps_one_hemisphere():
    angles = np.linspace(0, 4 * np.pi, 200)
    q = geometry.matrix_to_quat(geometry.rot_y(angles))  # canonical: w >= 0, so it jumps
    assert np.any(np.sum(q[1:] * q[:-1], -1) < 0)
    qc = geometry.quat_continuous(q)
    assert np.all(np.sum(qc[1:] * qc[:-1], -1) > 0)
    assert np.allclose(geometry.quat_to_matrix(qc), geometry.rot_y(angles), atol=1e-12)


def test_sixd_gram_schmidt_decodes_noisy_input_to_a_rotation():
    x = geometry.matrix_to_6d(geometry.random_rotations(100, _rng(1))) + _rng(2).normal(0, 0.3, (100, 6))
    R = geometry.sixd_to_matrix(x)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    # the first column keeps the direction of the first 3-vector
    a = x[:, :3] / np.linalg.norm(x[:, :3], axis=-1, keepdims=True)
    assert np.allclose(R[..., :, 0], a)
    degenerate = geometry.sixd_to_matrix(np.zeros((2, 6)))
    assert np.all(np.isfinite(degenerate)) and np.allclose(np.linalg.det(degenerate), 1.0)


def test_project_to_so3_is_identity_on_rotations_and_fixes_reflections():
    R = geometry.random_rotations(10, _rng(3))
    assert np.allclose(geometry.project_to_so3(R), R, atol=1e-12)
    P = geometry.project_to_so3(R + _rng(4).normal(0, 0.05, R.shape))
    assert np.allclose(np.linalg.det(P), 1.0)


def test_rotation_angle():
    a = np.array([0.0, 1e-8, 0.5, np.pi - 1e-7, np.pi])
    assert np.allclose(geometry.rotation_angle(geometry.rot_x(a)), a, atol=1e-7)


def test_resample_rotations_slerps_at_constant_rate():
    t_src = np.arange(5) / 60.0
    R = geometry.rot_y(np.arange(5) * 0.1)[:, None]  # (T, 1, 3, 3)
    t_dst = np.array([0.0, 1 / 120.0, 0.05, 0.09])  # the last one lies past the end: held
    out = geometry.resample_rotations(R, t_src, t_dst)
    expect = np.minimum(t_dst, t_src[-1]) * 60.0
    assert out.shape == (4, 1, 3, 3)
    assert np.allclose(out[:, 0], geometry.rot_y(expect * 0.1), atol=1e-12)
    x = geometry.resample_linear(np.arange(5.0)[:, None], t_src, t_dst)
    assert np.allclose(x[:, 0], expect)


def test_w_to_blender_axes():
    # W: Y down, Z forward. Blender: Z up, Y forward.
    assert np.allclose(frames.points_w_to_b([0, 1, 0]), [0, 0, -1])
    assert np.allclose(frames.points_w_to_b([0, 0, 1]), [0, 1, 0])
    assert np.allclose(frames.points_w_to_b([1, 0, 0]), [1, 0, 0])
    assert np.isclose(np.linalg.det(frames.W_TO_B), 1.0)
    p = _rng(5).normal(size=(7, 3))
    assert np.allclose(frames.points_b_to_w(frames.points_w_to_b(p)), p)


def test_upright_body_facing_first_camera_needs_no_rotation_in_blender():
    R_hw = geometry.rot_x(np.pi)  # DESIGN.md: upright in W, facing the frame-0 camera
    assert np.allclose(frames.rotation_w_to_b(R_hw), geometry.rot_x(np.pi / 2))


def test_camera_transform_keeps_what_the_camera_sees():
    rng = _rng(6)
    R_cam = geometry.random_rotations(20, rng)
    c = rng.normal(size=(20, 3))
    R_obj, loc = frames.camera_w_to_blender(R_cam, c)
    assert np.allclose(np.linalg.det(R_obj), 1.0)
    # a point on the OpenCV optical axis lies on the Blender camera's local -Z axis
    p_w = c + R_cam[..., :, 2] * 3.0
    p_local = np.einsum("nji,nj->ni", R_obj, frames.points_w_to_b(p_w) - loc)
    assert np.allclose(p_local, [0, 0, -3.0])
    # image "down" (OpenCV +Y) is the Blender camera's local -Y
    down_local = np.einsum("nji,nj->ni", R_obj, frames.points_w_to_b(R_cam[..., :, 1]))
    assert np.allclose(down_local, [0, -1.0, 0])
    R_back, c_back = frames.camera_blender_to_w(R_obj, loc)
    assert np.allclose(R_back, R_cam) and np.allclose(c_back, c)


def test_focal_lens_and_fov():
    assert np.isclose(frames.focal_to_lens(1000.0, 1920), 1000.0 * 36.0 / 1920)
    assert np.isclose(frames.lens_to_focal(frames.focal_to_lens(812.5, 1280), 1280), 812.5)
    f = frames.fov_to_focal(np.radians(60.0), 1280)
    assert np.isclose(frames.focal_to_fov(f, 1280), np.radians(60.0))
    assert np.isclose(f, 640 / np.tan(np.radians(30.0)))


def test_project_points_matches_pinhole():
    K = frames.intrinsics_matrix(500.0, 640, 360)
    R_cam = geometry.rot_y(0.3)
    c = np.array([0.2, -1.0, -4.0])
    x = np.array([[0.1, -0.5, 1.0], [0.0, 0.0, 0.0]])
    out = frames.project_points(x, R_cam, c, K)
    xc = (x - c) @ R_cam
    assert np.allclose(out[:, 0], 500 * xc[:, 0] / xc[:, 2] + 320)
    assert np.allclose(out[:, 1], 500 * xc[:, 1] / xc[:, 2] + 180)
    assert np.allclose(out[:, 2], xc[:, 2])


@pytest.mark.parametrize("n", [0, 1])
def test_empty_and_single(n):
    R = geometry.random_rotations(max(n, 1), _rng())[:n]
    assert geometry.matrix_to_quat(R).shape == (n, 4)
    assert geometry.matrix_to_axis_angle(R).shape == (n, 3)


def test_best_rotation_recovers_rotations_and_never_reflects():
    from watch_blender.core.geometry import best_rotation, random_rotations

    rng = np.random.default_rng(3)
    R = random_rotations(4, rng)
    a = rng.normal(size=(4, 30, 3))
    b = a @ np.swapaxes(R, 1, 2) + rng.normal(0, 1e-3, (4, 30, 3))
    assert np.allclose(best_rotation(a, b), R, atol=1e-2)
    w = np.ones((4, 30))
    w[:, :10] = 0.0  # zero-weight points do not count
    b_bad = b.copy()
    b_bad[:, :10] = rng.normal(size=(4, 10, 3))
    assert np.allclose(best_rotation(a, b_bad, w), R, atol=1e-2)
    mirrored = a * [1.0, 1.0, -1.0]  # the best orthogonal map is a reflection: a rotation is returned
    assert np.allclose(np.linalg.det(best_rotation(a, mirrored)), 1.0)


def test_turns_to_dot_reach_the_target_dot_product() -> None:
    from watch_blender.core.geometry import axis_angle_to_matrix, turns_to_dot

    rng = np.random.default_rng(5)
    u, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    # a reachable target: the dot product after some turn
    target = np.einsum("ni,nij,nj->n", u, axis_angle_to_matrix(axis * rng.uniform(-3, 3, (50, 1))), v)
    roots = turns_to_dot(u, v, axis, target)
    assert roots.shape == (50, 2)
    for k in range(2):
        R = axis_angle_to_matrix(axis * roots[:, k : k + 1])
        np.testing.assert_allclose(np.einsum("ni,nij,nj->n", u, R, v), target, atol=1e-9)


def test_random_rotations_are_scipys_without_scipy():
    """core.geometry.random_rotations draws what scipy's Rotation.random drew (core imports no scipy)."""
    from scipy.spatial.transform import Rotation

    for seed, n in ((0, 1), (1, 7), (2, 500)):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        R = geometry.random_rotations(n, a)
        assert np.allclose(R, Rotation.random(n, random_state=b).as_matrix(), atol=1e-12)
        assert a.random() == b.random()  # the same draws from the generator
        assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
