"""The real-video pictures of docs/BENCHMARK.md ("Real video, no ground truth"): each clip's world
motion without the grounding (the earlier camera fusion and pelvis lock) and with it (the
add-on's defaults), from above (the pelvis path and the planted feet) and from the side (the
lowest sole point's height over time, the floor at 0).

    .venv/bin/python scripts/plausibility_images.py [--videos ../shared/data/realvideo] [--out docs/images]

Needs the front end's cached observations (evaluation.plausibility --videos makes them).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

CLIPS = ("aai_walk_toward_outdoor", "davis_lucia_walk_across", "glamr_pexels_walk_follow", "runner")


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evaluation import plausibility
    from training.observation_cache import cached_observations
    from watch_blender.core.default_body import default_rest_joints
    from watch_blender.core.model.onnx_runner import WatchRunner

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", default="../shared/data/realvideo")
    ap.add_argument("--cache", default="cache/realvideo")
    ap.add_argument("--out", default="docs/images")
    args = ap.parse_args(argv)
    runner = WatchRunner(threads=1)
    rest = default_rest_joints()
    rows = {"before (fusion + pelvis lock)": {"ground": False}, "after (grounded)": {}}
    top, axs = plt.subplots(2, len(CLIPS), figsize=(4 * len(CLIPS), 7.5))
    side, axf = plt.subplots(len(CLIPS), 1, figsize=(9, 2.2 * len(CLIPS)), sharex=False)
    for i, name in enumerate(CLIPS):
        obs, _ = cached_observations(
            os.path.join(args.videos, name + ".mp4"), os.path.join(args.cache, name + ".npz")
        )
        if obs is None:
            continue
        for j, (label, extra) in enumerate(rows.items()):
            row = {**plausibility.ROWS["WATCH defaults"], **extra}
            res = plausibility.result_from_observations(obs, runner, row, name)
            _, soles = plausibility.body_points(res, rest)
            low = np.argmax(soles[..., 1], axis=1)
            h = -soles[np.arange(len(low)), low, 1]
            stance, _ = plausibility.stance_frames(h, res.valid, res.fps)
            feet = soles[np.arange(len(low)), low][stance]
            ax = axs[j, i]
            ax.plot(res.pelvis_w[:, 0], res.pelvis_w[:, 2], "-", color="C0", lw=1.5, label="pelvis")
            ax.plot(feet[:, 0], feet[:, 2], ".", color="C3", ms=3, label="planted foot (lowest sole)")
            ax.plot(res.cam_t[:, 0], res.cam_t[:, 2], "-", color="0.5", lw=1, label="camera")
            ax.plot(res.cam_t[:1, 0], res.cam_t[:1, 2], "^", color="0.3")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{name}\n{label}", fontsize=8)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("z (m), W forward", fontsize=7)
            ax.tick_params(labelsize=6)
            t = np.arange(len(h)) / res.fps
            base = 0.0 if j else float(np.median(h[stance])) if stance.any() else 0.0
            axf[i].plot(t, h - base, color="C1" if j == 0 else "C2", lw=1,
                        label=f"{label}{'' if j else ' (shifted to its median)'}")  # fmt: skip
        axf[i].axhline(0.0, color="k", lw=0.5)
        axf[i].set_title(f"{name}: height of the lowest sole point (m)", fontsize=8)
        axf[i].tick_params(labelsize=6)
        axf[i].legend(fontsize=6, loc="upper right")
    axs[0, 0].legend(fontsize=6, loc="best")
    axf[-1].set_xlabel("s")
    os.makedirs(args.out, exist_ok=True)
    top.tight_layout()
    side.tight_layout()
    top.savefig(os.path.join(args.out, "real_paths.png"), dpi=90)
    side.savefig(os.path.join(args.out, "real_feet.png"), dpi=90)
    print(f"wrote {args.out}/real_paths.png and real_feet.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
