"""Metrics (GVHMR definitions) on motions with known errors, and the evaluation harness."""

from __future__ import annotations

import numpy as np
import pytest
from model_helpers import OracleRunner, oracle_outputs

from evaluation.evaluate import ROWS, Row, evaluate_protocols, evaluate_sequence, format_table
from training import metrics as M
from training.synthetic import film, procedural_motion, synthetic_sequence
from watch_blender.core.geometry import random_rotations, rot_y


def _walk(T: int = 250, seed: int = 0) -> np.ndarray:
    seq = synthetic_sequence(T, np.random.default_rng(seed), "static")
    return seq["joints_w"].astype(np.float64)


def test_perfect_prediction_scores_zero() -> None:
    j = _walk()
    out = M.sequence_metrics(j, j, j, j)
    for k in ("WA-MPJPE100", "W-MPJPE100", "RTE", "PA-MPJPE", "MPJPE", "Accel"):
        assert out[k] == pytest.approx(0.0, abs=1e-6), k
    # GVHMR's foot sliding counts any motion below 1 cm/frame: the truth itself scores its own creep
    assert 0.0 < out["FootSliding"] < 10.0


def test_alignments_remove_what_they_should() -> None:
    j = _walk()
    R = random_rotations(1, np.random.default_rng(1))[0]
    moved = 1.3 * j @ R.T + np.array([1.0, -2.0, 3.0])  # similarity: WA and W (first-two) align it away
    wa, w2 = M.w_mpjpe(moved, j)
    assert wa.max() < 1e-6 and w2.max() < 1e-6
    assert M.pa_mpjpe(moved, j).max() < 1e-6
    assert M.mpjpe(j + [0.5, 0.0, 0.0], j).max() < 1e-9  # hip-centred
    assert M.mpjpe(moved, j).mean() > 50.0  # rotation and scale are not removed by MPJPE


def test_known_errors_give_known_numbers() -> None:
    j = _walk()
    off = j.copy()
    off[:, 3] += [0.0, 0.0, 0.01]  # one of 22 joints off by 1 cm
    assert M.jpe(off, j).mean() * 1000 == pytest.approx(10.0 / 22, rel=1e-6)
    # a drifting root: after 100 frames (chunk restart) W-MPJPE restarts
    T = len(j)
    drift = j + (np.arange(T) * 0.001)[:, None, None] * np.array([1.0, 0.0, 0.0])
    wa, w2 = M.w_mpjpe(drift, j)
    assert w2[99] > w2[10] and w2[100] < w2[99]
    # RTE: a root trajectory scaled by 1.1 (rigid alignment cannot remove scale)
    root = j[:, 0]
    r = M.rte(root * 1.1, root)
    assert r.mean() > 0.5
    # jitter: third difference of a cubic path x = a t^3 is 6 a per frame^3
    t = np.arange(40, dtype=np.float64)
    cubic = np.zeros((40, 2, 3))
    cubic[:, :, 0] = (1e-5 * t**3)[:, None]
    assert M.jitter(cubic, 30.0) == pytest.approx(np.full(37, 6e-5 * 30**3 / 10.0))
    # accel error: a constant acceleration of 1 mm/frame^2 on every joint -> 0.9 m/s^2 at 30 fps
    tt = np.arange(T, dtype=np.float64)
    acc = j.copy()
    acc[:, 3:] += (0.5e-3 * tt**2)[:, None, None] * np.array([1.0, 0, 0])
    e = M.accel_error(acc, j, 30.0)
    assert e.mean() == pytest.approx(1e-3 * 900 * 19 / 22, rel=1e-6)


def test_foot_sliding_measures_planted_feet_only() -> None:
    T = 30
    gt = np.zeros((T, 22, 3))
    gt[:, 7:9, 0] = np.arange(T)[:, None] * 0.1  # ankles move, feet (10, 11) and others planted
    pred = gt.copy()
    pred[:, 10, 0] += np.arange(T) * 0.002  # a 2 mm/frame slide of a planted foot
    fs = M.foot_sliding(pred, gt)
    assert len(fs) == 2 * (T - 1) and fs.max() == pytest.approx(2.0) and fs.mean() == pytest.approx(1.0)


def test_camera_errors() -> None:
    R = rot_y(np.linspace(0, 1, 10))
    rot, tr = M.camera_errors(R @ rot_y(0.1), np.ones((10, 3)), R, np.zeros((10, 3)))
    assert np.allclose(rot, np.degrees(0.1)) and np.allclose(tr, np.sqrt(3))


def test_umeyama_matches_a_least_squares_fit() -> None:
    rng = np.random.default_rng(3)
    X = rng.normal(size=(50, 3))
    R = random_rotations(1, rng)[0]
    Y = 0.7 * X @ R.T + [1, 2, 3] + rng.normal(0, 1e-3, (50, 3))
    s, R2, t = M.umeyama(Y, X)
    assert s == pytest.approx(0.7, rel=1e-2) and np.allclose(R2, R, atol=1e-2)


def test_harness_scores_an_oracle_near_zero_and_ablations_differently() -> None:
    rng = np.random.default_rng(0)
    motion = procedural_motion(200, rng)
    seq = film(motion, "orbit", np.random.default_rng(1))
    oracle = OracleRunner(oracle_outputs(seq))
    raw = {"smooth": False, "foot_lock": False, "hinge": False, "fuse": False}
    full = evaluate_sequence(seq, oracle, Row("full", **raw))  # type: ignore[arg-type]
    assert full["WA-MPJPE100"] < 1.0 and full["PA-MPJPE"] < 1.0 and full["CamRot"] < 1e-2
    static = evaluate_sequence(seq, oracle, Row("static_camera", **raw))  # type: ignore[arg-type]
    assert static["CamRot"] > 5.0 and static["W-MPJPE100"] > full["W-MPJPE100"] + 50
    hard = evaluate_sequence(seq, oracle, Row("hard", **raw))  # type: ignore[arg-type]
    assert hard["WA-MPJPE100"] < 1.0  # exact translations make hard decoding exact too
    locked = evaluate_sequence(seq, oracle, Row("full", smooth=False, hinge=False, fuse=False))  # type: ignore[arg-type]
    assert locked["W-MPJPE100"] < 20.0  # locking the oracle's static feet barely moves it
    # exact outputs agree with the camera-space pelvis, so fusing them changes nearly nothing; the
    # grounding's acceleration prior rounds the synthetic walk's kinked bounce a little more
    fuse_only = Row("full", smooth=False, foot_lock=False, hinge=False)
    fused = evaluate_sequence(seq, oracle, fuse_only._replace(ground=False))  # type: ignore[arg-type]
    assert fused["WA-MPJPE100"] < 5.0 and fused["CamTrans"] < 0.05
    grounded = evaluate_sequence(seq, oracle, fuse_only)  # type: ignore[arg-type]
    assert grounded["WA-MPJPE100"] < 8.0 and grounded["CamTrans"] < 0.05
    table = evaluate_protocols([motion], oracle, ("orbit",), seed=1, kp_noise_px=0.0)  # type: ignore[arg-type]
    assert set(table["orbit"]) == set(ROWS) and "WATCH full" in format_table(table)


def test_harness_films_with_the_training_simulation_too() -> None:
    pytest.importorskip("training.simulation")
    from evaluation.evaluate import film_simulated

    motion = procedural_motion(150, np.random.default_rng(2))
    for protocol in ("follow", "handheld"):
        seq = film_simulated(motion, protocol, np.random.default_rng(3))
        raw = Row("full", smooth=False, foot_lock=False, hinge=False, fuse=False)
        full = evaluate_sequence(seq, OracleRunner(oracle_outputs(seq)), raw)  # type: ignore[arg-type]
        # the simulated gyro is noisy, so even perfect outputs drift a little in heading
        assert full["WA-MPJPE100"] < 20.0 and full["PA-MPJPE"] < 1.0 and full["CamRot"] < 3.0, protocol


def test_temporal_metrics_skip_gaps_in_valid() -> None:
    """A person out of the picture for a while reappears elsewhere: the frames on either side of the
    gap are not consecutive, so Jitter, Accel and Foot sliding must not see a jump there."""
    T = 60
    gt = np.zeros((T, 22, 3))
    gt[:, :, 1] = np.linspace(0, 1, 22)  # a static skeleton
    pred = gt.copy()
    pred[30:] += np.array([0.5, 0.0, 0.0])  # after the gap the prediction is 0.5 m off, still static
    pred_c = gt.copy()
    pred_c[30:, 5] += np.array([0.5, 0.0, 0.0])  # and one joint jumps relative to the hips
    valid = np.ones(T, bool)
    valid[25:30] = False
    m = M.sequence_metrics(pred, gt, pred_c, gt, valid=valid)
    assert m["Jitter"] == pytest.approx(0.0, abs=1e-9)
    assert m["FootSliding"] == pytest.approx(0.0, abs=1e-9)
    assert m["Accel"] == pytest.approx(0.0, abs=1e-9)
    # the same offset inside a run of valid frames is a jump and is counted
    m2 = M.sequence_metrics(pred, gt, pred_c, gt, valid=np.ones(T, bool))
    assert m2["Jitter"] > 50 and m2["FootSliding"] > 5 and m2["Accel"] > 0.5
    assert M.consecutive_valid(valid, 4).sum() == (25 - 3) + (30 - 3)


def test_local_rotation_error_sees_a_twist_that_joint_positions_do_not() -> None:
    """A thigh twisted about its own axis, and the knee turned back so the shin is as it was, leaves
    every joint where it was: the position metrics score 0; LocalRot reports both turns (over the
    21 joints)."""
    from watch_blender.core.default_body import default_rest_joints
    from watch_blender.core.geometry import axis_angle_to_matrix
    from watch_blender.core.skeleton import forward_kinematics

    rest = default_rest_joints()[:22]
    T = 5
    local = np.broadcast_to(np.eye(3), (T, 22, 3, 3)).copy()
    thigh = rest[4] - rest[1]  # left hip -> left knee
    local[:, 1] = axis_angle_to_matrix(np.radians(42.0) * thigh / np.linalg.norm(thigh))
    local[:, 4] = np.swapaxes(local[:, 1], -1, -2)
    _, twisted = forward_kinematics(local, rest, np.zeros((T, 3)))
    _, straight = forward_kinematics(np.broadcast_to(np.eye(3), (T, 22, 3, 3)), rest, np.zeros((T, 3)))
    assert np.abs(twisted - straight).max() < 1e-9
    truth = np.broadcast_to(np.eye(3), (T, 21, 3, 3))
    m = M.sequence_metrics(twisted, straight, twisted, straight, rots=(local[:, 1:], truth))
    assert m["PA-MPJPE"] < 1e-6 and m["W-MPJPE100"] < 1e-6
    assert m["LocalRot"] == pytest.approx(2 * 42.0 / 21, rel=1e-6)
    assert M.sequence_metrics(straight, straight, rots=(truth, truth))["LocalRot"] == pytest.approx(
        0.0, abs=1e-6
    )
