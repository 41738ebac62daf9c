"""Where the end-to-end world error comes from on a rendered folder: the WATCH full row with one
observation, or one predicted quantity, replaced by the truth at a time.

    .venv/bin/python benchmarks/error_sources.py [--benchmark cache/benchmark] [--model M.onnx]

Inputs (the network runs again on each): the front end's observations as they are; without its 3D
landmarks (lm3d); with every keypoint confidence set to 1; with the left/right swaps undone against
the truth (arms and legs as two groups); with the front/back flips undone (the whole body's labels
and its 3D landmarks mirrored back where the shoulders and hips are crossed); with the truth's
camera rotation; the truth's 2D keypoints with the front end's 3D landmarks;
the truth's 2D keypoints alone (the harness's "ground-truth 2D keypoints" row).
Outputs (one prediction, then parts of the result replaced before scoring): the truth's pelvis
path; its vertical or horizontal part; the truth's root orientation; the truth's local pose; the
truth's pelvis path and root orientation (what is left is the local pose's share).
Prints W-MPJPE100 / WA-MPJPE100 / PA-MPJPE over the static and the moving clips and the median
ratio of predicted to true speed over 1 s (where the truth moves > 0.2 m/s). docs/BENCHMARK.md
"Where the error comes from" was made with this.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from evaluation import rendered  # noqa: E402
from evaluation.evaluate import net_rate_step, score_results  # noqa: E402
from training.metrics import w_mpjpe  # noqa: E402
from watch_blender.core.default_body import default_rest_joints  # noqa: E402
from watch_blender.core.keypoint_layout import MIRROR, depth_mirrored  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.result import Result, load_result  # noqa: E402
from watch_blender.core.skeleton import forward_kinematics  # noqa: E402

SIDE_GROUPS = (np.arange(5, 11), np.arange(11, 21))  # arms, legs


def unswapped(kp: np.ndarray, truth_kp: np.ndarray) -> np.ndarray:
    """kp (T, 21, 3) with each side group mirrored back where the mirror fits the truth 2x better."""
    out = kp.copy()
    for g in SIDE_GROUPS:
        seen = truth_kp[:, g, 2] > 0
        straight = np.where(seen, np.linalg.norm(kp[:, g, :2] - truth_kp[:, g, :2], axis=-1), 0).sum(1)
        crossed = np.where(seen, np.linalg.norm(kp[:, MIRROR[g], :2] - truth_kp[:, g, :2], axis=-1), 0).sum(1)
        sw = crossed < 0.5 * straight
        out[np.ix_(sw, g)] = kp[np.ix_(sw, MIRROR[g])]
    return out


def unflipped(obs: dict, truth: Result) -> dict:
    """The observations with the front end's front/back flips (rendered.flipped_frames) undone:
    the 2D labels mirrored back and the 3D landmarks mirrored back in depth."""
    flipped, _ = rendered.flipped_frames(*rendered.crossed_pairs(obs, truth))
    kp, lm = obs["kp2d"].copy(), np.asarray(obs["lm3d"], float).copy()
    kp[flipped] = kp[flipped][:, MIRROR]
    lm[flipped] = depth_mirrored(lm[flipped])
    return dict(obs, kp2d=kp, lm3d=lm)


def true_camera_rotation(obs: dict, truth: Result) -> dict:
    """The observations with the camera's frame-to-frame rotation (cam_dR) the truth's."""
    R = np.asarray(truth.cam_R, float)
    dR = np.broadcast_to(np.eye(3), R.shape).copy()
    dR[:-1] = np.swapaxes(R[:-1], -1, -2) @ R[1:]
    return dict(obs, cam_dR=dR)


def input_variants(obs: dict, truth: Result) -> dict[str, dict]:
    truth_kp = np.asarray(truth.kp2d, float)
    no_lm = dict(obs, lm3d_valid=np.zeros_like(obs["lm3d_valid"]))
    conf1 = obs["kp2d"].copy()
    conf1[..., 2] = (conf1[..., 2] > 0).astype(float)
    gt = rendered.with_truth_keypoints(obs, truth)
    return {
        "front end": obs,
        "front end, no 3D landmarks": no_lm,
        "front end, confidences 1": dict(obs, kp2d=conf1),
        "front end, swaps undone": dict(obs, kp2d=unswapped(obs["kp2d"], truth_kp)),
        "front end, front/back flips undone (2D and 3D landmarks)": unflipped(obs, truth),
        "front end, true camera rotation": true_camera_rotation(obs, truth),
        "true 2D + front end's 3D landmarks": dict(gt, lm3d=obs["lm3d"], lm3d_valid=obs["lm3d_valid"]),
        "true 2D keypoints": gt,
    }


def speed_ratio(pred_pelvis: np.ndarray, true_pelvis: np.ndarray, valid: np.ndarray) -> float:
    """Median of predicted / true horizontal distance covered over 30 frames (30 Hz arrays)."""

    def dist(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[30:, [0, 2]] - p[:-30, [0, 2]], axis=1)

    m = valid[30:] & valid[:-30] & (dist(true_pelvis) > 0.2)
    return float(np.median(dist(pred_pelvis)[m] / dist(true_pelvis)[m])) if m.any() else float("nan")


def output_variants(pred: Result, truth: Result) -> dict[str, tuple[float, float]]:
    """(W-MPJPE100, WA-MPJPE100) with parts of the prediction replaced by the truth's."""
    k = slice(None, None, net_rate_step(float(truth.mocap_framerate)))
    v = (np.asarray(truth.valid) & np.asarray(pred.valid))[k]
    pl, gl = pred.local_rotations()[k, :22], truth.local_rotations()[k, :22]
    pp, gp = pred.pelvis_w[k], truth.pelvis_w[k]
    rest = default_rest_joints(float(truth.body_scale), body_only=True)
    _, gj = forward_kinematics(gl, rest, gp)

    def score(local: np.ndarray, pelvis: np.ndarray) -> tuple[float, float]:
        _, j = forward_kinematics(local, rest, pelvis)
        wa, w = w_mpjpe(j[v], gj[v])
        return float(np.mean(w)), float(np.mean(wa))

    orient, pose = pl.copy(), gl.copy()
    orient[:, 0], pose[:, 0] = gl[:, 0], pl[:, 0]
    vertical, horizontal = pp.copy(), gp.copy()
    vertical[:, 1], horizontal[:, 1] = gp[:, 1], pp[:, 1]
    return {
        "true pelvis path": score(pl, gp),
        "true pelvis height (W's y)": score(pl, vertical),
        "true horizontal pelvis path": score(pl, horizontal),
        "true root orientation": score(orient, pp),
        "true local pose": score(pose, pp),
        "true pelvis path and root orientation": score(orient, gp),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--benchmark", default="cache/benchmark")
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--clips", type=int, default=0, help="only the first N clips (0 = all)")
    ap.add_argument("--only", nargs="*", help="only the input variants whose names contain one of these")
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model, threads=args.threads)
    rows: dict[tuple[str, str], list[list[float]]] = {}
    for clip in rendered.load_index(args.benchmark)[: args.clips or None]:
        truth = load_result(os.path.join(args.benchmark, clip["truth"]))
        obs, _ = rendered.observe_clip(args.benchmark, clip)
        if obs is None:
            continue
        group = "moving" if clip["protocol"] in rendered.MOVING else "static"
        k = slice(None, None, net_rate_step(float(truth.mocap_framerate)))
        for name, o in input_variants(obs, truth).items():
            if args.only and name != "front end" and not any(x in name for x in args.only):
                continue
            pred = rendered.predicted_result(o, runner, rendered.ROWS["WATCH full"])
            m = score_results(pred, truth)
            ok = (np.asarray(pred.valid) & np.asarray(truth.valid))[k]
            ratio = speed_ratio(pred.pelvis_w[k], truth.pelvis_w[k], ok)
            rows.setdefault((name, group), []).append(
                [m["W-MPJPE100"], m["WA-MPJPE100"], m["PA-MPJPE"], ratio]
            )
            if name == "front end":
                for out_name, (w, wa) in output_variants(pred, truth).items():
                    rows.setdefault(("prediction, " + out_name, group), []).append([w, wa, np.nan, np.nan])
        print(f"{clip['name']}: done", flush=True)
    print("| variant | static W / WA / PA | moving W / WA / PA | moving speed ratio |")
    print("|---|---|---|---|")
    names = list(dict.fromkeys(n for n, _ in rows))
    for name in sorted(names, key=lambda n: (n.startswith("prediction"), names.index(n))):
        cells = []
        for group in ("static", "moving"):
            a = np.asarray(rows.get((name, group), [[np.nan] * 4]), float)
            w, wa, pa = (
                float(np.nanmean(a[:, i])) if np.isfinite(a[:, i]).any() else np.nan for i in range(3)
            )
            cells.append(f"{w:.0f} / {wa:.0f}" + (f" / {pa:.1f}" if np.isfinite(pa) else ""))
        a = np.asarray(rows.get((name, "moving"), [[np.nan] * 4]), float)
        ratio = f"{np.nanmedian(a[:, 3]):.2f}" if np.isfinite(a[:, 3]).any() else "-"
        print(f"| {name} | {cells[0]} | {cells[1]} | {ratio} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
