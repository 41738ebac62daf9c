"""The README's main job: import the bundled sample video headless, write a .blend and a preview.

Runs the whole product chain (video -> keypoints and camera motion -> bundled WATCH model ->
Result -> Blender scene) through the same CLI entry that `blender -b --command watch` uses, then
scores the Result against the sample's ground truth.
"""

from __future__ import annotations

import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "sample.mp4"
TRUTH = ROOT / "samples" / "sample_truth.npz"
OUT = ROOT / "out"


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from watch_blender.addon import cli

    OUT.mkdir(exist_ok=True)
    blend, preview, result = OUT / "sample.blend", OUT / "sample_preview.png", OUT / "sample_result.npz"
    t0 = time.perf_counter()
    argv = [
        "import",
        str(SAMPLE),
        "--out",
        str(blend),
        "--render",
        str(preview),
        "--save-result",
        str(result),
    ]
    code = cli.run(argv)
    if code != 0:
        return code
    print(
        f"[demo] imported {SAMPLE.name} in {time.perf_counter() - t0:.1f} s -> {blend}, {preview}, {result}"
    )
    if TRUTH.is_file():
        from evaluation.evaluate import evaluate_result_files

        metrics = evaluate_result_files(str(result), str(TRUTH))
        print(
            "[demo] against the sample's ground truth: "
            + ", ".join(f"{k} {v:.1f}" for k, v in metrics.items())
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
