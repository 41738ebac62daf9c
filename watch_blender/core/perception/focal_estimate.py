"""The focal length from the video itself, when the user gives none: self-calibration of a rotating
camera.

Under a pure rotation the background moves by the homography ``K R K^-1``; a point at distance u
from the image centre moves ``f w (1 + u^2 / f^2)`` for a pan of w radians, so the flow grows from
the centre to the edges by an amount that only the true focal length explains. Every frame pair
that the rotation-only model explains (core.perception.camera_motion.solve_pair) is fitted again
with the focal length at each of ``FOCAL_FACTORS`` times the guess; the summed residuals over the
video have their minimum at the true focal length. A tripod shot, a camera that only translates,
or too few informative pairs give no clear minimum, and the guess stays.

core.perception.camera_motion.PairSolver sums the pairs' sweeps as they come and, once they tell,
solves the pairs it kept and every later one with the measured focal length.
"""

from __future__ import annotations

import numpy as np

from ..geometry import best_rotation

FOCAL_FACTORS = np.geomspace(0.3, 2.5, 41)  # candidate focal lengths, times the guess (5 % apart)
MIN_FLOW_PX = 1.0  # px at tracking scale: pairs that move less say nothing about f
MIN_PAIRS = 8  # informative pairs needed before the guess is replaced
_CLIP_PX = 1.5  # px at tracking scale: a point's residual counts at most this much (outliers)
_MAX_POINTS = 160  # matches used per pair (speed)
_MIN_GAIN = 0.10  # the best candidate must cut the cost at the guess by this fraction


def focal_sweep(
    p0: np.ndarray, p1: np.ndarray, focal_px: float, centre: np.ndarray, scale: float,
    factors: np.ndarray = FOCAL_FACTORS,
) -> np.ndarray:  # fmt: skip
    """The rotation-only fit of matches p0 -> p1 (N, 2) full pixels for each candidate focal length
    ``focal_px * factors`` -> cost (F,): the mean clipped squared residual in pixels at tracking
    ``scale``, after one refit without the points beyond the clip (the person's limbs, bad tracks)."""
    if len(p0) > _MAX_POINTS:  # spread over the picture: the tracker's corners come in no order
        keep = np.linspace(0, len(p0) - 1, _MAX_POINTS).round().astype(int)
        p0, p1 = p0[keep], p1[keep]
    f = focal_px * np.asarray(factors, np.float64)[:, None, None]  # (F, 1, 1)
    d0, d1 = (p0 - centre)[None] / f, (p1 - centre)[None] / f
    x0 = np.concatenate([d0, np.ones(d0.shape[:2] + (1,))], -1)
    x1 = np.concatenate([d1, np.ones(d1.shape[:2] + (1,))], -1)
    x0 /= np.linalg.norm(x0, axis=-1, keepdims=True)
    x1 /= np.linalg.norm(x1, axis=-1, keepdims=True)

    def residual2(M: np.ndarray) -> np.ndarray:
        y = x0 @ np.swapaxes(M, 1, 2)
        uv = centre + f * y[..., :2] / np.maximum(y[..., 2:], 1e-9)
        return np.sum((uv - p1[None]) ** 2, axis=-1) * scale**2

    M = best_rotation(x0, x1)
    M = best_rotation(x0, x1, (residual2(M) < _CLIP_PX**2).astype(np.float64) + 1e-6)
    cost = np.minimum(residual2(M), _CLIP_PX**2).mean(axis=1)
    return cost


def best_focal(costs: np.ndarray, guess_px: float, factors: np.ndarray = FOCAL_FACTORS) -> tuple[float, dict]:
    """The focal length from the rotation-only pairs' costs (P, F) -> (focal px, info). The guess is
    kept unless ``MIN_PAIRS`` pairs give a minimum inside the candidate range that beats it clearly.
    info['confirmed']: the returned focal length is supported by the pairs (measured, or a guess
    that no candidate beats clearly); absent when there was too little to tell."""
    costs = np.asarray(costs, np.float64).reshape(-1, len(factors))
    info: dict = {"pairs": int(len(costs)), "estimated": False, "factor": 1.0}
    if len(costs) < MIN_PAIRS:
        info["reason"] = f"{len(costs)} informative frame pairs (need {MIN_PAIRS})"
        return float(guess_px), info
    total = costs.mean(axis=0)
    i = int(np.argmin(total))
    at_guess = float(np.interp(0.0, np.log(factors), total))
    info["cost_at_guess"], info["cost_best"] = at_guess, float(total[i])
    if i in (0, len(factors) - 1):
        info["reason"] = "no minimum inside the candidate range"
        return float(guess_px), info
    if total[i] > (1.0 - _MIN_GAIN) * at_guess:
        info.update(reason="no candidate clearly better than the guess", confirmed=True)
        return float(guess_px), info
    # parabola through the minimum and its neighbours, in log focal length
    lx = np.log(factors[i - 1 : i + 2])
    a, b, _ = np.polyfit(lx, total[i - 1 : i + 2], 2)
    log_f = float(np.clip(-b / (2 * a), lx[0], lx[2])) if a > 0 else float(lx[1])
    info.update(estimated=True, confirmed=True, factor=float(np.exp(log_f)), reason="")
    return float(guess_px * np.exp(log_f)), info
