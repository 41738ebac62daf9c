"""Score the whole product chain on the rendered benchmark (issue 8): video -> Result vs ground truth.

    python -m evaluation.rendered --benchmark cache/benchmark [--model M.onnx] [--json out.json]

The benchmark is training.render.benchmark's folder (index.json, <clip>.mp4, <clip>_truth.npz).
Each clip's video goes through the product's perception stage once (core.pipeline.observe with the
add-on's default options: focal length guessed, camera motion estimated from the pixels); its
observations are cached beside the clip (``observations/<clip>.npz``), so further models and rows
cost only the network. Rows, on the same clips in the same run:

- WATCH full: the add-on's defaults (smoothing, hinges, the grounding with planted feet and the
  picture); ``no post-process``: none of them; ``no camera fusion``: no picture rows;
  ``network trajectory``: neither picture nor feet rows (the paper's decoding, stood on its
  floor); ``without grounding``: the earlier pelvis lock and camera fusion; ``feet pinned``: the
  defaults plus the add-on's "pin feet" option (core.model.foot_lock's leg IK); ``with the
  detector's 3D landmarks``: the defaults with BlazePose's world landmarks given to the network
  (core.model.conditions.USE_LM3D is off);
- w/o camera translation cue, hard decoding, static-camera assumption: core.model.predict's ablations
  (with the default post-processes);
- ground-truth 2D keypoints: the truth's projected keypoints (conf 1 in the picture) and their boxes
  replace the detector's, its 3D landmarks are dropped; the camera cues stay measured from the
  pixels, so the gap to WATCH full is the detector's share of the error;
- simulated observations: the clip's own motion and camera (at 30 Hz) put through the training
  simulation's detector, gyro and VO noise (training.simulation.film_motion) with the true
  focal length: the gap to WATCH full is the sim-to-real gap.

Metrics (training.metrics, at 30 Hz) are averaged over the clips of each protocol, and over
the four moving-camera protocols together.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import numpy as np

from training.observation_cache import observe_clip
from training.render.benchmark import load_index
from watch_blender.core.cliff import box_from_keypoints
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.keypoint_layout import KEYPOINT_NAMES, hip_centred, keypoints_3d
from watch_blender.core.model.onnx_runner import WatchRunner
from watch_blender.core.model.predict import predict
from watch_blender.core.result import Result, load_result, result_from_world
from watch_blender.core.window_spec import WINDOW

from .evaluate import COLUMNS, Row, _nanmean, evaluate_sequence, score_results

MOVING = ("panning", "following", "orbiting", "handheld")
ALL_MOVING = "moving (all four)"


ROWS: dict[str, Row] = {
    "WATCH full": Row("full"),
    "WATCH full, no post-process": Row("full", smooth=False, foot_lock=False, hinge=False, fuse=False),
    "WATCH full, no camera fusion": Row("full", fuse=False),
    "WATCH full, network trajectory": Row("full", foot_lock=False, fuse=False),
    "WATCH full, without grounding": Row("full", ground=False),
    "WATCH full, feet pinned": Row("full", pin_feet=True),
    "WATCH full, with the detector's 3D landmarks": Row("full", use_lm3d=True),
    "w/o camera translation cue": Row("no_cam_vel"),
    "hard decoding": Row("hard"),
    "static-camera assumption": Row("static_camera"),
    "ground-truth 2D keypoints": Row("full", keypoints="truth"),
}
SIM_ROW = "simulated observations"


def scored_clips(folders: list[str]) -> list[tuple[str, Result, dict[str, np.ndarray]]]:
    """(protocol, truth, cached observations) of every clip in rendered folders where the front
    end finds the person: what the settings scripts (benchmarks/*_variants.py) score rows on."""
    clips = []
    for folder in folders:
        for clip in load_index(folder):
            obs, _ = observe_clip(folder, clip)
            if obs is not None:
                clips.append((clip["protocol"], load_result(os.path.join(folder, clip["truth"])), obs))
    return clips


def with_truth_keypoints(obs: dict[str, np.ndarray], truth: Result) -> dict[str, np.ndarray]:
    """The observations with the truth's projected 2D keypoints and boxes, and no 3D landmarks."""
    kp = np.asarray(truth.kp2d, dtype=np.float64)
    if len(kp) != len(obs["kp2d"]):
        raise InputFormatError(f"the truth has {len(kp)} frames, the video {len(obs['kp2d'])}")
    box, ok = box_from_keypoints(kp)
    out = dict(obs)
    out.update(kp2d=kp, box=box, person_valid=ok & np.asarray(truth.valid, bool),
               lm3d_valid=np.zeros(len(kp), bool))  # fmt: skip
    return out


def predicted_result(obs: dict[str, np.ndarray], runner: WatchRunner, row: Row) -> Result:
    kwargs = predict(obs, runner, foot_lock=row.foot_lock, ablation=row.ablation, smooth=row.smooth,
                     pin_feet=row.pin_feet, hinge=row.hinge, fuse=row.fuse, ground=row.ground,
                     use_lm3d=row.use_lm3d)  # fmt: skip
    return result_from_world(**kwargs, source="benchmark")


def simulated_row(truth: Result, runner: WatchRunner, seed: int) -> dict[str, float]:
    """The clip's own motion and camera through the training simulation's noise models, scored at 30 Hz."""
    from training.render.clip_truth import truth_at_net_rate
    from training.simulation import SimConfig, film_motion

    motion, track, intr = truth_at_net_rate(truth)
    seq = film_motion(motion, track, intr, np.random.default_rng(seed), SimConfig())
    # the simulation's 'valid' is the truth's (>= 4 keypoints in view, pelvis 0.5 m ahead), on the same projection
    return evaluate_sequence(seq, runner, ROWS["WATCH full"])


def simulated_detector(truth: Result, seed: int, cfg: Any = None) -> dict[str, np.ndarray]:
    """The training simulation's detector, 3D landmarks and gyro (SimConfig ``cfg``, default the
    defaults) on the truth's own keypoints and camera: an observations dict in the real front end's
    terms, for :func:`detector_residuals`."""
    from training.simulation.cameras import Intrinsics
    from training.simulation.config import SimConfig
    from training.simulation.observations import (
        detect_keypoints,
        gyro_angvel,
        lm3d_cue,
        simulated_flips,
        true_boxes,
    )

    cfg = cfg or SimConfig()
    rng = np.random.default_rng([seed, 7])
    size = np.asarray(truth.image_size).astype(int)
    intr = Intrinsics(float(truth.focal_px), int(size[0]), int(size[1]))
    gt = np.asarray(truth.kp2d, float)
    seen = gt[..., 2] > 0
    box, ok = true_boxes(gt[..., :2], seen)
    flipped = simulated_flips(truth.local_rotations()[:, 0], np.asarray(truth.cam_R, float), rng, cfg)
    kp, _ = detect_keypoints(gt[..., :2], seen, box, intr, rng, cfg, flipped)
    rel = truth_landmarks(truth)
    eye = np.broadcast_to(np.eye(3), (len(rel), 3, 3))
    lm = lm3d_cue(rel, eye, ok, rng, cfg.replace(p_lm3d_missing=0.0), flipped)
    return {"kp2d": kp, "box": box, "person_valid": ok & np.asarray(truth.valid, bool),
            "lm3d": lm[:, :-1].reshape(rel.shape), "lm3d_valid": lm[:, -1] > 0,
            "cam_dR": gyro_angvel(np.asarray(truth.cam_R, float), rng, cfg)}  # fmt: skip


def detector_residuals(obs: dict[str, np.ndarray], truth: Result) -> dict[str, np.ndarray | float]:
    """How the real front end's observations differ from the truth, in the simulation's terms.

    -> per-keypoint pixel error over the box size (median, (21,)), the share of keypoints in the
    picture reported missing (conf 0), the share of frames with a left/right swap (either the arms'
    or the legs' pairs fit the truth better swapped), the confidence's rank correlation with the
    error, the error's autocorrelation 5 frames apart (median over keypoints and axes), and the
    camera's per-frame rotation error in degrees (median), against the truth; how far the
    keypoints move about the hips per unit of true motion (:func:`articulation_slope`) and the
    error left against the truth moved that much less (``kp_noise_over_box``); and
    the 3D landmarks' residuals (:func:`lm3d_residuals`).
    """
    from watch_blender.core.geometry import rotation_angle

    kp, gt = np.asarray(obs["kp2d"], float), np.asarray(truth.kp2d, float)
    size = np.maximum(np.asarray(obs["box"], float)[:, 2], 1.0)
    seen = np.asarray(obs["person_valid"], bool) & np.asarray(truth.valid, bool)
    inside = (gt[..., 2] > 0) & seen[:, None]
    found = inside & (kp[..., 2] > 0)
    err = np.linalg.norm(kp[..., :2] - gt[..., :2], axis=-1) / size[:, None]
    rel = np.where(found, err, np.nan)
    crossed_pair, both = crossed_pairs(obs, truth)
    swapped = crossed_pair.any(axis=1)
    flips = facing_flip_counts(crossed_pair, both, seen, truth)
    e, c = err[found], kp[..., 2][found]
    corr = rank_correlation(e, c)
    conf = confidence_residuals(kp[..., 2], err, found)
    R = np.asarray(truth.cam_R, float)
    dR_true = np.swapaxes(R[:-1], -1, -2) @ R[1:]
    cam_err = np.degrees(rotation_angle(np.swapaxes(np.asarray(obs["cam_dR"], float)[:-1], -1, -2) @ dR_true))
    # how long an error lasts: residuals 5 frames apart, gross ones (swaps, jumps) left out
    d = np.where(found[..., None], (kp[..., :2] - gt[..., :2]) / size[:, None, None], np.nan)
    d = np.where(np.abs(d - np.nanmean(d, axis=0)) < 0.1, d, np.nan)
    ac5 = lag_correlation(d.reshape(len(d), -1), 5)
    # how far the keypoints move about the hips per unit of true motion, on frames without a swap,
    # and the error left against the truth moved that little (the noise SimConfig adds on top)
    steady = found & found[:, [11]] & found[:, [12]] & ~swapped[:, None]
    rel_gt = hip_centred(gt[..., :2])
    slope = articulation_slope(hip_centred(kp[..., :2]), rel_gt, steady)
    moved = shrunk_truth(rel_gt, slope, steady) + (gt[..., :2] - rel_gt)
    noise = np.where(found, np.linalg.norm(kp[..., :2] - moved, axis=-1) / size[:, None], np.nan)
    lm_ok = np.asarray(obs.get("lm3d_valid", np.zeros(len(kp), bool)), bool) & seen
    lm_res = lm3d_residuals(obs.get("lm3d", np.zeros(kp.shape)), lm_ok, truth)
    return {
        **lm_res,
        **flips,
        **conf,
        "kp_error_over_box": np.nanmedian(rel, axis=0) if found.any() else np.full(gt.shape[1], np.nan),
        "kp_slope": slope,
        "kp_noise_over_box": np.nanmedian(noise, axis=0) if found.any() else np.full(gt.shape[1], np.nan),
        "missing_in_view": float(1.0 - found.sum() / max(inside.sum(), 1)),
        "swap_frames": float(swapped[seen].mean()) if seen.any() else float("nan"),
        "conf_error_rank_corr": corr,
        "kp_autocorr5": float(np.nanmedian(ac5)) if np.isfinite(ac5).any() else float("nan"),
        "person_found": float(np.asarray(obs["person_valid"], bool)[np.asarray(truth.valid, bool)].mean()),
        "cam_rot_err_deg": float(np.median(cam_err)) if cam_err.size else float("nan"),
    }


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two 1-D arrays (NaN for fewer than 3 values)."""
    if x.size < 3:
        return float("nan")
    rank = lambda v: np.argsort(np.argsort(v)).astype(float)  # noqa: E731
    return float(np.corrcoef(rank(x), rank(y))[0, 1])


def confidence_residuals(
    conf: np.ndarray, err: np.ndarray, found: np.ndarray
) -> dict[str, np.ndarray | float]:
    """The front end's keypoint confidences in the simulation's terms: conf, err (T, K) (error over
    the box size), found (T, K) -> per keypoint the quantiles at observations.CONF_LEVELS (K, 11),
    the rank correlation with the error (K,), and the confidences' autocorrelation 5 frames apart
    (median over keypoints)."""
    from training.simulation.observations import CONF_LEVELS

    K = conf.shape[1]
    q = np.full((K, len(CONF_LEVELS)), np.nan)
    corr = np.full(K, np.nan)
    for k in range(K):
        f = found[:, k]
        if f.sum() >= 3:
            q[k] = np.quantile(conf[f, k], CONF_LEVELS)
            corr[k] = rank_correlation(err[f, k], conf[f, k])
    ac = lag_correlation(np.where(found, conf, np.nan), 5)
    return {
        "conf_quantiles": q,
        "conf_rank_corr_kp": corr,
        "conf_autocorr5": float(np.nanmedian(ac)) if np.isfinite(ac).any() else float("nan"),
    }


def crossed_pairs(obs: dict[str, np.ndarray], truth: Result) -> tuple[np.ndarray, np.ndarray]:
    """Left/right pairs (observations.SWAP_PAIRS) the front end swapped: (crossed, both) (T, 10)
    bool, the pair's keypoints fit the truth's at least 2x better swapped (and are > 5 % of the box
    off as labelled), and both keypoints of the pair found on a frame with the person in view."""
    from training.simulation.observations import SWAP_PAIRS

    kp, gt = np.asarray(obs["kp2d"], float), np.asarray(truth.kp2d, float)
    size = np.maximum(np.asarray(obs["box"], float)[:, 2], 1.0)[:, None]
    seen = np.asarray(obs["person_valid"], bool) & np.asarray(truth.valid, bool)
    found = (gt[..., 2] > 0) & seen[:, None] & (kp[..., 2] > 0)
    a, b = SWAP_PAIRS[:, 0], SWAP_PAIRS[:, 1]
    off = lambda i, j: np.linalg.norm(kp[:, i, :2] - gt[:, j, :2], axis=-1) / size  # noqa: E731
    straight, crossed = off(a, a) + off(b, b), off(a, b) + off(b, a)
    both = found[:, a] & found[:, b]
    return both & (crossed < 0.5 * straight) & (straight > 0.05), both


def flipped_frames(crossed: np.ndarray, both: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flipped, measured) (T,) bool from :func:`crossed_pairs`: the front end took the body for
    its mirror image (the shoulders and the hips both crossed), and frames where it could tell."""
    from training.simulation.observations import SWAP_PAIRS

    pairs = [int(np.flatnonzero(SWAP_PAIRS[:, 0] == k)[0]) for k in (5, 11)]  # shoulders, hips
    measured = both[:, pairs].all(axis=1)
    return measured & crossed[:, pairs].all(axis=1), measured


def facing_flip_counts(
    crossed: np.ndarray, both: np.ndarray, seen: np.ndarray, truth: Result
) -> dict[str, np.ndarray | float]:
    """How often the front end takes the body for its mirror image, by view.

    crossed, both: :func:`crossed_pairs`; seen (T,) frames with the person in view.
    -> per bin of observations.FLIP_BIN_DEG of the true view (observations.view_angle) the frames
    where :func:`flipped_frames` could tell and the flipped ones among them, and the flipped runs'
    count and frames (noise_fit sums them over clips)."""
    from training.simulation.observations import FLIP_BIN_DEG, view_angle, view_bins

    flipped, measured = flipped_frames(crossed, both)
    measured, flipped = measured & seen, flipped & seen
    view = view_angle(truth.local_rotations()[:, 0], np.asarray(truth.cam_R, float))
    nbins = int(round(180.0 / FLIP_BIN_DEG))
    b = view_bins(view, nbins)
    edges = np.diff(np.concatenate([[0], flipped.astype(int), [0]]))
    return {
        "flip_measured_by_view": np.bincount(b[measured], minlength=nbins).astype(float),
        "flip_frames_by_view": np.bincount(b[flipped], minlength=nbins).astype(float),
        "flip_runs": float((edges == 1).sum()),
        "flip_run_frames": float(flipped.sum()),
    }


def lag_correlation(x: np.ndarray, lag: int) -> np.ndarray:
    """Correlation (C,) of each column of x (T, C) with itself ``lag`` rows later, each column less
    its mean, over the row pairs where both are finite (NaN marks a missing value); NaN where a
    column has no such pair."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) <= lag:
        return np.full(x.shape[1:], np.nan)
    finite = np.isfinite(x)
    x = x - np.where(finite, x, 0.0).sum(0) / np.maximum(finite.sum(0), 1)
    a, b = x[:-lag], x[lag:]
    pair = np.isfinite(a) & np.isfinite(b)
    a, b = np.where(pair, a, 0.0), np.where(pair, b, 0.0)
    den = np.sqrt((a * a).sum(0) * (b * b).sum(0))
    return np.where(den > 0, (a * b).sum(0) / np.maximum(den, 1e-300), np.nan)


def _windows(T: int) -> list[np.ndarray]:
    """Frame indices of T cut into windows of about the training windows' length (window_spec.WINDOW),
    over which SimConfig's shrink takes its mean."""
    return np.array_split(np.arange(T), max(1, T // WINDOW))


def articulation_slope(x: np.ndarray, g: np.ndarray, ok: np.ndarray, similarity: bool = False) -> np.ndarray:
    """How far a detector moves each keypoint per unit of true motion: x, g (T, K, D) detected and
    true keypoints (already relative to the hips), ok (T, K) usable; in each window of about
    ``window_spec.WINDOW`` frames, the least-squares slope of x's deviation from its window mean on g's
    (x fitted to g by one similarity transform per window first when ``similarity``: the 3D
    landmarks' own rotation and size) -> median over windows (K,); NaN where no window has half its
    frames usable. 1 is a detector that moves as far as the body, SimConfig.kp_shrink / lm3d_shrink
    below 1 one that stays closer to a mean pose."""
    from training.metrics import umeyama
    from training.simulation.observations import offsets_from_mean

    x, g, ok = np.asarray(x, float), np.asarray(g, float), np.asarray(ok, bool)
    slopes = []
    for w in _windows(len(x)):
        xw, gw, okw = x[w], g[w], ok[w]
        if similarity:
            rows = okw.all(1)
            if rows.sum() < len(w) / 2:
                continue
            s, R, t = umeyama(gw[rows].reshape(1, -1, 3), xw[rows].reshape(1, -1, 3))
            xw = s[0] * np.einsum("ij,tkj->tki", R[0], xw) + t[0]
        n = okw.sum(0)
        dx, dg = (offsets_from_mean(a, okw) * okw[..., None] for a in (xw, gw))
        den = (dg * dg).sum((0, 2))
        slopes.append(
            np.where((n >= len(w) / 2) & (den > 0), (dx * dg).sum((0, 2)) / np.maximum(den, 1e-12), np.nan)
        )
    if not slopes:
        return np.full(x.shape[1], np.nan)
    a = np.array(slopes)
    return np.array([np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in a.T])


def shrunk_truth(g: np.ndarray, slope: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """The truth g (T, K, D, relative to the hips) moved as a detector with ``slope`` (K,) moves it,
    window by window (SimConfig's shrink): what is left of the detector's error is its noise."""
    from training.simulation.observations import shrink_about_mean

    k = np.where(np.isfinite(slope), np.clip(slope, 0.0, 1.0), 1.0)
    out = np.array(g, dtype=np.float64)
    for w in _windows(len(g)):
        out[w] = shrink_about_mean(out[w], k, np.asarray(ok, bool)[w])
    return out


def truth_landmarks(truth: Result) -> np.ndarray:
    """The truth's 21 keypoints in 3D relative to the hips' midpoint, in C: (T, 21, 3) metres, the
    frame of the front end's 3D landmarks (lm3d)."""
    from watch_blender.core.skeleton import forward_kinematics

    scale = float(truth.body_scale)
    grot, pos = forward_kinematics(
        truth.local_rotations()[:, :22], default_rest_joints(scale, body_only=True), truth.pelvis_w
    )
    return hip_centred(
        np.einsum("tji,tkj->tki", np.asarray(truth.cam_R, float), keypoints_3d(grot, pos, scale))
    )


def lm3d_residuals(lm3d: np.ndarray, ok: np.ndarray, truth: Result) -> dict[str, np.ndarray | float]:
    """How 3D landmarks (T, 21, 3) on frames ``ok`` (T,) differ from the truth's, in the terms of the
    simulation's lm3d noise (SimConfig.lm3d_*): each frame is fitted to the truth by a similarity
    transform; -> the angle of the clip's median rotation and the median angle of each frame's
    rotation away from it (deg), the median log size ratio, the per-keypoint RMS residual per axis
    after the fit (m, (21,)) and its autocorrelation 5 frames apart; how far the landmarks move
    per unit of true motion (:func:`articulation_slope`, (21,)) and the per-keypoint RMS residual
    left against the truth moved that much less (``lm3d_noise_rms``, m, (21,))."""
    from training.metrics import umeyama
    from watch_blender.core.geometry import matrix_to_axis_angle

    ok = np.asarray(ok, bool)
    if ok.sum() < 10:
        nan = float("nan")
        return {"lm3d_rot_deg": nan, "lm3d_wander_deg": nan, "lm3d_log_scale": nan,
                "lm3d_kp_rms": np.full(21, nan), "lm3d_autocorr5": nan, "lm3d_slope": np.full(21, nan),
                "lm3d_noise_rms": np.full(21, nan)}  # fmt: skip
    lm = hip_centred(np.asarray(lm3d, float)[ok])
    gt = truth_landmarks(truth)[ok]
    s, R, t = umeyama(gt, lm)
    rv = matrix_to_axis_angle(R)
    mean_rv = np.median(rv, axis=0)
    fitted = s[:, None, None] * np.einsum("tij,tkj->tki", R, lm) + t[:, None]
    r = fitted - gt
    ac = lag_correlation(r.reshape(len(r), -1), 5)
    every = np.ones(gt.shape[:2], bool)
    slope = articulation_slope(lm, gt, every, similarity=True)
    noise = fitted - shrunk_truth(gt, slope, every)
    return {
        "lm3d_rot_deg": float(np.degrees(np.linalg.norm(mean_rv))),
        "lm3d_wander_deg": float(np.degrees(np.median(np.linalg.norm(rv - mean_rv, axis=1)))),
        "lm3d_log_scale": float(np.median(np.log(np.maximum(s, 1e-9)))),
        "lm3d_kp_rms": np.sqrt((r**2).mean(axis=(0, 2))),
        "lm3d_autocorr5": float(np.nanmedian(ac)),
        "lm3d_slope": slope,
        "lm3d_noise_rms": np.sqrt((noise**2).mean(axis=(0, 2))),
    }


def clip_residuals(clip: dict, obs: dict[str, np.ndarray], truth: Result, seed: int) -> tuple[dict, dict]:
    """Residual rows (JSON-ready) of the front end and of the simulation's detector on one clip."""
    rows = []
    for o in (obs, simulated_detector(truth, seed)):
        res = detector_residuals(o, truth)
        rows.append({"name": clip["name"], "protocol": clip["protocol"],
                     **{k: np.round(v, 4).tolist() for k, v in res.items()}})  # fmt: skip
    return rows[0], rows[1]


def benchmark_residuals(bench_dir: str, max_clips: int = 0, log=print) -> tuple[list[dict], list[dict]]:
    """The front end's and the simulation's residuals over a rendered folder (no network run)."""
    clips = load_index(bench_dir)[: max_clips or None]
    if not clips:
        raise InputFormatError(f"The folder {bench_dir} has no rendered clips yet.")
    real, sim = [], []
    for i, clip in enumerate(clips):
        truth = load_result(os.path.join(bench_dir, clip["truth"]))
        obs, seconds = observe_clip(bench_dir, clip)
        if obs is None:
            log(f"[{i + 1}/{len(clips)}] {clip['name']}: the front end found no person")
            continue
        r, s_ = clip_residuals(clip, obs, truth, i)
        real.append(r)
        sim.append(s_)
        log(f"[{i + 1}/{len(clips)}] {clip['name']}: front end observed in {seconds:.1f} s")
    return real, sim


def evaluate_benchmark(
    bench_dir: str,
    runner: WatchRunner,
    max_clips: int = 0,
    log=print,
) -> tuple[dict[str, dict[str, dict[str, float]]], dict[str, Any]]:
    """-> ({protocol: {row: {metric: mean}}}, info with per-clip metrics and perception speed)."""
    clips = load_index(bench_dir)
    if max_clips:
        clips = clips[:max_clips]
    if not clips:
        raise InputFormatError(f"The benchmark in {bench_dir} has no rendered clips yet.")
    per: dict[str, dict[str, list[dict[str, float]]]] = {}
    info: dict[str, Any] = {"clips": [], "perception": []}
    for i, clip in enumerate(clips):
        truth = load_result(os.path.join(bench_dir, clip["truth"]))
        obs, seconds = observe_clip(bench_dir, clip)
        if obs is None:  # the product's answer on this clip is 'no person': counted, not scored
            info.setdefault("no_person", []).append(clip["name"])
            log(f"[{i + 1}/{len(clips)}] {clip['name']}: the front end found no person")
            continue
        frames = len(obs["kp2d"])
        info["perception"].append({"name": clip["name"], "width": clip["width"], "height": clip["height"],
                                   "frames": frames, "seconds": round(seconds, 2),
                                   "fps": round(frames / max(seconds, 1e-9), 1)})  # fmt: skip
        rows: dict[str, dict[str, float]] = {}
        for name, row in ROWS.items():
            o = with_truth_keypoints(obs, truth) if row.keypoints == "truth" else obs
            rows[name] = score_results(predicted_result(o, runner, row), truth)
        rows[SIM_ROW] = simulated_row(truth, runner, seed=i)
        real, sim = clip_residuals(clip, obs, truth, i)
        info.setdefault("residuals", []).append(real)
        info.setdefault("residuals_sim", []).append(sim)
        for name, m in rows.items():
            for key in (clip["protocol"],) + ((ALL_MOVING,) if clip["protocol"] in MOVING else ()):
                per.setdefault(key, {}).setdefault(name, []).append(m)
        info["clips"].append({"name": clip["name"], "protocol": clip["protocol"], "rows": rows})
        full = rows["WATCH full"]
        log(f"[{i + 1}/{len(clips)}] {clip['name']}: W-MPJPE100 {full['W-MPJPE100']:.0f} "
            f"WA-MPJPE100 {full['WA-MPJPE100']:.0f} (sim {rows[SIM_ROW]['W-MPJPE100']:.0f} / "
            f"{rows[SIM_ROW]['WA-MPJPE100']:.0f}); perception {frames / max(seconds, 1e-9):.0f} frames/s")  # fmt: skip
    order = [p for p in ("static",) + MOVING + (ALL_MOVING,) if p in per]
    table = {
        p: {r: {c: _nanmean([m[c] for m in ms]) for c in ms[0]} for r, ms in per[p].items()} for p in order
    }
    for p in order:
        table[p]["_clips"] = {"n": float(len(per[p]["WATCH full"]))}
    return table, info


def format_rendered_table(table: dict[str, dict[str, dict[str, float]]]) -> str:
    """A Markdown table: protocol, row, the metrics."""
    lines = ["| protocol (clips) | row | " + " | ".join(COLUMNS) + " |", "|---|---|" + "---|" * len(COLUMNS)]
    for p, rows in table.items():
        n = int(rows.get("_clips", {}).get("n", 0))
        for r, m in rows.items():
            if r == "_clips":
                continue
            cells = " | ".join(f"{m.get(c, float('nan')):.1f}" for c in COLUMNS)
            lines.append(f"| {p} ({n}) | {r} | {cells} |")
    return "\n".join(lines)


def format_residuals(real: list[dict], sim: list[dict]) -> str:
    """The front end's residuals on the benchmark next to the training simulation's on the same truth."""

    def med(rs: list[dict], k: str) -> float:
        return float(np.nanmedian([r[k] for r in rs]))

    lines = ["| residual (median over clips) | front end | simulation |", "|---|---|---|"]
    for k, label in (("person_found", "person found where in view"),
                     ("missing_in_view", "keypoints in view reported missing"),
                     ("swap_frames", "frames with a left/right swap"),
                     ("conf_error_rank_corr", "rank correlation of confidence and error"),
                     ("kp_autocorr5", "keypoint error's autocorrelation at 5 frames"),
                     ("cam_rot_err_deg", "camera rotation error per frame, deg"),
                     ("lm3d_rot_deg", "3D landmarks: rotation of the clip, deg"),
                     ("lm3d_wander_deg", "3D landmarks: rotation per frame about it, deg"),
                     ("lm3d_autocorr5", "3D landmarks: residual's autocorrelation at 5 frames")):  # fmt: skip
        lines.append(f"| {label} | {med(real, k):.4f} | {med(sim, k):.4f} |")
    if all("flip_frames_by_view" in r for r in real + sim):
        from training.simulation.noise_fit import fit_facing_flips
        from training.simulation.observations import FLIP_BIN_DEG

        fr, fs = fit_facing_flips(real), fit_facing_flips(sim)
        for i, (a, b) in enumerate(zip(fr["flip_share"], fs["flip_share"])):
            lo = int(i * FLIP_BIN_DEG)
            lines.append(
                f"| body flipped front to back, view {lo}-{lo + int(FLIP_BIN_DEG)} deg (all clips) | {a:.4f} | {b:.4f} |"
            )
        lines.append(
            f"| body flipped front to back: mean run, frames | {fr['flip_len']:.2f} | {fs['flip_len']:.2f} |"
        )
    for key, label in (("kp_error_over_box", "error / box size"), ("kp_slope", "articulation slope (2D)"),
                       ("lm3d_kp_rms", "3D landmark residual, m"), ("lm3d_slope", "articulation slope (3D landmarks)")):  # fmt: skip
        per_kp = [np.nanmedian(np.array([r[key] for r in rs], float), axis=0) for rs in (real, sim)]
        for name, a, b in zip(KEYPOINT_NAMES, *per_kp):
            lines.append(f"| {name} {label} | {a:.4f} | {b:.4f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--benchmark", nargs="+", default=["cache/benchmark"],
                    help="the rendered benchmark's folder (several: only with --residuals-only / --fit-noise)")  # fmt: skip
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--clips", type=int, default=0, help="only the first N clips (0 = all rendered)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--json", help="also write the table and per-clip metrics here")
    ap.add_argument(
        "--residuals-only", action="store_true", help="only the detector's residuals (no network)"
    )
    ap.add_argument(
        "--fit-noise", metavar="OUT.toml", help="write SimConfig overrides fitted to the residuals"
    )
    args = ap.parse_args(argv)
    if args.residuals_only or args.fit_noise:
        real, sim = [], []
        for folder in args.benchmark:
            r, s_ = benchmark_residuals(folder, args.clips)
            real, sim = real + r, sim + s_
        print(format_residuals(real, sim))
        if args.fit_noise:
            from training.simulation.noise_fit import fit_lm3d_noise, fit_noise, overrides_toml

            text = overrides_toml({**fit_noise(real, sim), **fit_lm3d_noise(real)})
            with open(args.fit_noise, "w") as f:
                f.write(text)
            print(text)
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"residuals": real, "residuals_sim": sim}, f, indent=1)
        return 0
    if len(args.benchmark) != 1:
        ap.error("the evaluation takes one --benchmark folder")
    runner = WatchRunner(args.model, threads=args.threads)
    table, info = evaluate_benchmark(args.benchmark[0], runner, args.clips)
    print(format_rendered_table(table))
    if info.get("no_person"):
        print(
            f"no person found by the front end in {len(info['no_person'])} clips: {', '.join(info['no_person'])}"
        )
    perc = info["perception"]
    for size in sorted({(p["width"], p["height"]) for p in perc}):
        sel = [p for p in perc if (p["width"], p["height"]) == size]
        fr, sec = sum(p["frames"] for p in sel), sum(p["seconds"] for p in sel)
        print(
            f"perception at {size[0]}x{size[1]}: {fr} frames in {sec:.1f} s = {fr / max(sec, 1e-9):.1f} frames/s"
        )
    print(format_residuals(info["residuals"], info["residuals_sim"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"table": table, **info}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
