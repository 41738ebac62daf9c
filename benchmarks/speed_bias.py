"""The network's own world speed against the truth (issue 22, "find the velocity bias"): no fusion,
no foot lock, no grounding, only the network's body-frame velocity ``v_h`` integrated (eq. 7).

    .venv/bin/python benchmarks/speed_bias.py [--cache cache/motion] [--valrender cache/valrender]
        [--seconds 15] [--repeats 2] [--observations sim clean] [--model M.onnx]

1. Simulated: the val split of the motion cache, each clip cut into segments of ``--seconds``
   (the last one kept when it is at least half that long; shorter clips whole), each filmed under
   evaluation.evaluate's protocols (static, follow, orbit, handheld) ``--repeats`` times, with the
   training simulation's detector, gyro and VO noise (``sim``: evaluate.film_simulated) and/or exact
   cues with 2 px keypoint noise (``clean``: training.synthetic.film). The network runs with
   smoothing only (core.model.predict.run_model's smooth=True, hinge, foot lock, fusion and
   grounding off), through the decoder directly so that its smoothed ``v_h`` is at hand.
2. Rendered: the clips of ``--valrender`` (training subjects; cached front-end observations) with
   the row ``WATCH full, network trajectory`` (evaluation.rendered: the network's trajectory with
   the grounding's rigid levelling), the same network-only decoding as in 1 (``decoder``), and the
   network-only decoding on the truth's 2D keypoints (``true 2D``, evaluation.rendered's
   with_truth_keypoints).

Every sequence is cut into 1 s windows (30 frames at 30 Hz, not overlapping) with the person in
view throughout. Per window: d = the pelvis's horizontal displacement over the second (W's X and Z;
true and predicted), |v| = the sum of the per-frame magnitudes of v_h over the second (3D, m/s; the
true v_h = R_hw^T (p_{t+1} - p_t) smoothed with the outputs' Gaussian, core.model.smoothing's
SMOOTH_SIGMA, so that both are compared at the same bandwidth), straightness = d / |v| (1 = every
step in one horizontal direction), and the angle between the predicted and true v_h summed over the
second (in the body frame; the direction error of v_h apart from R_hw) and between the predicted and
true displacement (in W). Since d = |v| x straightness for both, the speed ratio splits into a
magnitude part (|v| ratio) and a direction part (straightness ratio).

Ratios are Σ predicted / Σ true over the windows of a group; ``median`` is the median of the
per-window ratio d_pred / d_true over windows where the truth moves > 0.2 m in the second
(benchmarks/error_sources.py's speed ratio). Speed bins are by the true d of each window.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from watch_blender.core.heading import local_velocity  # noqa: E402
from watch_blender.core.model.conditions import observations_to_conditions  # noqa: E402
from watch_blender.core.model.decoder import decode  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.model.output_layout import CONDITION_NAMES, split_outputs  # noqa: E402
from watch_blender.core.model.predict import apply_ablation  # noqa: E402
from watch_blender.core.model.smoothing import SMOOTH_SIGMA, gaussian_smooth, smooth_outputs  # noqa: E402
from watch_blender.core.result import load_result  # noqa: E402
from watch_blender.core.window_spec import NET_FPS  # noqa: E402

WIN = int(NET_FPS)  # frames per 1 s window
MOVING_M = 0.2  # m in 1 s: windows where the truth moves more count in the median ratio
SPEED_BINS = (0.0, 0.5, 1.0, 1.5, 2.5, np.inf)  # m/s, by the true displacement over 1 s
SIM_PROTOCOLS = ("static", "follow", "orbit", "handheld")


def network_only(conditions: dict[str, np.ndarray], valid: np.ndarray, runner: WatchRunner):
    """run_model(..., 'full', smooth=True, hinge/foot_lock/fuse/ground off) with the smoothed raw
    outputs' v_h: -> (pelvis_w (T, 3), v_h (T, 3) m per frame, valid (T,))."""
    c = apply_ablation(conditions, "full")
    raw = smooth_outputs(runner(c, valid))
    dec = decode(raw, c["cam_angvel"], c["bbox"], valid, cam_vel=c["cam_vel"])
    return dec.pelvis_w, split_outputs(raw)["v_h"], np.asarray(valid, bool)


def true_velocity(pelvis_w: np.ndarray, R_hw: np.ndarray) -> np.ndarray:
    """The true v_h (T, 3) m per frame, smoothed like the network's outputs."""
    return gaussian_smooth(local_velocity(pelvis_w, R_hw), SMOOTH_SIGMA)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))))


def windows(
    pred_p: np.ndarray, true_p: np.ndarray, v_pred: np.ndarray, v_true: np.ndarray, valid: np.ndarray
) -> list[dict[str, float]]:
    """Per 1 s window with every frame valid: true / predicted displacement (m), |v| (m),
    the angles between the summed v_h and between the displacements (deg)."""
    out = []
    T = len(true_p)
    for s in range(0, T - WIN, WIN):
        if not valid[s : s + WIN + 1].all():
            continue
        dt, dp = true_p[s + WIN] - true_p[s], pred_p[s + WIN] - pred_p[s]
        vt, vp = v_true[s : s + WIN], v_pred[s : s + WIN]
        out.append({
            "d_true": float(np.linalg.norm(dt[[0, 2]])),
            "d_pred": float(np.linalg.norm(dp[[0, 2]])),
            "v_true": float(np.linalg.norm(vt, axis=1).sum()),
            "v_pred": float(np.linalg.norm(vp, axis=1).sum()),
            "ang_vh": _angle_deg(vp.sum(0), vt.sum(0)),
            "ang_w": _angle_deg(dp[[0, 2]], dt[[0, 2]]),
        })  # fmt: skip
    return out


def summary(ws: list[dict[str, float]]) -> dict[str, float]:
    """A group of windows -> n, mean true speed, ratios (Σ pred / Σ true), median ratio, angles."""
    if not ws:
        return {"n": 0}
    a = {k: np.array([w[k] for w in ws]) for k in ws[0]}
    moving = a["d_true"] > MOVING_M
    st_t = a["d_true"].sum() / max(a["v_true"].sum(), 1e-9)
    st_p = a["d_pred"].sum() / max(a["v_pred"].sum(), 1e-9)
    med = lambda x: float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan")  # noqa: E731
    return {
        "n": len(ws),
        "speed": float(a["d_true"].mean()),
        "ratio": float(a["d_pred"].sum() / max(a["d_true"].sum(), 1e-9)),
        "median": float(np.median(a["d_pred"][moving] / a["d_true"][moving])) if moving.any() else float("nan"),
        "v_ratio": float(a["v_pred"].sum() / max(a["v_true"].sum(), 1e-9)),
        "straight_true": float(st_t),
        "straight_ratio": float(st_p / max(st_t, 1e-9)),
        "ang_vh": med(a["ang_vh"][moving]),
        "ang_w": med(a["ang_w"][moving]),
    }  # fmt: skip


HEAD = (
    "| windows | true m/s | speed ratio Σ | speed ratio median | v_h magnitude ratio | straightness true"
    " | straightness ratio | v_h direction err, deg | world direction err, deg |"
)


def row_cells(s: dict[str, float]) -> str:
    if not s.get("n"):
        return "| 0 |" + " - |" * 8
    return (
        f"| {s['n']} | {s['speed']:.2f} | {s['ratio']:.2f} | {s['median']:.2f} | {s['v_ratio']:.2f}"
        f" | {s['straight_true']:.2f} | {s['straight_ratio']:.2f} | {s['ang_vh']:.0f} | {s['ang_w']:.0f} |"
    )


def table(title: str, groups: dict[str, list[dict[str, float]]]) -> str:
    n_cols = HEAD.count("|") - 1
    lines = [f"| {title} " + HEAD, "|---" * (n_cols + 1) + "|"]
    for name, ws in groups.items():
        lines.append(f"| {name} " + row_cells(summary(ws)))
    return "\n".join(lines)


def speed_bin(d: float) -> str:
    for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:]):
        if lo <= d < hi:
            return f"< {SPEED_BINS[1]}" if lo == 0 else (f"> {lo}" if hi == np.inf else f"{lo}-{hi}")
    return "?"


def by_bin(ws: list[dict[str, float]]) -> dict[str, list[dict[str, float]]]:
    out = {speed_bin(0.5 * (lo + min(hi, lo + 1))): [] for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:])}
    for w in ws:
        out[speed_bin(w["d_true"])].append(w)
    return out


def kind_by_bin(ws: list[dict[str, float]]) -> dict[str, list[dict[str, float]]]:
    """{'kind, bin': windows} for the bins with windows."""
    return {f"{k}, {b}": v for k, kw in group(ws, "kind").items() for b, v in by_bin(kw).items() if v}


def segments(T: int, frames: int) -> list[slice]:
    """Consecutive cuts of ``frames`` (the last one kept when at least half as long; a short clip whole)."""
    if T <= frames:
        return [slice(0, T)]
    cuts = [slice(a, a + frames) for a in range(0, T - frames + 1, frames)]
    rest = T - cuts[-1].stop
    if rest >= frames // 2:
        cuts.append(slice(cuts[-1].stop, T))
    return cuts


def simulated(args, runner: WatchRunner, log=print) -> dict[str, list[dict]]:
    """{observations mode: windows (each with kind, protocol, clip)} over the val split."""
    from evaluation.evaluate import clip_motion, film_simulated
    from training.mocap import load_motion_cache
    from training.synthetic import film

    clips = load_motion_cache(args.cache, args.split)[: args.clips or None]
    out: dict[str, list[dict]] = {m: [] for m in args.observations}
    frames = int(round(args.seconds * NET_FPS))
    for c_i, clip in enumerate(clips):
        full = clip_motion(clip)
        name, kind = clip.meta.get("name", str(c_i)), clip.meta.get("kind", "other")
        for s_i, cut in enumerate(segments(len(full["pelvis_w"]), frames)):
            motion = dict(full, local_rot=full["local_rot"][cut], pelvis_w=full["pelvis_w"][cut])
            for p_i, protocol in enumerate(SIM_PROTOCOLS):
                for r in range(args.repeats):
                    for mode in args.observations:
                        rng = np.random.default_rng([args.seed, c_i, s_i, p_i, r])
                        if mode == "sim":
                            seq = film_simulated(motion, protocol, rng)
                        else:
                            seq = film(motion, protocol, rng, kp_noise_px=2.0)
                        cond = {n: seq[n] for n in CONDITION_NAMES}
                        pel, v, valid = network_only(cond, seq["valid"], runner)
                        vt = true_velocity(seq["pelvis_w"], seq["R_hw"])
                        for w in windows(pel, seq["pelvis_w"], v, vt, valid):
                            out[mode].append({**w, "kind": kind, "protocol": protocol, "clip": name})
        log(f"simulated {name} ({kind}): done", flush=True)
    return out


def rendered_windows(args, runner: WatchRunner, log=print) -> tuple[dict[str, list[dict]], list[dict]]:
    """{variant: windows} over the rendered clips, and the clips' index rows (with their kind)."""
    from evaluation import rendered

    index = json.loads((Path(args.cache) / "index.json").read_text())
    kinds = {e["name"]: e.get("kind", "other") for e in index["clips"]}
    out: dict[str, list[dict]] = {"network trajectory (row)": [], "decoder": [], "true 2D": []}
    clips = []
    row = rendered.ROWS["WATCH full, network trajectory"]
    for clip in rendered.load_index(args.valrender)[: args.rendered_clips or None]:
        truth = load_result(os.path.join(args.valrender, clip["truth"]))
        obs, _ = rendered.observe_clip(args.valrender, clip)
        if obs is None:
            log(f"{clip['name']}: the front end found no person")
            continue
        kind = kinds.get(clip.get("source_clip", ""), "other")
        clips.append({**clip, "kind": kind})
        tp = np.asarray(truth.pelvis_w, float)
        vt = true_velocity(tp, np.asarray(truth.R_hw, float))
        tag = {"kind": kind, "protocol": clip["protocol"], "clip": clip["name"]}
        res = rendered.predicted_result(obs, runner, row)
        ok = np.asarray(res.valid, bool) & np.asarray(truth.valid, bool)
        _, v_row, _ = network_only(*observations_to_conditions(obs)[:2], runner)
        out["network trajectory (row)"] += [{**w, **tag} for w in windows(res.pelvis_w, tp, v_row, vt, ok)]
        for name, o in (("decoder", obs), ("true 2D", rendered.with_truth_keypoints(obs, truth))):
            cond, valid, _ = observations_to_conditions(o)
            pel, v, valid = network_only(cond, valid, runner)
            ok = valid & np.asarray(truth.valid, bool)
            out[name] += [{**w, **tag} for w in windows(pel, tp, v, vt, ok)]
        log(f"rendered {clip['name']}: done", flush=True)
    return out, clips


def group(ws: list[dict], key: str, order: list[str] | None = None) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {k: [] for k in (order or [])}
    for w in ws:
        out.setdefault(w[key], []).append(w)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--cache", default="cache/motion")
    ap.add_argument("--split", default="val")
    ap.add_argument(
        "--valrender", default="cache/valrender", help="rendered training-subject clips ('' = none)"
    )
    ap.add_argument("--seconds", type=float, default=15.0, help="segment length of the simulated clips")
    ap.add_argument("--clips", type=int, default=0, help="at most this many motion clips (0 = all)")
    ap.add_argument(
        "--rendered-clips", type=int, default=0, help="at most this many rendered clips (0 = all)"
    )
    ap.add_argument("--repeats", type=int, default=2, help="filmings per segment and protocol")
    ap.add_argument("--observations", nargs="+", choices=("sim", "clean"), default=["sim", "clean"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="also write every window here")
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model, threads=args.threads)
    t0 = time.perf_counter()
    sim = simulated(args, runner)
    rend, clips = rendered_windows(args, runner) if args.valrender else ({}, [])
    labels = {"sim": "simulation's noise (film_simulated)", "clean": "exact cues + 2 px (film)"}
    for mode, ws in sim.items():
        print(f"\n### Simulated, val split, {labels[mode]}: {len(ws)} windows\n")
        print(table("kind", {"all": ws, **group(ws, "kind")}))
        print()
        print(table("true speed, m/s", by_bin(ws)))
        print()
        print(table("kind, true speed, m/s", kind_by_bin(ws)))
        print()
        moving = [w for w in ws if w["protocol"] != "static"]
        print(table("protocol", {"moving (three)": moving, **group(ws, "protocol", list(SIM_PROTOCOLS))}))
    if rend:
        print(f"\n### Rendered training-subject clips ({args.valrender}): {len(clips)} clips\n")
        order = ["static", "panning", "following", "orbiting", "handheld"]
        rows: dict[str, list[dict]] = {}
        for name, ws in rend.items():
            moving = [w for w in ws if w["protocol"] != "static"]
            per = {"all": ws, "moving (all four)": moving, **group(ws, "protocol", order)}
            rows.update({f"{name}, {p}": v for p, v in per.items()})
        print(table("variant, protocol", rows))
        print()
        print(
            table(
                "variant, kind",
                {f"{n}, {k}": v for n, ws in rend.items() for k, v in group(ws, "kind").items()},
            )
        )
        print()
        print(
            table(
                "variant, true speed, m/s",
                {f"{n}, {b}": v for n, ws in rend.items() for b, v in by_bin(ws).items() if v},
            )
        )
        print("\nper clip (network trajectory row's speed ratio; decoder; true 2D)\n")
        print("| clip | protocol | kind | windows | true m/s | row Σ / median | decoder Σ / median"
              " | decoder v_h magnitude ratio | decoder straightness ratio | true 2D Σ / median | true 2D v_h magnitude ratio |")  # fmt: skip
        print("|---" * 11 + "|")
        for c in clips:
            s = {k: summary([w for w in ws if w["clip"] == c["name"]]) for k, ws in rend.items()}
            r, d, g = s["network trajectory (row)"], s["decoder"], s["true 2D"]
            if not d.get("n"):
                print(f"| {c['name']} | {c['protocol']} | {c['kind']} | 0 |" + " - |" * 7)
                continue
            print(f"| {c['name']} | {c['protocol']} | {c['kind']} | {d['n']} | {d['speed']:.2f}"
                  f" | {r['ratio']:.2f} / {r['median']:.2f} | {d['ratio']:.2f} / {d['median']:.2f}"
                  f" | {d['v_ratio']:.2f} | {d['straight_ratio']:.2f}"
                  f" | {g['ratio']:.2f} / {g['median']:.2f} | {g['v_ratio']:.2f} |")  # fmt: skip
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"simulated": sim, "rendered": rend}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
