"""Where the world error comes from: one predicted quantity at a time replaced by the truth.

    .venv/bin/python benchmarks/oracle_trajectory.py [--model M.onnx] [--frames 450]

Held-out clips (the motion cache's val split) are filmed through the training simulation's noise
models (static / following / orbiting), run through the model with the add-on's post-processes,
and scored (W-MPJPE100, WA-MPJPE100) as predicted and with the truth put in for: the body's
world orientation R_hw, only its heading, the speed of the body-frame velocity v_h, v_h itself,
and the whole pelvis trajectory. The trajectory is re-integrated (eq. 7) from the predicted
first pelvis position each time. docs/MODEL_CARD.md "Where the world error is" was made with this.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from evaluation.evaluate import clip_motion, film_simulated, predicted_joints  # noqa: E402
from training.metrics import sequence_metrics  # noqa: E402
from watch_blender.core.default_body import default_rest_joints  # noqa: E402
from watch_blender.core.heading import heading_of, integrate_velocity  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.model.output_layout import CONDITION_NAMES  # noqa: E402
from watch_blender.core.model.predict import run_model  # noqa: E402

ROWS = ("nothing", "R_hw", "heading of R_hw", "speed of v_h", "v_h", "pelvis trajectory")


def _integrate(v: np.ndarray, R: np.ndarray, p0: np.ndarray) -> np.ndarray:
    p = integrate_velocity(v, R)
    return p + (p0 - p[0])


def oracle_variants(dec, seq: dict[str, np.ndarray]) -> dict[str, object]:  # noqa: ANN001
    """{row: a Decoded with that quantity taken from the simulated window's truth}."""
    dp = np.diff(dec.pelvis_w, axis=0)
    v = np.einsum("tji,tj->ti", dec.R_hw[:-1], dp)
    v = np.concatenate([v, v[-1:]])  # the predicted v_h behind the decoded (and locked) pelvis
    p0 = dec.pelvis_w[0]
    out = {"nothing": dec}

    def with_(R_hw: np.ndarray | None = None, pelvis: np.ndarray | None = None):  # noqa: ANN202
        d = copy.copy(dec)
        if R_hw is not None:
            d.R_hw = R_hw
        d.pelvis_w = pelvis
        return d

    out["R_hw"] = with_(seq["R_hw"], _integrate(v, seq["R_hw"], p0))
    fixed = heading_of(seq["R_hw"]) @ np.swapaxes(heading_of(dec.R_hw), -1, -2) @ dec.R_hw
    out["heading of R_hw"] = with_(fixed, _integrate(v, fixed, p0))
    ratio = np.linalg.norm(seq["v_h"], axis=-1, keepdims=True) / np.maximum(
        np.linalg.norm(v, axis=-1, keepdims=True), 1e-6
    )
    out["speed of v_h"] = with_(None, _integrate(v * ratio, dec.R_hw, p0))
    out["v_h"] = with_(None, _integrate(seq["v_h"], dec.R_hw, p0))
    out["pelvis trajectory"] = with_(None, np.asarray(seq["pelvis_w"], dtype=np.float64))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--cache", default="cache/motion")
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--protocols", nargs="*", default=["static", "follow", "orbit"])
    args = ap.parse_args(argv)
    from training.train import _motion_cache_loader

    runner = WatchRunner(args.model, threads=1)
    motions = [clip_motion(c, args.frames) for c in _motion_cache_loader()(args.cache, "val")]
    rest = default_rest_joints()[:22]
    print("| replaced by the truth | " + " | ".join(f"W / WA {p}" for p in args.protocols) + " |")
    table: dict[str, list[str]] = {r: [] for r in ROWS}
    for p_i, protocol in enumerate(args.protocols):
        scores: dict[str, list[dict[str, float]]] = {r: [] for r in ROWS}
        for m_i, motion in enumerate(motions):
            seq = film_simulated(motion, protocol, np.random.default_rng([0, p_i, m_i]))
            cond = {k: seq[k] for k in CONDITION_NAMES}
            dec = run_model(cond, seq["valid"], runner, "full", True, rest, smooth=True, hinge=True)
            for row, d in oracle_variants(dec, seq).items():
                jw, jc = predicted_joints(d)
                scores[row].append(
                    sequence_metrics(jw, seq["joints_w"], jc, seq["joints_c"], None, seq["valid"])
                )
        for row, ms in scores.items():
            w = np.nanmean([m["W-MPJPE100"] for m in ms])
            wa = np.nanmean([m["WA-MPJPE100"] for m in ms])
            table[row].append(f"{w:.0f} / {wa:.0f}")
    for row in ROWS:
        print(f"| {row} | " + " | ".join(table[row]) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
