"""The fitted BlazePose -> SMPL-X keypoint correction (core.perception.keypoint_correction)."""

from __future__ import annotations

import numpy as np

from watch_blender.core.keypoint_layout import KEYPOINT_INDEX, NUM_KEYPOINTS
from watch_blender.core.perception.keypoint_correction import (
    correct_keypoints,
    fit_coefficients,
    load_coefficients,
    torso_axes,
)

LH, RH = KEYPOINT_INDEX["left_hip"], KEYPOINT_INDEX["right_hip"]


def _truth(T: int, rng: np.random.Generator) -> np.ndarray:
    """Upright bodies at random places, sizes and in-plane tilts, seen from the front or the back."""
    base = rng.normal(0.0, 20.0, (NUM_KEYPOINTS, 2))
    base[KEYPOINT_INDEX["left_shoulder"]], base[KEYPOINT_INDEX["right_shoulder"]] = (15, -50), (-15, -50)
    base[LH], base[RH] = (12, 0), (-12, 0)
    out = np.zeros((T, NUM_KEYPOINTS, 3))
    for t in range(T):
        a = rng.normal(0, 0.2)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) * rng.uniform(0.5, 3.0)
        flip = np.diag([rng.choice([-1.0, 1.0]), 1.0])
        out[t, :, :2] = (base @ flip.T) @ R.T + rng.uniform(100, 500, 2)
        out[t, :, 2] = 1.0
    return out


def test_the_fit_recovers_a_known_hip_offset_and_the_correction_undoes_it() -> None:
    rng = np.random.default_rng(0)
    truth = _truth(400, rng)
    down, h, _ = torso_axes(truth)
    detected = truth.copy()
    detected[:, LH, :2] -= 0.06 * down + 0.14 * h  # what BlazePose does: hips high and narrow
    detected[:, RH, :2] -= 0.06 * down - 0.14 * h
    detected[:, :, :2] += rng.normal(0, 0.3, detected[:, :, :2].shape)
    coef, med = fit_coefficients(detected, truth)
    # the fit is on the detected torso (whose hips moved), so it matches the truth's offsets closely
    assert abs(coef[LH, 0] - 0.06) < 0.02 and abs(coef[RH, 0] - 0.06) < 0.02
    assert coef[LH, 1] > 0.08 and coef[RH, 1] < -0.08
    assert med[LH, 1] < 0.5 * med[LH, 0]
    # keypoints without an offset get no correction (the median gain rule)
    assert np.allclose(coef[KEYPOINT_INDEX["nose"]], 0.0)
    fixed = correct_keypoints(detected, coef)
    err = lambda k: np.median(np.linalg.norm(k[:, LH, :2] - truth[:, LH, :2], axis=-1))  # noqa: E731
    assert err(fixed) < 0.3 * err(detected)


def test_frames_without_a_confident_torso_and_missing_points_are_left_alone() -> None:
    rng = np.random.default_rng(1)
    kp = _truth(3, rng)
    kp[0, LH, 2] = 0.1  # an unsure hip: no torso frame
    kp[1, KEYPOINT_INDEX["nose"]] = 0.0  # a missing point stays missing
    coef = np.full((NUM_KEYPOINTS, 2), 0.1)
    out = correct_keypoints(kp, coef)
    assert np.array_equal(out[0], kp[0]) and np.array_equal(out[1, KEYPOINT_INDEX["nose"]], [0.0, 0.0, 0.0])
    assert not np.allclose(out[2, :, :2], kp[2, :, :2]) and np.array_equal(out[..., 2], kp[..., 2])


def test_the_shipped_table_moves_hips_down_and_apart() -> None:
    coef = load_coefficients()
    assert coef is not None, "watch_blender/core/assets/keypoint_correction.json is missing: run the fit"
    assert coef[LH, 0] > 0 and coef[RH, 0] > 0 and coef[LH, 1] > 0 > coef[RH, 1]
