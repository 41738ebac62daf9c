"""How core.model.trajectory_fusion's settings were chosen: the WATCH full row on rendered folders
with the fusion off, at its defaults, and with one setting changed at a time.

    .venv/bin/python benchmarks/fusion_variants.py [--folders cache/detector_mix cache/detector_mix2] [--model M.onnx]

The folders are rendered clips with cached front-end observations (evaluation.rendered; the
default ones are the training subjects' renders, training.detector_windows). Prints W-MPJPE100,
WA-MPJPE100, Jitter and foot sliding over the static and the moving clips. docs/BENCHMARK.md
"Camera fusion" was made with this.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import watch_blender.core.model.trajectory_fusion as fusion  # noqa: E402
from evaluation import rendered  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402

# (label, {module constant: value}); None: the fusion off
VARIANTS: list[tuple[str, dict | None]] = [
    ("fusion off", None),
    ("defaults", {}),
    ("no standing camera (STILL_SPEED 0)", {"STILL_SPEED": 0.0}),
    ("PELVIS_STEP 0.01", {"PELVIS_STEP": 0.01}),
    ("PELVIS_STEP 0.03", {"PELVIS_STEP": 0.03}),
    ("PELVIS_STEP_PLANTED 0.01", {"PELVIS_STEP_PLANTED": 0.01}),
    ("LATERAL 0.02", {"LATERAL": 0.02}),
    ("LATERAL 0.08", {"LATERAL": 0.08}),
    ("DEPTH 1.0", {"DEPTH": 1.0}),
    ("CAMERA_STEP_SHARE 1", {"CAMERA_STEP_SHARE": 1.0}),
    ("CAMERA_STEP_SHARE 4", {"CAMERA_STEP_SHARE": 4.0}),
    ("STILL_SHARE 0.1", {"STILL_SHARE": 0.1}),
]
METRICS = ("W-MPJPE100", "WA-MPJPE100", "Jitter", "FootSliding")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folders", nargs="*", default=["cache/detector_mix", "cache/detector_mix2"])
    ap.add_argument("--model", help="ONNX model (default: the bundled one)")
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model, threads=1)
    clips = rendered.scored_clips(args.folders)
    n_static = sum(p == "static" for p, _, _ in clips)
    print(f"{len(clips)} clips ({n_static} static) from {', '.join(args.folders)}")
    print("| variant | " + " | ".join(f"{m} static / moving" for m in METRICS) + " |")
    print("|---|" + "---|" * len(METRICS))
    defaults = {k: getattr(fusion, k) for k in dir(fusion) if k.isupper() and not k.startswith("_")}
    for label, change in VARIANTS:
        for k, v in defaults.items():
            setattr(fusion, k, v)
        for k, v in (change or {}).items():
            setattr(fusion, k, v)
        row = rendered.ROWS["WATCH full" if change is not None else "WATCH full, no camera fusion"]
        per: dict[bool, list[dict[str, float]]] = {True: [], False: []}
        for protocol, truth, obs in clips:
            per[protocol == "static"].append(
                rendered.score_results(rendered.predicted_result(obs, runner, row), truth)
            )
        cells = [f"{np.nanmean([m[k] for m in per[True]]):.1f} / {np.nanmean([m[k] for m in per[False]]):.1f}"
                 for k in METRICS]  # fmt: skip
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    for k, v in defaults.items():
        setattr(fusion, k, v)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
