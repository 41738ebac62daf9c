"""Front/back flips of the imported body, at the clip's opening and after (issue 22, item 3).

    python benchmarks/opening_flips.py --benchmark cache/valrender [--model M.onnx] [--opening 3.5]

For each rendered clip (training.render.benchmark's folder, the front end's observations cached
beside it) the add-on's default import (evaluation.rendered's "WATCH full") is compared with the
truth in the camera: a frame is *flipped* when the body's forward axis (S +Z, through ``R_hc``)
points more than 90 deg away from the truth's, on the camera's horizontal plane. A *back view* is a
frame where the truth faces more than 120 deg away from the camera. Printed: per clip the share of
flipped frames in the opening (the first ``--opening`` seconds) and after, and over all clips the
share of back-view frames flipped, in the opening and after. Choices are made on training-subject
renders (cache/valrender); the test benchmark (cache/benchmark) is run once per bundled model.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from evaluation import rendered  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.result import load_result  # noqa: E402

BACK_VIEW_DEG = 120.0


def horizontal_facing(R_hc: np.ndarray) -> np.ndarray:
    """(T, 3, 3) body-to-camera -> (T,) heading of the body's forward axis on the camera's x-z plane,
    rad; 0 = facing the camera (forward along -z), pi = facing away."""
    f = R_hc[:, :, 2]
    return np.arctan2(f[:, 0], -f[:, 2])


def flips(pred_R_hc: np.ndarray, true_R_hc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flipped (T,) bool, view (T,) deg from facing the camera) for predicted and true R_hc (T, 3, 3)."""
    a, b = horizontal_facing(pred_R_hc), horizontal_facing(true_R_hc)
    diff = np.abs(np.angle(np.exp(1j * (a - b))))
    return diff > np.pi / 2, np.degrees(np.abs(b))


def _share(flipped: np.ndarray, sel: np.ndarray) -> str:
    return f"{(flipped & sel).sum() / max(sel.sum(), 1):.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--benchmark", default="cache/valrender")
    ap.add_argument("--model", default=None)
    ap.add_argument("--opening", type=float, default=3.5, help="seconds counted as the opening")
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model) if args.model else WatchRunner()
    row = rendered.ROWS["WATCH full"]
    tot = {"open": [0, 0], "after": [0, 0]}  # back-view frames flipped, back-view frames
    print("| clip | back view at start | opening flipped | after flipped |")
    print("|---|---|---|---|")
    for clip in rendered.load_index(args.benchmark):
        truth = load_result(os.path.join(args.benchmark, clip["truth"]))
        obs, _ = rendered.observe_clip(args.benchmark, clip)
        if obs is None:
            continue
        pred = rendered.predicted_result(obs, runner, row)
        T = min(len(pred.R_hc), len(truth.R_hc))
        ok = np.asarray(pred.valid[:T], bool) & np.asarray(truth.valid[:T], bool)
        flipped, view = flips(np.asarray(pred.R_hc[:T], float), np.asarray(truth.R_hc[:T], float))
        t = np.arange(T) / float(truth.fps)
        opening = t < args.opening
        back = view > BACK_VIEW_DEG
        for name, part in (("open", opening), ("after", ~opening)):
            sel = ok & part & back
            tot[name][0] += int((flipped & sel).sum())
            tot[name][1] += int(sel.sum())
        start_back = f"{back[ok & opening].mean():.2f}" if (ok & opening).any() else "-"
        cells = [_share(flipped, ok & part) for part in (opening, ~opening)]
        print(f"| {clip['name']} | {start_back} | {cells[0]} | {cells[1]} |", flush=True)
    for name, (n, d) in tot.items():
        print(f"back-view frames flipped, {name}: {n} / {d} = {n / max(d, 1):.3f}")
    n = tot["open"][0] + tot["after"][0]
    d = tot["open"][1] + tot["after"][1]
    print(f"back-view frames flipped, all: {n} / {d} = {n / max(d, 1):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
