"""Evaluate a WATCH model on held-out motion through simulated camera protocols, or a Result file.

    python -m evaluation.evaluate --model watch_blender/core/assets/watch_small.onnx --cache cache/motion --split val
    (--split test: the benchmark's subjects, for the once-per-model report; val for every choice)
    python -m evaluation.evaluate --model M.onnx --synthetic 4          # procedural walks, no data
    python -m evaluation.evaluate --result pred.npz --gt truth.npz

For each camera protocol (static; follow = walking/following; orbit; handheld) every held-out clip
is filmed (training.synthetic.film: exact gyro / VO direction, 2 px keypoint noise; or with
``--observations sim`` the training simulation's detector, gyro and VO noise) and run through the
rows of ``ROWS``: WATCH full (raw, with smoothing, with all of the add-on's post-processes), w/o
camera translation cue (cam_vel zeroed), hard decoding (pelvis_w = cam_t + R_cam transl_c) and the
static-camera assumption (cam_angvel = identity, cam_vel invalid). Metrics are
training.metrics (GVHMR definitions), averaged over clips.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, NamedTuple

import numpy as np

from training.metrics import contact_precision_recall, net_rate_step, sequence_metrics
from training.synthetic import PROTOCOLS, film, procedural_motion
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.geometry import resample_linear, resample_rotations, sixd_to_matrix
from watch_blender.core.model.conditions import USE_LM3D
from watch_blender.core.model.decoder import Decoded
from watch_blender.core.model.onnx_runner import WatchRunner
from watch_blender.core.model.output_layout import CONDITION_NAMES
from watch_blender.core.model.predict import run_model
from watch_blender.core.skeleton import forward_kinematics
from watch_blender.core.window_spec import NET_FPS


class Row(NamedTuple):
    """One row of a table: core.model.predict's ablation, its post-processes, whose keypoints
    (``keypoints`` is the rendered benchmark's: 'detector' or 'truth')."""

    ablation: str
    smooth: bool = True
    foot_lock: bool = True
    pin_feet: bool = False
    hinge: bool = True
    fuse: bool = True
    keypoints: str = "detector"
    ground: bool = True
    use_lm3d: bool = USE_LM3D  # the detector's 3D landmarks given to the network (as core does)


_RAW = {"smooth": False, "foot_lock": False, "hinge": False, "fuse": False}
ROWS: dict[str, Row] = {
    "WATCH full": Row("full", **_RAW),
    "WATCH full + smoothing": Row("full", foot_lock=False, hinge=False, fuse=False),
    "WATCH full + smoothing + hinges + foot lock": Row("full", fuse=False),
    "WATCH full + all post-processes (+ camera fusion)": Row("full"),
    "w/o camera translation cue": Row("no_cam_vel", **_RAW),
    "hard decoding": Row("hard", **_RAW),
    "static-camera assumption": Row("static_camera", **_RAW),
}
COLUMNS = (
    "WA-MPJPE100",
    "W-MPJPE100",
    "RTE",
    "Jitter",
    "FootSliding",
    "PA-MPJPE",
    "MPJPE",
    "Accel",
    "CamRot",
    "CamTrans",
    "LocalRot",
    "Travel",
    "ContactP",
    "ContactR",
)


def clip_motion(clip: Any, max_frames: int | None = None) -> dict[str, np.ndarray]:
    """A motion clip (training.mocap.Clip or alike) -> film()'s motion dict at 30 Hz."""
    fps = float(getattr(clip, "fps", NET_FPS) or NET_FPS)
    rot = np.asarray(clip.local_rot, dtype=np.float64)[:, :22]
    pel = np.asarray(clip.pelvis_w, dtype=np.float64)
    if abs(fps - NET_FPS) > 1e-6:
        t_src = np.arange(len(rot)) / fps
        t_dst = np.arange(int((len(rot) - 1) * NET_FPS / fps) + 1) / NET_FPS
        rot, pel = resample_rotations(rot, t_src, t_dst), resample_linear(pel, t_src, t_dst)
    if max_frames:
        rot, pel = rot[:max_frames], pel[:max_frames]
    return {"local_rot": rot, "pelvis_w": pel, "rest_joints": np.asarray(clip.rest_joints)[:22],
            "body_scale": float(getattr(clip, "body_scale", 1.0))}  # fmt: skip


def predicted_joints(dec: Decoded) -> tuple[np.ndarray, np.ndarray]:
    """World and camera-space joints (T, 22, 3) of a decoded sequence on the default skeleton x body_scale."""
    rest = default_rest_joints(dec.body_scale, body_only=True)
    _, jw = forward_kinematics(dec.local_rot, rest, dec.pelvis_w)
    local_c = np.concatenate([dec.R_hc[:, None], dec.body_pose], 1)
    _, jc = forward_kinematics(local_c, rest, dec.transl_c)
    return jw, jc


def evaluate_sequence(
    seq: dict[str, np.ndarray],
    runner: WatchRunner,
    row: Row,
) -> dict[str, float]:
    """Metrics of one filmed sequence (film()'s dict) for one row (its ablation and post-processes)."""
    cond = {n: seq[n] for n in CONDITION_NAMES}
    if not row.use_lm3d:  # as core.model.conditions gives the network the observations
        cond["lm3d"] = np.zeros_like(cond["lm3d"])
    dec = run_model(cond, seq["valid"], runner, row.ablation, row.foot_lock, default_rest_joints(body_only=True),
                    smooth=row.smooth, pin_feet=row.pin_feet, hinge=row.hinge, fuse=row.fuse,
                    ground=row.ground)  # fmt: skip
    jw, jc = predicted_joints(dec)
    cams = (dec.R_cam, dec.cam_t, seq["cam_R"], seq["cam_t"])
    rots = (dec.body_pose, sixd_to_matrix(seq["body_pose"]))
    return sequence_metrics(jw, seq["joints_w"], jc, seq["joints_c"], cams, seq["valid"], rots=rots)


# protocol -> (the training simulation's camera kind, probability of handheld shake)
_SIM_PROTOCOLS = {"static": ("static", 0.0), "follow": ("following", 0.0), "orbit": ("orbiting", 0.0),
                  "handheld": ("static", 1.0)}  # fmt: skip


def film_simulated(
    motion: dict[str, np.ndarray], protocol: str, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Film with training.simulation (its detector, gyro and VO noise models) instead of film()."""
    from training.simulation import Motion, SimConfig, simulate_window

    kind, shake = _SIM_PROTOCOLS[protocol]
    cfg = SimConfig().replace(camera_kinds={kind: 1.0}, p_shake=shake)
    m = Motion(
        motion["local_rot"], motion["pelvis_w"], motion["rest_joints"], float(motion.get("body_scale", 1.0))
    )
    return simulate_window(m, rng, None, cfg)


def evaluate_protocols(
    motions: list[dict[str, np.ndarray]],
    runner: WatchRunner,
    protocols: tuple[str, ...] = PROTOCOLS,
    seed: int = 0,
    kp_noise_px: float = 2.0,
    observations: str = "clean",
) -> dict[str, dict[str, dict[str, float]]]:
    """{protocol: {row: {metric: mean over motions}}}.

    observations: 'clean' (film(): exact gyro and VO direction, ``kp_noise_px`` keypoint noise) or
    'sim' (the training simulation's noise models).
    """
    table: dict[str, dict[str, dict[str, float]]] = {}
    for p_i, protocol in enumerate(protocols):
        per_row: dict[str, list[dict[str, float]]] = {r: [] for r in ROWS}
        for m_i, motion in enumerate(motions):
            rng = np.random.default_rng([seed, p_i, m_i])
            if observations == "sim":
                seq = film_simulated(motion, protocol, rng)
            else:
                seq = film(motion, protocol, rng, kp_noise_px=kp_noise_px)
            if seq["valid"].sum() < 10:
                continue
            for name, r in ROWS.items():
                per_row[name].append(evaluate_sequence(seq, runner, r))
        table[protocol] = {
            row: {k: _nanmean([m[k] for m in ms]) for k in ms[0]} for row, ms in per_row.items() if ms
        }
    return table


def _nanmean(x: list[float]) -> float:
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def result_joints(r: Any) -> tuple[np.ndarray, np.ndarray]:
    """World and camera-space joints (T, 22, 3) of a Result on the default skeleton x its body_scale."""
    rest = default_rest_joints(float(r.body_scale), body_only=True)
    local = r.local_rotations()[:, :22]
    _, jw = forward_kinematics(local, rest, r.pelvis_w)
    local_c = local.copy()
    local_c[:, 0] = r.R_hc
    _, jc = forward_kinematics(local_c, rest, r.transl_c)
    return jw, jc


def score_results(pred: Any, gt: Any) -> dict[str, float]:
    """Metrics of a predicted Result against a ground-truth Result of the same frames, at 30 Hz."""
    if pred.R_hw.shape[0] != gt.R_hw.shape[0]:
        raise InputFormatError(
            f"the Results have {pred.R_hw.shape[0]} and {gt.R_hw.shape[0]} frames; they must match"
        )
    (pw, pc), (gw, gc) = result_joints(pred), result_joints(gt)
    step = net_rate_step(float(gt.mocap_framerate))
    valid = np.asarray(gt.valid) & np.asarray(pred.valid)
    k = slice(None, None, step)
    cams = (pred.cam_R[k], pred.cam_t[k], gt.cam_R[k], gt.cam_t[k])
    rots = (pred.local_rotations()[k, 1:22], gt.local_rotations()[k, 1:22])
    fps = float(gt.mocap_framerate) / step
    out = sequence_metrics(pw[k], gw[k], pc[k], gc[k], cams, valid[k], fps, rots=rots)
    feet = slice(0, 4)  # ankles and feet: the contacts a foot lock anchors on
    out["ContactP"], out["ContactR"] = contact_precision_recall(
        pred.contact[valid, feet], gt.contact[valid, feet]
    )
    return out


def evaluate_result_files(pred_path: str, gt_path: str) -> dict[str, float]:
    """Metrics of a predicted Result file against a ground-truth Result file (same frames)."""
    from watch_blender.core.result import load_result

    return score_results(load_result(pred_path), load_result(gt_path))


def format_table(table: dict[str, dict[str, dict[str, float]]]) -> str:
    lines = []
    head = f"{'row':<36}" + "".join(f"{c:>12}" for c in COLUMNS)
    for protocol, rows in table.items():
        lines += [f"== protocol: {protocol}", head]
        for row, m in rows.items():
            lines.append(f"{row:<36}" + "".join(f"{m.get(c, float('nan')):>12.2f}" for c in COLUMNS))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--cache", help="motion cache directory (training.mocap)")
    ap.add_argument("--split", default="val", help="val (choices; default) or test (the report)")
    ap.add_argument("--synthetic", type=int, default=0, help="use N procedural walks instead of a cache")
    ap.add_argument("--frames", type=int, default=600, help="frames per clip (30 Hz)")
    ap.add_argument("--clips", type=int, default=0, help="at most this many clips (0 = all)")
    ap.add_argument("--protocols", nargs="*", default=list(PROTOCOLS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument(
        "--observations",
        choices=("clean", "sim"),
        default="clean",
        help="clean: exact camera cues + 2 px keypoint noise; sim: the training simulation's noise",
    )
    ap.add_argument("--json", help="also write the table here")
    ap.add_argument("--result", help="predicted Result .npz")
    ap.add_argument("--gt", help="ground-truth Result .npz")
    args = ap.parse_args(argv)
    if args.result or args.gt:
        if not (args.result and args.gt):
            ap.error("--result and --gt go together")
        metrics = evaluate_result_files(args.result, args.gt)
        print("".join(f"{k:>12}" for k in metrics))
        print("".join(f"{v:>12.2f}" for v in metrics.values()))
        return 0
    runner = WatchRunner(args.model, threads=args.threads)
    if args.synthetic:
        rng = np.random.default_rng(args.seed)
        motions = [
            procedural_motion(args.frames, rng, float(rng.uniform(0.9, 1.1))) for _ in range(args.synthetic)
        ]
    elif args.cache:
        from training.mocap import load_motion_cache

        clips = list(load_motion_cache(args.cache, args.split))
        if args.clips:
            clips = clips[: args.clips]
        motions = [clip_motion(c, args.frames) for c in clips]
    else:
        ap.error("give --cache DIR (held-out motion) or --synthetic N")
    table = evaluate_protocols(
        motions, runner, tuple(args.protocols), args.seed, observations=args.observations
    )
    print(format_table(table))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
