"""The foot-lock post-process: the pelvis lock, the contact phases, the leg IK and the pins."""

from __future__ import annotations

import numpy as np
from model_helpers import oracle_outputs

from training.synthetic import synthetic_sequence
from watch_blender.core.geometry import axis_angle_to_matrix, rotation_angle, sixd_to_matrix
from watch_blender.core.model.decoder import decode
from watch_blender.core.model.foot_lock import (
    PIN_SMOOTH_SIGMA,
    contact_phases,
    lock_pelvis,
    pin_feet,
    pin_weights,
    rotation_between,
    two_bone_ik,
)
from watch_blender.core.model.output_layout import CONTACT_JOINTS
from watch_blender.core.model.smoothing import gaussian_smooth
from watch_blender.core.skeleton import forward_kinematics


def _walk_in_place(T: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A walking pose whose pelvis stays put, so a planted foot is always within the leg's reach."""
    seq = synthetic_sequence(T, np.random.default_rng(seed), "static")
    local = np.concatenate([seq["R_hw"][:, None], sixd_to_matrix(seq["body_pose"])], 1)
    return local, np.repeat(seq["pelvis_w"][:1], T, 0), seq["rest_joints"]


def _speed(x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(x, axis=0), axis=-1)


def _standing(T: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One decoded pose held for T frames: a foot in contact moves only with the pelvis."""
    seq = synthetic_sequence(T, np.random.default_rng(seed), "static")
    dec = decode(oracle_outputs(seq), seq["cam_angvel"], seq["bbox"], seq["valid"])
    return np.repeat(dec.local_rot[:1], T, 0), np.repeat(dec.pelvis_w[:1], T, 0), seq["rest_joints"]


def test_pelvis_lock_stops_static_feet_and_keeps_moving_ones() -> None:
    local, pelvis, rest = _standing(120, 1)
    rng = np.random.default_rng(2)
    drift = np.cumsum(rng.normal(0, 0.01, (120, 3)), 0)  # a sliding, noisy trajectory
    contact = np.zeros((120, 6))
    contact[:, 1] = 1.0  # left foot planted all the time
    locked = lock_pelvis(local, pelvis + drift, contact, rest)
    _, j = forward_kinematics(local, rest, locked)
    assert np.abs(np.diff(j[:, CONTACT_JOINTS[1]], axis=0)).max() < 1e-9
    no = lock_pelvis(local, pelvis + drift, np.zeros((120, 6)), rest)
    assert np.allclose(no, pelvis + drift)
    assert np.allclose(locked[0], (pelvis + drift)[0])


def test_contact_phases_use_hysteresis() -> None:
    p = np.array([0.1, 0.6, 0.4, 0.35, 0.2, 0.45, 0.4, 0.1, 0.9, 0.9])
    # 0.4 / 0.35 hold the first phase; 0.45 / 0.4 never reach the threshold; the last runs to the end
    assert contact_phases(p, 0.5, 0.3) == [(1, 4), (8, 10)]
    assert contact_phases(np.zeros(5)) == []
    w = pin_weights(2, 10, 12, edge=2)
    assert w[:2].sum() == 0 and w[10:].sum() == 0 and np.allclose(w[4:8], 1.0)
    assert 0 < w[2] < w[3] < 1.0 and w[9] == w[2]


def test_rotation_between_and_two_bone_ik_reach_the_target() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    R = rotation_between(a, b)
    ua, ub = a / np.linalg.norm(a, axis=1, keepdims=True), b / np.linalg.norm(b, axis=1, keepdims=True)
    assert np.allclose(np.einsum("nij,nj->ni", R, ua), ub, atol=1e-9)
    # a leg (thigh 0.4 m, shin 0.4 m) bent a little, and targets within reach, one of them straight below
    hip = np.zeros((20, 3))
    knee = np.tile([0.0, -0.4, 0.02], (20, 1))
    ankle = np.tile([0.0, -0.8, 0.0], (20, 1))
    target = np.c_[rng.uniform(-0.2, 0.2, (20, 2)), rng.uniform(-0.7, -0.3, 20)][:, [0, 2, 1]]
    target[0] = [0.0, -0.6, 0.0]
    thigh, shin = two_bone_ik(hip, knee, ankle, target, np.tile([1.0, 0, 0], (20, 1)))
    knee_new = hip + np.einsum("nij,nj->ni", thigh, knee - hip)
    ankle_new = knee_new + np.einsum("nij,nj->ni", thigh @ shin, ankle - knee)
    assert np.abs(ankle_new - target).max() < 1e-6
    assert np.allclose(np.linalg.norm(knee_new - hip, axis=1), np.linalg.norm(knee - hip, axis=1))
    assert np.allclose(np.linalg.norm(ankle_new - knee_new, axis=1), np.linalg.norm(ankle - knee, axis=1))
    # a straight leg (heel strike) asked to shorten flexes about the knee's axis: knee forward, never back
    straight = (np.zeros((1, 3)), np.array([[0.0, -0.4, 0.0]]), np.array([[0.0, -0.8, 0.0]]))
    thigh, shin = two_bone_ik(*straight, np.array([[0.0, -0.7, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    knee_new = thigh[0] @ straight[1][0]
    ankle_new = knee_new + thigh[0] @ shin[0] @ (straight[2][0] - straight[1][0])
    assert knee_new[2] > 0.1 and abs(knee_new[0]) < 1e-9 and np.allclose(ankle_new, [0.0, -0.7, 0.0])
    # out of reach: the leg straightens towards the target instead of breaking
    far = np.tile([0.0, -2.0, 0.0], (20, 1))
    thigh, shin = two_bone_ik(hip, knee, ankle, far, np.tile([1.0, 0, 0], (20, 1)))
    assert np.all(np.isfinite(thigh)) and np.all(np.isfinite(shin))


def test_pins_hold_planted_feet_and_leave_the_rest() -> None:
    local, pelvis, rest = _walk_in_place(90, 0)
    rng = np.random.default_rng(1)
    noisy = local.copy()
    for j in (1, 2, 4, 5, 7, 8):  # leg and foot rotations shaken by a few degrees every frame
        noisy[:, j] = axis_angle_to_matrix(rng.normal(0, 0.03, (90, 3))) @ noisy[:, j]
    contact = np.zeros((90, 6))
    contact[10:50, 0] = contact[10:50, 1] = 1.0  # left ankle and toe planted: a flat foot
    contact[55:80, 3] = 1.0  # right toe only
    out = pin_feet(noisy, pelvis, contact, rest)
    g0, before = forward_kinematics(noisy, rest, pelvis)
    g1, after = forward_kinematics(out, rest, pelvis)
    inner = slice(16, 44)  # inside the phase, past the fade-in and the smoothing (3 sigma)
    assert _speed(after[inner, 7]).max() < 2e-3 < _speed(before[inner, 7]).max()
    assert _speed(after[inner, 10]).max() < 2e-3  # the toe too: the flat foot's orientation is held
    # on the toe only the ankle's smoothed track carries the foot's predicted wobble: slower, not still
    assert _speed(after[61:74, 11]).mean() < 0.5 * _speed(before[61:74, 11]).mean()
    # the pelvis, the spine and the arms are untouched; the legs keep their bone lengths
    assert np.allclose(
        out[:, [0, 3, 6, 9, 12, 15, 16, 17, 18, 19, 20, 21]],
        noisy[:, [0, 3, 6, 9, 12, 15, 16, 17, 18, 19, 20, 21]],
    )
    for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)):
        assert np.allclose(
            np.linalg.norm(after[:, a] - after[:, b], axis=1),
            np.linalg.norm(before[:, a] - before[:, b], axis=1),
        )
    assert np.allclose(np.linalg.det(out), 1.0)
    # with no contact the ankles follow their own predicted track, smoothed over PIN_SMOOTH_SIGMA
    none = pin_feet(noisy, pelvis, np.zeros((90, 6)), rest)
    _, free = forward_kinematics(none, rest, pelvis)
    for ankle in (7, 8):
        assert np.abs(free[:, ankle] - gaussian_smooth(before[:, ankle], PIN_SMOOTH_SIGMA)).max() < 1e-6
    assert np.abs(rotation_angle(np.swapaxes(none[:, 0], -1, -2) @ noisy[:, 0])).max() < 1e-12


def test_pelvis_lock_then_pins_stop_a_sliding_foot_and_keep_short_input() -> None:
    local, pelvis, rest = _walk_in_place(60, 3)
    contact = np.zeros((60, 6))
    contact[:, 0] = contact[:, 1] = 1.0
    sliding = pelvis + np.linspace(0, 0.5, 60)[:, None]
    pel = lock_pelvis(local, sliding, contact, rest)
    loc = pin_feet(local, pel, contact, rest)
    _, j = forward_kinematics(loc, rest, pel)
    _, j0 = forward_kinematics(local, rest, sliding)
    assert _speed(j[:, 7]).mean() < 1e-3 < 5e-3 < _speed(j0[:, 7]).mean()
    one_p = lock_pelvis(local[:1], pelvis[:1], contact[:1], rest)
    one_l = pin_feet(local[:1], one_p, contact[:1], rest)
    assert np.allclose(one_l, local[:1]) and np.allclose(one_p, pelvis[:1])


def test_pelvis_lock_does_not_pass_a_pose_glitch_on_to_the_pelvis() -> None:
    local, pelvis, rest = _standing(60, 4)
    contact = np.zeros((60, 6))
    contact[:, 1] = 1.0  # left foot planted throughout
    glitch = local.copy()
    glitch[30:33, 0] = (
        axis_angle_to_matrix(np.array([0.0, np.pi, 0.0])) @ local[30:33, 0]
    )  # turned round 3 frames
    sliding = pelvis + np.linspace(0, 0.3, 60)[:, None] * np.array([1.0, 0.0, 0.0])  # 5 mm a frame
    locked = lock_pelvis(glitch, sliding, contact, rest)
    steps = _speed(locked)
    assert steps.max() < 0.1  # metres: the body turned round, the pelvis does not jump with it
    _, j = forward_kinematics(glitch, rest, locked)
    calm = np.r_[0:28, 34:59]  # away from the glitch the slide is still taken out
    assert _speed(j[:, CONTACT_JOINTS[1]])[calm].max() < 1e-9
