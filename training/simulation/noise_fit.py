"""Fit the simulated detector's noise to the real front end's (issue 8, detector in the loop).

Training-subject motion is rendered (``training.render.benchmark --split train``) and put
through the product's front end; ``evaluation.rendered.detector_residuals`` measures the same
residuals for the front end and for the simulation's detector on the same truth. This module turns
the two sets into SimConfig overrides, each a ratio of measured to simulated:

- per-keypoint noise factors: the old factor x real / simulated median error (over the box size);
- left/right swaps: spans up to 30 frames and the per-window probability that gives the measured
  share of swapped frames (the simulated share is proportional to p_swap x mean span length);
- dropped keypoints (conf 0 while in the picture): kp_dropout scaled by real / simulated share;
- how long an error lasts: kp_noise_frames from the measured autocorrelation 5 frames apart;
- how far the keypoints move about the hips per unit of true motion (kp_shrink; the noise factors
  are then fitted on what is left);
- how often, by view, the detector takes the body for its mirror image (flip_share, flip_len);
- the confidences' own distribution per keypoint and how weakly they follow the error
  (conf_quantiles, conf_error_corr, conf_smooth).

:func:`fit_lm3d_noise` fits the 3D landmarks' noise from the front end's residuals alone: the
simulated lm3d noise model has no counterpart to scale (stage 4 used 1-4 cm of white noise).
"""

from __future__ import annotations

import numpy as np

from .config import SimConfig
from .observations import KP_NOISE_FACTOR

LONG_SWAPS = (1, 30)  # frames: a detector that swaps sides keeps it up for a while


def _median(rows: list[dict], key: str) -> float:
    return float(np.nanmedian([r[key] for r in rows]))


def _mean_len(r: tuple[float, float]) -> float:
    return 0.5 * (float(r[0]) + float(r[1]))


def fit_noise(real: list[dict], sim: list[dict], cfg: SimConfig | None = None) -> dict[str, object]:
    """Residual rows (one per clip) of the front end and of the simulation -> SimConfig overrides."""
    if not real or not sim:
        raise ValueError("fit_noise needs residuals of at least one clip from each source")
    cfg = cfg or SimConfig()
    old = KP_NOISE_FACTOR if cfg.kp_noise_factor is None else np.asarray(cfg.kp_noise_factor, float)
    # with the articulation measured, the noise is what is left once the keypoints move as little
    # as the front end moves them (kp_shrink), so that the two together give the measured error
    shrink = all("kp_slope" in r and "kp_noise_over_box" in r for r in real + sim)
    key = "kp_noise_over_box" if shrink else "kp_error_over_box"
    er = np.nanmedian(np.array([r[key] for r in real], float), axis=0)
    es = np.nanmedian(np.array([r[key] for r in sim], float), axis=0)
    ratio = np.where(np.isfinite(er) & np.isfinite(es) & (es > 0), er / np.maximum(es, 1e-9), 1.0)
    factor = np.clip(old * ratio, 0.5, 6.0)
    out: dict[str, object] = {"kp_noise_factor": [round(float(f), 3) for f in factor]}
    if shrink:
        out["kp_shrink"] = _shrink(real, "kp_slope")

    s_real, s_sim = _median(real, "swap_frames"), _median(sim, "swap_frames")
    if np.isfinite(s_real) and s_sim > 0:
        length = tuple(cfg.swap_len)
        p = cfg.p_swap * s_real / s_sim
        if p > 0.5:  # longer spans rather than a swap in most windows
            p *= _mean_len(length) / _mean_len(LONG_SWAPS)
            length = LONG_SWAPS
        out["p_swap"] = round(float(min(p, 1.0)), 3)
        out["swap_len"] = [int(length[0]), int(length[1])]

    if all("flip_frames_by_view" in r for r in real):
        out.update(fit_facing_flips(real))
    if all("conf_quantiles" in r for r in real):
        out.update(fit_confidence(real))

    ac = _median(real, "kp_autocorr5") if all("kp_autocorr5" in r for r in real) else float("nan")
    if np.isfinite(ac):  # exp(-5 / frames) = the measured correlation 5 frames apart
        out["kp_noise_frames"] = round(float(-5.0 / np.log(np.clip(ac, 0.01, 0.99))), 1)

    m_real, m_sim = _median(real, "missing_in_view"), _median(sim, "missing_in_view")
    if np.isfinite(m_real) and m_sim > 0:
        k = m_real / m_sim
        out["kp_dropout"] = [round(float(cfg.kp_dropout[0] * k), 4), round(float(cfg.kp_dropout[1] * k), 4)]
    return out


def fit_facing_flips(real: list[dict]) -> dict[str, object]:
    """The front end's front/back confusions (rows of rendered.facing_flip_counts, one per clip) ->
    ``flip_share`` (the flipped share of measured frames per view bin, over all clips) and
    ``flip_len`` (mean run length); the simulation has no counterpart to scale."""
    frames = np.sum([r["flip_frames_by_view"] for r in real], axis=0)
    measured = np.sum([r["flip_measured_by_view"] for r in real], axis=0)
    share = np.where(measured > 0, frames / np.maximum(measured, 1.0), 0.0)
    runs = float(sum(r["flip_runs"] for r in real))
    length = float(sum(r["flip_run_frames"] for r in real)) / runs if runs > 0 else 1.0
    return {"flip_share": [round(float(v), 3) for v in share], "flip_len": round(max(length, 1.0), 2)}


def fit_confidence(real: list[dict]) -> dict[str, object]:
    """The front end's keypoint confidences (rows of rendered.confidence_residuals, one per clip)
    -> ``conf_quantiles`` (per keypoint, the median over clips of each quantile), ``conf_error_corr``
    (the Gaussian copula's correlation that gives the median measured rank correlation with the
    error: rho = 2 sin(pi |r_s| / 6)) and ``conf_smooth`` (the low-pass that gives the measured
    autocorrelation 5 frames apart, exp(-25 / 4 s^2))."""
    q = np.nanmedian(np.array([r["conf_quantiles"] for r in real], float), axis=0)
    q = np.where(np.isfinite(q), q, 1.0)
    q = np.maximum.accumulate(np.clip(q, 0.01, 1.0), axis=1)  # a quantile function does not fall
    rs = np.nanmedian(np.array([r["conf_rank_corr_kp"] for r in real], float), axis=0)
    rho = np.where(np.isfinite(rs) & (rs < 0), 2.0 * np.sin(np.pi * np.abs(rs) / 6.0), 0.0)
    ac = float(np.clip(_median(real, "conf_autocorr5"), 1e-3, 0.999))
    return {
        "conf_quantiles": [[round(float(v), 3) for v in row] for row in q],
        "conf_error_corr": [round(float(v), 3) for v in np.clip(rho, 0.0, 0.95)],
        "conf_smooth": round(float(5.0 / np.sqrt(-4.0 * np.log(ac))), 2),
    }


def _shrink(rows: list[dict], key: str) -> list[float]:
    """Per-keypoint articulation slopes (one row per clip) -> SimConfig shrink factors: the median
    over clips, in [0.2, 1] (1 where unmeasured)."""
    a = np.array([r[key] for r in rows], float)
    med = np.array([np.nanmedian(c) if np.isfinite(c).any() else 1.0 for c in a.T])
    return [round(float(v), 2) for v in np.clip(med, 0.2, 1.0)]


def overrides_toml(overrides: dict[str, object]) -> str:
    """The overrides as a ``[data.simulation]`` TOML table for a training config."""
    lines = ["[data.simulation]  # fitted by training.simulation.noise_fit"]
    for k, v in overrides.items():
        lines.append(f"{k} = {list(v) if isinstance(v, (list, tuple)) else v}")
    return "\n".join(lines) + "\n"


# the median length of a 3D rotation vector whose components are N(0, sigma^2): a Maxwell median
_MAXWELL_MEDIAN = 1.5382
_TORSO = [0, 1, 2, 3, 4, 5, 6, 11, 12]  # keypoints whose landmark residual sets the noise level


def fit_lm3d_noise(real: list[dict]) -> dict[str, object]:
    """The front end's 3D-landmark residual rows (evaluation.rendered.lm3d_residuals, one per
    clip) -> SimConfig overrides of the simulated lm3d noise: the level from the torso's residual
    (+-20 % per window), per-keypoint factors, the low-pass that gives the measured autocorrelation
    5 frames apart (a Gaussian low-pass of sigma s correlates exp(-L^2 / 4 s^2) at lag L), the
    per-window size error, and the per-window and per-frame rotations (per axis); with the
    landmarks' articulation slopes in the rows, ``lm3d_shrink`` and the noise left after it."""
    rows = [r for r in real if np.isfinite(r.get("lm3d_rot_deg", np.nan))]
    if not rows:
        raise ValueError("fit_lm3d_noise needs 3D-landmark residuals of at least one clip")
    shrink = all("lm3d_slope" in r and "lm3d_noise_rms" in r for r in rows)
    rms = np.nanmedian(
        np.array([r["lm3d_noise_rms" if shrink else "lm3d_kp_rms"] for r in rows], float), axis=0
    )
    level = float(np.median(rms[_TORSO]))
    ac = float(np.clip(_median(rows, "lm3d_autocorr5"), 1e-3, 0.999))
    extra = {"lm3d_shrink": _shrink(rows, "lm3d_slope")} if shrink else {}
    return {
        **extra,
        "lm3d_noise": [round(0.8 * level, 4), round(1.2 * level, 4)],
        "lm3d_kp_factor": [round(float(f), 2) for f in rms / level],
        "lm3d_smooth": round(float(5.0 / np.sqrt(-4.0 * np.log(ac))), 2),
        "lm3d_scale_std": round(float(np.std([r["lm3d_log_scale"] for r in rows])), 3),
        "lm3d_rot_deg": round(_median(rows, "lm3d_rot_deg") / _MAXWELL_MEDIAN, 2),
        "lm3d_wander_deg": round(_median(rows, "lm3d_wander_deg") / _MAXWELL_MEDIAN, 2),
    }
