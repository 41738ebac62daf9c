"""Grounding (core.model.floor, core.model.ground_solve, core.model.grounding): the floor found from
the body, gravity corrected with it, planted feet that stay, travel from the legs.

The inputs are what the network gives on real footage, made from a known walk: speeds at half the
truth, a camera tilted by several degrees whose roll-pitch wanders frame to frame, a camera-space
depth off by a wrong focal guess, contacts with a share of wrong labels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from training.metrics import path_length
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.geometry import rot_x, rot_y, rot_z
from watch_blender.core.heading import integrate_velocity, local_velocity
from watch_blender.core.model import floor as floor_mod
from watch_blender.core.model.decoder import Decoded
from watch_blender.core.model.ground_solve import sole_offsets
from watch_blender.core.model.grounding import ground_motion
from watch_blender.core.result import load_result
from watch_blender.core.skeleton import forward_kinematics
from watch_blender.core.soles import sole_points

REST = default_rest_joints()[:22]


SAMPLE_TRUTH = Path(__file__).resolve().parent.parent / "samples" / "sample_truth.npz"


def walk() -> dict[str, np.ndarray]:
    """The bundled sample's true motion (a CMU walk with turns, 8 s at 30 Hz, in the repository),
    moved so that its planted soles are on W's floor y = 0 about six metres in front of a camera at
    the origin. -> local_rot (T, 22, 3, 3), pelvis_w (T, 3), contact (T, 6)."""
    r = load_result(SAMPLE_TRUTH)
    local = r.local_rotations()[:, :22]
    pel = r.pelvis_w.copy()
    off = sole_offsets(local, REST, 1.0)
    pel[:, 1] -= np.median((pel[:, None] + off)[..., 1].max(1))
    pel[:, [0, 2]] += np.array([0.3, 6.0]) - pel[:, [0, 2]].mean(0)
    return {"local_rot": local, "pelvis_w": pel, "contact": r.contact.astype(np.float64)}


def hops(T: int) -> dict[str, np.ndarray]:
    """Hops in place at 1.5 Hz, 0.3 s of free flight (11 cm up) in each 0.67 s, legs straight,
    soles on W's floor y = 0 between the flights, six metres in front of the camera."""
    t = np.arange(T) / 30.0
    local = np.broadcast_to(np.eye(3), (T, 22, 3, 3)).copy()
    local[:, 0] = rot_y(np.full(T, np.pi)) @ rot_x(np.full(T, np.pi))  # upright, facing the camera
    off = sole_offsets(local, REST, 1.0)
    pel = np.zeros((T, 3))
    pel[:, 1] = -off[..., 1].max(1)
    ph = (t * 1.5) % 1.0
    flight = ph < 0.45
    s = ph / 1.5  # seconds into the flight
    pel[:, 1] -= np.where(flight, 0.5 * 9.81 * s * (0.3 - s), 0.0)
    pel[:, [0, 2]] = [0.3, 6.0]
    contact = np.zeros((T, 6))
    contact[~flight, :4] = 1.0
    return {"local_rot": local, "pelvis_w": pel, "contact": contact}


def as_network(
    truth: dict, tilt_deg: float, depth_scale: float, seed: int = 0, wrong: float = 0.1
) -> tuple[Decoded, np.ndarray]:
    """What the network would decode from a static camera at (0, -1.5, 0) filming ``truth``.

    -> (Decoded, the true camera-to-W rotation (3, 3))."""
    rng = np.random.default_rng(seed)
    T = len(truth["pelvis_w"])
    R_true = rot_x(np.radians(-8.0)) @ rot_z(np.radians(2.0))  # looks 8 deg down, 2 deg roll
    c_true = np.array([0.0, -1.5, 0.0])
    wander = np.stack([rot_x(a) @ rot_z(b) for a, b in rng.normal(0, np.radians(1.5), (T, 2))])
    R_cam = rot_x(np.radians(tilt_deg)) @ R_true @ wander  # the network's roll-pitch: tilted, wandering
    R_hw_true = truth["local_rot"][:, 0]
    R_hc = np.swapaxes(R_true, -1, -2) @ R_hw_true
    tc = (truth["pelvis_w"] - c_true) @ R_true  # R_true^T (p - c) per row
    tc[:, 2] *= depth_scale  # a wrong focal guess scales the depth only
    tc += rng.normal(0, 0.01, tc.shape) * [1, 1, 10]
    R_hw = R_cam @ R_hc
    v = local_velocity(truth["pelvis_w"], R_hw_true) * 0.5  # half speed
    pel = integrate_velocity(v, R_hw, R_cam[0] @ tc[0])
    contact = truth["contact"].copy()
    flip = rng.random(contact.shape) < wrong  # a share of the contact labels wrong
    contact[flip] = 1.0 - contact[flip]
    contact = np.clip(contact * 0.9 + 0.05, 0, 1)
    dec = Decoded(truth["local_rot"][:, 1:], R_hc, tc, R_cam, R_hw, pel, np.zeros((T, 3)), contact, 1.0)
    return dec, R_true


def _grounded(truth: dict, tilt: float, depth_scale: float, wrong: float = 0.1):
    dec, R_true = as_network(truth, tilt, depth_scale, wrong=wrong)
    T = len(dec)
    cue = np.zeros((T, 4))  # a tripod: no parallax
    found = ground_motion(
        dec, REST, np.broadcast_to(np.eye(3), (T, 3, 3)), None, cue, feet=True, picture=True
    )
    return dec, R_true, found


def _soles(dec: Decoded) -> np.ndarray:
    g, pos = forward_kinematics(dec.local_rot, REST, dec.pelvis_w)
    return sole_points(g, pos, 1.0)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_walk_toward_a_tilted_static_camera_with_a_wrong_focal_guess() -> None:
    truth = walk()
    assert path_length(truth["pelvis_w"]) > 2.0  # the walk travels: the test means something
    dec, R_true, found = _grounded(truth, tilt=1.5, depth_scale=1.4)
    assert found.source == floor_mod.FLOOR_HEIGHT
    # gravity in the camera as the grounded W has it: the network's tilt, its wander averaged out
    g_true = R_true.T @ [0, 1, 0]
    err = [_angle(dec.R_cam[t].T @ [0, 1, 0], g_true) for t in range(len(dec))]
    assert max(err) < 2.0
    lowest = _soles(dec)[..., 1].max(1)  # the lowest sole point's y (W is Y down)
    planted = truth["contact"][:, :4].max(1) > 0.5
    assert np.percentile(np.abs(lowest[planted]), 90) < 0.02  # on the floor y = 0 (Blender z = 0)
    ratio = path_length(dec.pelvis_w) / path_length(truth["pelvis_w"])
    assert 0.9 < ratio < 1.1, ratio
    # the camera stands, at its height above the floor
    assert np.ptp(dec.cam_t, axis=0).max() < 0.03
    assert dec.cam_t[0, 1] == pytest.approx(-1.5, abs=0.15)


def test_hops_keep_their_flight_phase() -> None:
    truth = hops(150)
    dec, _, found = _grounded(truth, tilt=3.0, depth_scale=1.0, wrong=0.03)
    assert found.source != floor_mod.FLOOR_NONE
    flight = truth["contact"][:, 0] < 0.5
    soles = _soles(dec)
    lowest = soles[..., 1].max(1)  # the lowest sole point's y (W is Y down)
    true_rise = -truth["pelvis_w"][flight, 1] + truth["pelvis_w"][~flight, 1].mean()
    rise = -dec.pelvis_w[flight, 1] + dec.pelvis_w[~flight, 1].mean()
    assert true_rise.max() > 0.1
    # the flight is not pressed onto the floor (the network's own path rises half as high as the truth)
    assert rise.max() > 0.35 * true_rise.max()
    assert np.percentile(np.abs(lowest[~flight]), 90) < 0.02


def test_a_standing_person_stays_put() -> None:
    truth = hops(150)
    truth["pelvis_w"][:, 1] = truth["pelvis_w"][:1, 1]  # standing: no hops
    truth["contact"][:, :4] = 1.0
    dec, _, _ = _grounded(truth, tilt=4.0, depth_scale=1.2)
    T = len(dec)
    dec2, _ = as_network(truth, 4.0, 1.2)
    dec2.pelvis_w = dec2.pelvis_w + np.linspace(0, 1, T)[:, None] * [0.3, 0, 0.2]  # the network drifts
    ground_motion(dec2, REST, np.broadcast_to(np.eye(3), (T, 3, 3)), None, np.zeros((T, 4)), True, True)
    for d in (dec, dec2):
        xz = d.pelvis_w[:, [0, 2]]
        assert np.linalg.norm(xz - xz[0], axis=1).max() < 0.05


def test_floor_fit_ignores_outliers_and_keeps_gravity_without_spread() -> None:
    rng = np.random.default_rng(1)
    n = np.array([0.0, np.cos(0.05), np.sin(0.05)])  # 2.9 deg from W's down
    pts = rng.uniform(-2, 2, (200, 3))
    pts -= np.outer(pts @ n - 0.3, n)
    pts[:20] += rng.normal(0, 0.3, (20, 3))  # a fifth of the feet wrong by tens of cm
    f = floor_mod.fit_floor(pts, np.ones(len(pts)), plane=True)
    assert (
        f.source == floor_mod.FLOOR_PLANE
        and _angle(f.normal, n) < 0.5
        and f.d == pytest.approx(0.3, abs=0.01)
    )
    small = pts[20:] * [0.05, 1, 0.05]  # footprints within a few cm: the plane is not believed
    g = floor_mod.fit_floor(small, np.ones(len(small)), plane=True)
    assert g.source == floor_mod.FLOOR_HEIGHT and np.allclose(g.normal, [0, 1, 0])
    assert floor_mod.fit_floor(pts[:3], np.ones(3)).source == floor_mod.FLOOR_NONE
    h = floor_mod.fit_floor(pts, np.ones(len(pts)))  # the default: the height through the feet only
    assert h.source == floor_mod.FLOOR_HEIGHT and np.allclose(h.normal, [0, 1, 0])


def test_level_transform_puts_the_floor_at_zero_below_the_first_camera() -> None:
    n = rot_x(0.1) @ rot_z(-0.05) @ [0.0, 1.0, 0.0]
    f = floor_mod.Floor(n, 1.4, floor_mod.FLOOR_PLANE)
    R0 = rot_x(0.1) @ rot_z(-0.05)  # a camera that sees this floor as level
    Q, o = floor_mod.level_transform(f, R0, np.zeros(3))
    assert np.allclose(Q @ n, [0, 1, 0], atol=1e-9)
    c0 = Q @ (np.zeros(3) - o)
    assert np.allclose(c0, [0, -1.4, 0], atol=1e-9)  # the camera 1.4 m above the origin
    fwd = (Q @ R0)[:, 2]
    assert abs(fwd[0]) < 1e-9 and fwd[2] > 0  # the first camera's heading is kept


def test_roll_pitch_made_consistent_with_the_measured_rotation() -> None:
    rng = np.random.default_rng(2)
    T = 200
    pan = rot_y(np.linspace(0, 0.6, T))
    R_true = pan @ rot_x(-0.15)
    dR = np.swapaxes(R_true[:-1], -1, -2) @ R_true[1:]
    dR = np.concatenate([dR, dR[-1:]])
    noisy = R_true @ np.stack([rot_x(a) @ rot_z(b) for a, b in rng.normal(0, 0.07, (T, 2))])
    R_rp = floor_mod.consistent_roll_pitch(noisy, dR, travelling=False)
    g_true = np.swapaxes(R_true, -1, -2) @ [0.0, 1.0, 0.0]
    err = [_angle(R_rp[t, 1], g_true[t]) for t in range(T)]
    assert max(err) < 1.0  # 4 deg of per-frame wander averaged out


def test_the_picture_carries_a_walk_toward_the_camera_that_the_legs_swing_short(monkeypatch) -> None:
    """Toward the camera the network's legs swing short (hips and knees at half their angles here),
    so planted feet alone carry the body too short a way; the picture's depth rows (ground_solve.DEPTH,
    tighter than the earlier fusion's 0.3) hold the walk where the depth is right (depth_scale 1)."""
    from watch_blender.core.geometry import axis_angle_to_matrix, matrix_to_axis_angle
    from watch_blender.core.model import ground_solve

    truth = walk()
    centre = np.array([0.3, 0.0, 6.0])
    turn = rot_y(np.pi / 2)  # the sample walks across the view: turned, it walks in depth
    local = truth["local_rot"].copy()
    local[:, 0] = turn @ local[:, 0]
    for j in (1, 2, 4, 5):  # hips and knees
        local[:, j] = axis_angle_to_matrix(0.5 * matrix_to_axis_angle(local[:, j]))
    toward = {**truth, "local_rot": local, "pelvis_w": (truth["pelvis_w"] - centre) @ turn.T + centre}
    assert np.ptp(toward["pelvis_w"][:, 2]) > 2.0

    def travel() -> float:
        dec, _ = as_network(toward, 0.0, 1.0)
        T = len(dec)
        still = np.broadcast_to(np.eye(3), (T, 3, 3))
        ground_motion(dec, REST, still, None, np.zeros((T, 4)), feet=True, picture=True)
        return path_length(dec.pelvis_w) / path_length(toward["pelvis_w"])

    now = travel()
    monkeypatch.setattr(ground_solve, "DEPTH", 0.3)
    loose = travel()
    assert now > 0.65 and now > loose + 0.05, (now, loose)
