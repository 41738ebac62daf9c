"""The focal length from the person (core.perception.focal_from_person) on rendered clips with
truth: per clip the image-size guess, what the frame pairs measured (the cached front end's
focal_px), what the person says, its interval, and the true focal length.

    .venv/bin/python benchmarks/focal_from_person.py [--folder cache/valrender] [--all]
        [--set NAME=VALUE ...]

Reads the cached front-end observations (``<folder>/observations/<clip>.npz``) and the truth
(``<clip>_truth.npz``); no video is decoded. The estimator runs where the frame pairs had no
answer (the cached focal length is still the guess); ``--all`` runs it on every clip, the
rotating ones too, as a check of the method where the frame pairs know the answer. ``--set``
overrides one of the module's constants (e.g. ``--set _ROBUST=0.02``) to compare settings.
Choose settings on training-subject renders (cache/valrender) only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from watch_blender.core.perception import focal_from_person as fp  # noqa: E402
from watch_blender.core.perception.intrinsics import default_focal_px  # noqa: E402
from watch_blender.core.result import load_result  # noqa: E402


def clip_row(folder: str, name: str, run_all: bool) -> dict | None:
    """One clip's figures, or None where the front end found nobody (no cached observations)."""
    path = os.path.join(folder, "observations", name + ".npz")
    if not os.path.isfile(path):
        return None
    with np.load(path) as z:
        obs = {k: z[k] for k in z.files}
    truth = float(load_result(os.path.join(folder, name + "_truth.npz")).focal_px)
    W, H = (int(v) for v in obs["image_size"])
    guess = default_focal_px(W, H)
    pairs = float(obs["focal_px"])
    measured = abs(pairs / guess - 1.0) > 1e-9  # the frame pairs replaced the guess
    row = {"clip": name, "guess": guess, "pairs": pairs if measured else None, "truth": truth}
    if measured and not run_all:
        return row
    # the rotation as the front end measured it, solved with the guess (what the estimator sees)
    est = fp.focal_from_person(
        obs["kp2d"], obs["person_valid"], (W, H), guess, float(obs["fps"]), obs["cam_dR"]
    )
    row.update(person=est.focal_px, lo=est.interval[0], hi=est.interval[1], spread=est.spread,
               frames=est.frames, pitch=est.pitch_deg, eta=est.eta, reason=est.reason)  # fmt: skip
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--folder", default="cache/valrender")
    ap.add_argument("--all", action="store_true", help="also the clips whose frame pairs measured f")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args(argv)
    for item in args.set:
        key, value = item.split("=", 1)
        setattr(fp, key, type(getattr(fp, key))(json.loads(value)))
    with open(os.path.join(args.folder, "index.json")) as fh:
        clips = [c["name"] for c in json.load(fh)["clips"]]
    rows = [r for r in (clip_row(args.folder, n, args.all) for n in clips) if r is not None]
    print(
        "| clip | guess / true | frame pairs / true | person / true | interval / true | spread | frames | pitch deg | kept because |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        t = r["truth"]
        pairs = f"{r['pairs'] / t:.2f}" if r["pairs"] else "-"
        if "person" not in r:
            print(f"| {r['clip']} | {r['guess'] / t:.2f} | {pairs} | | | | | | |")
            continue
        person = f"**{r['person'] / t:.2f}**" if r["person"] else "-"
        lo, hi = r["lo"] / t, r["hi"] / t
        interval = f"{lo:.2f}-{hi:.2f}" if np.isfinite(hi) else "-"
        spread = f"{r['spread']:.2f}" if np.isfinite(r["spread"]) else "-"
        print(f"| {r['clip']} | {r['guess'] / t:.2f} | {pairs} | {person} | {interval} | {spread} | "
              f"{r['frames']} | {r['pitch']:.1f} | {r['reason']} |")  # fmt: skip
    # the focal length the add-on would use: the pairs', else the person's, else the guess
    used = [r["pairs"] or r.get("person") or r["guess"] for r in rows]
    before = [r["pairs"] or r["guess"] for r in rows]
    err = lambda fs: np.abs(np.log(np.array(fs) / np.array([r["truth"] for r in rows])))  # noqa: E731
    print(
        f"\nmedian |log(f / true)| over {len(rows)} clips: {np.median(err(before)):.3f} before, "
        f"{np.median(err(used)):.3f} with the person; mean {np.mean(err(before)):.3f} -> {np.mean(err(used)):.3f}"
    )


if __name__ == "__main__":
    main()
