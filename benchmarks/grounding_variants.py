"""How the grounding's settings were chosen (core.model.floor, core.model.ground_solve): the WATCH
full row on rendered folders without the grounding (the earlier camera fusion and pelvis lock),
with it at its defaults, and with one setting changed at a time; plus the plausibility harness's
figures of the truth and of each variant, so the GT-free figures can be read against the truth's.

    .venv/bin/python benchmarks/grounding_variants.py [--folders cache/valrender] [--variants N ...]

The folders are rendered clips with cached front-end observations (evaluation.rendered). Use
training-subject renders (``training.render.benchmark --split train``) to choose settings;
the benchmark's test subjects are scored once, by evaluation.rendered. Prints means over the
clips (median for the travel ratio, over clips that travel >= 2 m).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import watch_blender.core.model.floor as floor  # noqa: E402
import watch_blender.core.model.ground_solve as solve  # noqa: E402
import watch_blender.core.model.trajectory_fusion as fusion  # noqa: E402
from evaluation import plausibility, rendered  # noqa: E402
from watch_blender.core.default_body import default_rest_joints  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402

# (label, {(module, constant): value}); None: without the grounding
VARIANTS: list[tuple[str, dict | None]] = [
    ("no grounding (fusion + pelvis lock)", None),
    ("defaults", {}),
    ("floor plane corrects gravity", {(floor, "PLANE_CORRECTS_GRAVITY"): True}),
    ("STANCE_STEP 0.008", {(solve, "STANCE_STEP"): 0.008}),
    ("STANCE_STEP 0.002", {(solve, "STANCE_STEP"): 0.002}),
    ("SLIDE_SCALE 0.04", {(solve, "SLIDE_SCALE"): 0.04}),
    ("STANCE_ITERATIONS 1", {(solve, "STANCE_ITERATIONS"): 1}),
    ("PELVIS_STEP 0.05", {(solve, "PELVIS_STEP"): 0.05}),
    ("DEPTH 0.15", {(solve, "DEPTH"): 0.15}),
    ("DEPTH 0.6", {(solve, "DEPTH"): 0.6}),
    ("LATERAL 0.02", {(fusion, "LATERAL"): 0.02}),
    ("ACCEL 0.01", {(solve, "ACCEL"): 0.01}),
    ("ACCEL_FLIGHT 0.02", {(solve, "ACCEL_FLIGHT"): 0.02}),
    ("ACCEL_FLIGHT 0.03", {(solve, "ACCEL_FLIGHT"): 0.03}),
    ("CAMERA_STILL 0.002", {(solve, "CAMERA_STILL"): 0.002}),
    ("FLOOR_BAND 0.05", {(solve, "FLOOR_BAND"): 0.05}),
    ("GRAVITY_SECONDS 1", {(floor, "GRAVITY_SECONDS"): 1.0}),
    ("no speed gain (GAIN_RANGE 1-1)", {(solve, "GAIN_RANGE"): (1.0, 1.0)}),
    ("gain >= 1 (GAIN_RANGE 1-3)", {(solve, "GAIN_RANGE"): (1.0, 3.0)}),
    ("STANCE_STEP 0.016", {(solve, "STANCE_STEP"): 0.016}),
    ("PELVIS_STEP 0.01", {(solve, "PELVIS_STEP"): 0.01}),
    ("PELVIS_STEP_SHARE 0.25", {(solve, "PELVIS_STEP_SHARE"): 0.25}),
    ("PELVIS_STEP 0.1", {(solve, "PELVIS_STEP"): 0.1}),
    ("GAIN_RANGE 1-3, PELVIS_STEP 0.05", {(solve, "GAIN_RANGE"): (1.0, 3.0), (solve, "PELVIS_STEP"): 0.05}),
    ("GAIN_RANGE 1-3, STANCE_STEP 0.016", {(solve, "GAIN_RANGE"): (1.0, 3.0), (solve, "STANCE_STEP"): 0.016}),
    (
        "GAIN_RANGE 1-3, PELVIS_STEP 0.05, STANCE_STEP 0.016",
        {(solve, "GAIN_RANGE"): (1.0, 3.0), (solve, "PELVIS_STEP"): 0.05, (solve, "STANCE_STEP"): 0.016},
    ),
    ("GAIN_RANGE 1-1, PELVIS_STEP 0.05", {(solve, "GAIN_RANGE"): (1.0, 1.0), (solve, "PELVIS_STEP"): 0.05}),
    (
        "STANCE 0.008, ACCEL_FLIGHT 0.01, FLOOR_BAND 0.05",
        {(solve, "STANCE_STEP"): 0.008, (solve, "ACCEL_FLIGHT"): 0.01, (solve, "FLOOR_BAND"): 0.05},
    ),
    ("DEPTH 0.3 (the earlier fusion's)", {(solve, "DEPTH"): 0.3}),
    ("DEPTH 0.05", {(solve, "DEPTH"): 0.05}),
    ("DEPTH 0.025", {(solve, "DEPTH"): 0.025}),
]
METRICS = ("W-MPJPE100", "WA-MPJPE100", "PA-MPJPE", "Jitter", "FootSliding", "ContactP", "ContactR")
HARNESS = ("agreement_pct", "floor_spread_cm", "floor_drift_cm", "stance_speed_cms", "speed_p90_ms")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folders", nargs="*", default=["cache/valrender"])
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    ap.add_argument("--variants", type=int, nargs="*", help="indices into VARIANTS (default: all)")
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model, threads=1)
    rest = default_rest_joints()
    clips = rendered.scored_clips(args.folders)
    n_static = sum(p == "static" for p, _, _ in clips)
    print(f"{len(clips)} clips ({n_static} static) from {', '.join(args.folders)}")
    truth = [plausibility.score_result(t, rest) for _, t, _ in clips]
    print("truth: " + ", ".join(f"{k} {np.nanmedian([s[k] for s in truth]):.2f}" for k in HARNESS))
    cols = [f"{m} static / moving" for m in METRICS] + ["Travel (median)"] + list(HARNESS)
    print("| variant | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    chosen = VARIANTS if not args.variants else [VARIANTS[i] for i in args.variants]
    modules = (solve, floor, fusion)
    defaults = {
        (m, k): getattr(m, k) for m in modules for k in dir(m) if k.isupper() and not k.startswith("_")
    }
    for label, change in chosen:
        for (m, k), v in defaults.items():
            setattr(m, k, v)
        for (m, k), v in (change or {}).items():
            setattr(m, k, v)
        row = rendered.ROWS["WATCH full"]._replace(ground=change is not None)
        per: dict[bool, list[dict[str, float]]] = {True: [], False: []}
        harness = []
        for protocol, t, obs in clips:
            pred = rendered.predicted_result(obs, runner, row)
            per[protocol == "static"].append(rendered.score_results(pred, t))
            harness.append(plausibility.score_result(pred, rest))
        cells = [f"{np.nanmean([m[k] for m in per[True]]):.2f} / {np.nanmean([m[k] for m in per[False]]):.2f}"
                 for k in METRICS]  # fmt: skip
        cells.append(f"{np.nanmedian([m['Travel'] for m in per[True] + per[False]]):.2f}")
        cells += [f"{np.nanmedian([s[k] for s in harness]):.2f}" for k in HARNESS]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    for (m, k), v in defaults.items():
        setattr(m, k, v)
    return 0


if __name__ == "__main__":
    sys.exit(main())
