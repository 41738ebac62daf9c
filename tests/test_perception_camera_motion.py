"""Camera motion: synthetic geometry (fast) and ground truth on rendered pixels (bpy, Workbench).

Rendered figures, their tolerances (aims of the issue) and what is measured:
- pan + tilt + roll with handheld shake, 320x180: median per-frame rotation error < 0.1 deg
- dolly (sideways/forward translation with a slow pan): median rotation error < 0.1 deg, the
  translation direction is flagged valid and within 20 deg (median) of the true one
- 10 s of panning (300 frames, 256x144, 12 deg/s): heading drift of the integrated rotation < 2 deg
- a static camera is detected as static; a panning one is not
"""

from __future__ import annotations

import numpy as np
import pytest

from watch_blender.core.frames import camera_blender_to_w, camera_w_to_blender, intrinsics_matrix
from watch_blender.core.geometry import random_rotations, rot_x, rot_y, rotation_angle
from watch_blender.core.heading import heading_of, integrate_angular_velocity
from watch_blender.core.perception.camera_motion import PairTracks, estimate_camera_motion, solve_pair
from watch_blender.core.perception.camera_sources import from_camera_rotations, from_gyro_csv, static_camera
from watch_blender.core.perception.video import iter_frames, probe_video

W, H = 320, 180
F = 277.0  # 60 deg horizontal field of view at 320 px


def _rot_err_deg(dR_est: np.ndarray, dR_true: np.ndarray) -> np.ndarray:
    return np.rad2deg(rotation_angle(np.einsum("tji,tjk->tik", dR_est, dR_true)))


def _true_steps(R: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dR = np.einsum("tji,tjk->tik", R[:-1], R[1:])
    step = np.einsum("tji,tj->ti", R[:-1], c[1:] - c[:-1])
    return dR, step / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-12)


# ---------------------------------------------------------------- synthetic geometry (no render)


def _project(X, R, c, K):
    x = (X - c) @ R  # x_C = R^T (x_W - c)
    return x[:, :2] / x[:, 2:] * K[0, 0] + K[:2, 2]


@pytest.mark.parametrize("translate", [False, True])
def test_solve_pair_on_projected_points(translate):
    rng = np.random.default_rng(1)
    K = intrinsics_matrix(F, W, H)
    X = rng.uniform([-6, -3, 2], [6, 1.5, 8], (400, 3))
    R0 = rot_x(0.05)
    dR = rot_y(np.deg2rad(0.8)) @ rot_x(np.deg2rad(-0.3))
    R1 = R0 @ dR
    c0 = np.zeros(3)
    c1 = np.array([0.08, 0.0, 0.05]) if translate else c0
    p0, p1 = _project(X, R0, c0, K), _project(X, R1, c1, K)
    p1 = p1 + rng.normal(0, 0.05, p1.shape)
    # a person-sized blob of points inside the box moving on its own must be ignored
    box = np.array([160.0, 90.0, 60.0])
    blob = rng.uniform(box[:2] - 25, box[:2] + 25, (150, 2))
    pm = solve_pair(
        PairTracks(np.vstack([p0, blob]), np.vstack([p1, blob + [6.0, -4.0]])), K, 1.0, box, box, rng
    )
    assert np.rad2deg(rotation_angle(pm.dR.T @ dR)) < 0.05
    assert pm.trans_valid == translate
    if translate:
        true_dir = R0.T @ (c1 - c0)
        true_dir /= np.linalg.norm(true_dir)
        assert np.rad2deg(np.arccos(np.clip(pm.trans_dir @ true_dir, -1, 1))) < 5.0


def test_a_few_background_tracks_give_a_rotation_never_a_translation():
    """A white studio wall leaves a dozen tracks: the essential model on them turned a tripod by up
    to 2 deg a frame and saw translation; under ``_MIN_ESSENTIAL_TRACKS`` only the rotation is fitted."""
    from watch_blender.core.perception.camera_motion import _MIN_ESSENTIAL_TRACKS

    K = intrinsics_matrix(F, W, H)
    X = np.random.default_rng(3).uniform([-6, -3, 2], [6, 1.5, 8], (400, 3))
    c1 = np.array([0.08, 0.0, 0.05])
    p0, p1 = _project(X, np.eye(3), np.zeros(3), K), _project(X, np.eye(3), c1, K)
    for n, translates in ((_MIN_ESSENTIAL_TRACKS - 5, False), (_MIN_ESSENTIAL_TRACKS + 60, True)):
        rng = np.random.default_rng(4)
        pm = solve_pair(PairTracks(p0[:n], p1[:n] + rng.normal(0, 0.05, (n, 2))), K, 1.0, rng=rng)
        assert pm is not None and pm.trans_valid == translates, n
        assert np.rad2deg(rotation_angle(pm.dR)) < 2.0, n  # the parallax is not taken for a large turn


def _pairs(K, steps, c_steps=None, seed=2):
    """Matches of a static scene for a camera turning by ``steps`` (P, 3, 3) and moving ``c_steps``."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-30, -6, 3], [30, 3, 12], (3000, 3))
    R, c, out = np.eye(3), np.zeros(3), []
    for k, dR in enumerate(steps):
        R1 = R @ dR
        c1 = c if c_steps is None else c + c_steps[k]
        p0, p1 = _project(X, R, c, K), _project(X, R1, c1, K)
        inside = np.all((p0 >= 0) & (p0 < [W, H]) & (p1 >= 0) & (p1 < [W, H]), axis=1)  # what a tracker sees
        p0, p1 = p0[inside], p1[inside]
        out.append(PairTracks(p0, p1 + rng.normal(0, 0.05, p1.shape)))
        R, c = R1, c1
    return out


def _solve(pairs, f0, estimate_focal):
    from watch_blender.core.perception.camera_motion import PairSolver

    solver = PairSolver(f0, W, H, 1.0, estimate_focal=estimate_focal)
    for p in pairs:
        solver.add(p, None, None)
    return solver.finish(len(pairs) + 1)


@pytest.mark.parametrize("guess_factor", [0.8, 1.5])
def test_the_focal_length_is_measured_from_a_rotating_camera(guess_factor):
    K_true = intrinsics_matrix(F, W, H)
    # a slow pan with some tilt (a fast one under a badly wrong guess shows parallax-like residuals
    # and is solved with the essential matrix, which does not measure f)
    steps = [rot_y(np.deg2rad(0.5)) @ rot_x(np.deg2rad(0.2 * np.sin(k / 3))) for k in range(30)]
    pairs = _pairs(K_true, steps)
    f0 = guess_factor * F
    guessed = _solve(pairs, f0, estimate_focal=False)
    measured = _solve(pairs, f0, estimate_focal=True)
    assert guessed.focal_px == f0 and "focal" not in guessed.extra
    assert measured.extra["focal"]["estimated"] and abs(measured.focal_px / F - 1) < 0.04, measured.focal_px
    # the pairs are solved again with the measured focal length: the pan comes out right
    true = np.stack(steps)
    err_guess = np.median(_rot_err_deg(guessed.dR[:30], true))
    err = np.median(_rot_err_deg(measured.dR[:30], true))
    assert err < 0.02 and err_guess > 0.05, (err, err_guess)  # 0.5 deg steps, 20-50 % focal error


def test_the_focal_guess_stays_without_rotation_to_measure_it():
    K = intrinsics_matrix(F, W, H)
    f0 = 1.5 * F
    # a camera that only moves sideways: every pair shows parallax, none is a pure rotation
    dolly = _pairs(K, [np.eye(3)] * 20, [np.array([0.1, 0.0, 0.02])] * 20)
    m = _solve(dolly, f0, estimate_focal=True)
    assert m.focal_px == f0 and not m.extra["focal"]["estimated"]
    # a few rotating pairs are not enough
    m = _solve(_pairs(K, [rot_y(np.deg2rad(1.5))] * 4), f0, estimate_focal=True)
    assert m.focal_px == f0 and "informative" in m.extra["focal"]["reason"]


def test_a_camera_that_starts_turning_late_is_measured_when_it_does(monkeypatch):
    from watch_blender.core.perception import camera_motion

    monkeypatch.setattr(camera_motion, "CALIBRATION_PAIRS", 10)
    K_true = intrinsics_matrix(F, W, H)
    pan = [rot_y(np.deg2rad(0.5)) @ rot_x(np.deg2rad(0.2 * np.sin(k / 3))) for k in range(30)]
    steps = [np.eye(3)] * 10 + pan  # ten frames of dolly first: nothing to measure f from
    moves = [np.array([0.1, 0.0, 0.02])] * 10 + [np.zeros(3)] * 30
    m = _solve(_pairs(K_true, steps, moves), 1.5 * F, estimate_focal=True)
    assert m.extra["focal"]["estimated"] and m.extra["focal"]["from_pairs"] == 20  # the second try
    assert abs(m.focal_px / F - 1) < 0.04
    assert np.median(_rot_err_deg(m.dR[10:40], np.stack(pan))) < 0.02


def test_a_slightly_translating_camera_keeps_its_rotation_when_the_focal_length_is_known():
    from watch_blender.core.perception.camera_motion import pair_rng

    K = intrinsics_matrix(F, W, H)
    # a drifting pan: 0.6 deg and 1 cm of sideways travel per frame, too little parallax for the
    # strict test, enough to bias a rotation-only fit
    steps = [rot_y(np.deg2rad(0.6))] * 20
    pairs = _pairs(K, steps, [np.array([0.01, 0.0, 0.0])] * 20, seed=5)
    true = np.stack(steps)
    err = {}
    for known in (False, True):
        ms = [solve_pair(p, K, 1.0, rng=pair_rng(t), focal_known=known) for t, p in enumerate(pairs)]
        err[known] = np.mean(_rot_err_deg(np.stack([m.dR for m in ms]), true))
        if known:  # the lower bar takes the rotation, not the translation direction
            assert all(m.trans_valid == (np.linalg.norm(m.trans_dir) > 0) for m in ms)
    assert err[True] < 0.5 * err[False] and err[True] < 0.04, err


def test_the_pair_solver_measures_the_focal_length_then_solves_with_it():
    from watch_blender.core.perception.camera_motion import PairSolver

    K_true = intrinsics_matrix(F, W, H)
    steps = [rot_y(np.deg2rad(0.5)) @ rot_x(np.deg2rad(0.2 * np.sin(k / 3))) for k in range(30)]
    solver = PairSolver(1.3 * F, W, H, 1.0, estimate_focal=True)
    for p in _pairs(K_true, steps):
        solver.add(p, None, None)
    cm = solver.finish(31)
    assert cm.extra["focal"]["estimated"] and cm.extra["focal"]["from_pairs"] == 30
    assert abs(cm.focal_px / F - 1) < 0.04 and solver.focal_known
    assert np.median(_rot_err_deg(cm.dR[:30], np.stack(steps))) < 0.02
    # a user's focal length is used as it is
    known = PairSolver(F, W, H, 1.0, focal_known=True)
    known.add(_pairs(K_true, steps[:1])[0], None, None)
    assert known.finish(2).focal_px == F and "focal" not in known.finish(2).extra


def test_camera_sources_agree_with_conventions(tmp_path):
    rng = np.random.default_rng(2)
    T = 12
    R = random_rotations(T, rng)
    c = rng.normal(size=(T, 3))
    # an existing Blender camera's animation, as the Blender side will pass it
    R_obj, loc = camera_w_to_blender(R, c)
    R_w, c_w = camera_blender_to_w(R_obj, loc)
    cm = from_camera_rotations(R_w, 500.0, c_w).check(T)
    dR, d = _true_steps(R, c)
    assert _rot_err_deg(cm.dR[:-1], dR).max() < 1e-6
    np.testing.assert_allclose(cm.dR[-1], cm.dR[-2])
    np.testing.assert_allclose(cm.trans_dir[:-1], d, atol=1e-9)
    assert cm.trans_valid.all() and not cm.is_static and cm.source == "camera_track"

    from watch_blender.core.geometry import matrix_to_axis_angle, matrix_to_quat

    q = matrix_to_quat(R)
    rows = "\n".join(f"{i},{q[i, 0]},{q[i, 1]},{q[i, 2]},{q[i, 3]}" for i in range(T))
    (tmp_path / "q.csv").write_text("frame,qw,qx,qy,qz\n" + rows)
    g = from_gyro_csv(tmp_path / "q.csv", T, 30.0, 500.0)
    assert _rot_err_deg(g.dR[:-1], dR).max() < 1e-6 and g.source == "gyro_csv"

    w = matrix_to_axis_angle(dR) * 30.0  # rad/s over a 30 fps frame
    rows = "\n".join(f"{i + 5},{w[i, 0]},{w[i, 1]},{w[i, 2]}" for i in range(T - 1))
    (tmp_path / "w.csv").write_text("frame,wx,wy,wz\n" + rows)
    g = from_gyro_csv(tmp_path / "w.csv", T - 1, 30.0, 500.0, first_frame=5)
    assert _rot_err_deg(g.dR, dR).max() < 1e-6

    from watch_blender.core.errors import InputFormatError

    with pytest.raises(InputFormatError, match="no row for frames"):
        from_gyro_csv(tmp_path / "w.csv", T, 30.0, 500.0, first_frame=5)
    (tmp_path / "bad.csv").write_text("time,gx,gy\n1,2,3\n")
    with pytest.raises(InputFormatError, match="header"):
        from_gyro_csv(tmp_path / "bad.csv", 1, 30.0, 500.0)
    with pytest.raises(InputFormatError, match="covers 5 frames"):
        static_camera(5, 500.0).check(6)
    s = static_camera(5, 500.0)
    assert s.is_static and np.allclose(s.dR, np.eye(3)) and not s.trans_valid.any()


# ---------------------------------------------------------------- rendered ground truth (bpy)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    pytest.importorskip("bpy")
    from training.render.camera_paths import smooth_path
    from training.render.room import render_room_clip

    out = tmp_path_factory.mktemp("camera_clips")
    specs = {
        "shake": (45, W, H, F, dict(pan_deg_s=15, tilt_deg_s=-6, roll_deg_s=8, shake_deg=1.0, shake_m=0.005)),
        "dolly": (40, W, H, F, dict(velocity_m_s=(1.2, 0.0, 0.8), pan_deg_s=5, start=(0.0, 0.0, -3.0))),
        "static": (15, W, H, F, dict()),
        "long_pan": (300, 256, 144, 222.0, dict(pan_deg_s=12, shake_deg=0.3)),
    }
    clips = {}
    for name, (T, w, h, f, kw) in specs.items():
        R, c = smooth_path(T, fps=30.0, seed=3, **kw)
        clips[name] = render_room_clip(str(out / f"{name}.avi"), R, c, f, w, h, lighting="FLAT")
    return clips


def _estimate(clip):
    info = probe_video(clip.path)
    frames = (f for _, f in iter_frames(clip.path, info=info))
    return estimate_camera_motion(frames, info.frame_count, info.width, info.height, clip.focal_px)


@pytest.mark.slow
@pytest.mark.blender
def test_rotation_with_handheld_shake(rendered):
    clip = rendered["shake"]
    cm = _estimate(clip).check(len(clip.R_cam))
    dR, _ = _true_steps(clip.R_cam, clip.c)
    err = _rot_err_deg(cm.dR[:-1], dR)
    assert np.median(err) < 0.1, np.median(err)
    assert err.max() < 0.5
    assert not cm.is_static and cm.confidence.min() > 50


@pytest.mark.slow
@pytest.mark.blender
def test_dolly_translation_direction(rendered):
    clip = rendered["dolly"]
    cm = _estimate(clip)
    dR, d = _true_steps(clip.R_cam, clip.c)
    err = _rot_err_deg(cm.dR[:-1], dR)
    assert np.median(err) < 0.1, np.median(err)
    assert cm.trans_valid[:-1].mean() > 0.8
    ok = cm.trans_valid[:-1]
    ang = np.rad2deg(np.arccos(np.clip(np.sum(cm.trans_dir[:-1][ok] * d[ok], axis=1), -1, 1)))
    assert np.median(ang) < 20.0, np.median(ang)


@pytest.mark.slow
@pytest.mark.blender
def test_static_camera_detected(rendered):
    assert _estimate(rendered["static"]).is_static
    assert not _estimate(rendered["shake"]).is_static


@pytest.mark.slow
@pytest.mark.blender
def test_heading_drift_over_ten_seconds_of_panning(rendered):
    clip = rendered["long_pan"]
    cm = _estimate(clip)
    R_est = integrate_angular_velocity(cm.dR, clip.R_cam[0])
    drift = np.rad2deg(rotation_angle(heading_of(R_est[-1]).T @ heading_of(clip.R_cam[-1])))
    total = np.rad2deg(rotation_angle(clip.R_cam[0].T @ clip.R_cam[-1]))
    assert total > 100.0  # it really panned
    assert drift < 2.0, drift


@pytest.mark.slow
@pytest.mark.blender
def test_the_focal_length_measured_on_rendered_panning(rendered):
    clip = rendered["long_pan"]
    info = probe_video(clip.path)
    frames = (f for _, f in iter_frames(clip.path, info=info))
    guess = 1.6 * clip.focal_px
    cm = estimate_camera_motion(frames, info.frame_count, info.width, info.height, guess, estimate_focal=True)
    assert abs(cm.focal_px / clip.focal_px - 1) < 0.08, (cm.focal_px, clip.focal_px)
    R_est = integrate_angular_velocity(cm.dR, clip.R_cam[0])
    drift = np.rad2deg(rotation_angle(heading_of(R_est[-1]).T @ heading_of(clip.R_cam[-1])))
    assert drift < 6.0, drift  # with the guess kept the 100+ deg pan would come out ~40 deg short
