"""The network's own speed from pixels under input variants (issue 22: where the velocity bias comes from).

    python benchmarks/speed_inputs.py [--renders cache/valrender cache/valsplit] [--model M.onnx]

On rendered clips with the front end's cached observations (training.render.benchmark folders; the
validation sets: training-subject renders and the val split's), the network alone (no grounding, no
fusion; benchmarks/speed_bias.network_only) runs on the observations as they are and with one input
changed at a time. Printed per folder: the speed ratio (predicted / true horizontal pelvis travel
over 1 s windows, benchmarks/speed_bias.windows) over all clips, the moving-camera and the static ones.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import speed_bias as sb  # noqa: E402

from evaluation import rendered  # noqa: E402
from watch_blender.core.model.conditions import observations_to_conditions  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.result import load_result  # noqa: E402


def _conf_one(obs: dict, truth) -> dict:  # noqa: ANN001
    kp = obs["kp2d"].copy()
    kp[..., 2] = np.where(kp[..., 2] > 0, 1.0, 0.0)
    return {**obs, "kp2d": kp}


def _true_2d_with_lm3d(obs: dict, truth) -> dict:  # noqa: ANN001
    return {**rendered.with_truth_keypoints(obs, truth), "lm3d": obs["lm3d"], "lm3d_valid": obs["lm3d_valid"]}


# name -> (observations transform, whether the network gets the detector's 3D landmarks)
VARIANTS = {
    "front end (the add-on: no 3D landmarks)": (lambda o, t: o, False),
    "front end with its 3D landmarks": (lambda o, t: o, True),
    "the true focal length": (lambda o, t: {**o, "focal_px": np.float64(t.focal_px)}, False),
    "confidences 1": (_conf_one, False),
    "the truth's boxes": (lambda o, t: {**o, "box": rendered.with_truth_keypoints(o, t)["box"]}, False),
    "true 2D keypoints": (rendered.with_truth_keypoints, False),
    "true 2D keypoints + the front end's 3D landmarks": (_true_2d_with_lm3d, True),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", nargs="+", default=["cache/valrender", "cache/valsplit"])
    ap.add_argument("--model", default=None)
    args = ap.parse_args(argv)
    runner = WatchRunner(args.model) if args.model else WatchRunner()
    print("| renders | variant | all | moving | static | windows |")
    print("|---|---|---|---|---|---|")
    for root in args.renders:
        found = {k: [] for k in VARIANTS}
        for clip in rendered.load_index(root):
            truth = load_result(os.path.join(root, clip["truth"]))
            obs, _ = rendered.observe_clip(root, clip)
            if obs is None:
                continue
            tp = np.asarray(truth.pelvis_w, float)
            vt = sb.true_velocity(tp, np.asarray(truth.R_hw, float))
            for name, (change, lm3d) in VARIANTS.items():
                cond, valid, _ = observations_to_conditions(change(obs, truth), use_lm3d=lm3d)
                pel, v, valid = sb.network_only(cond, valid, runner)
                ws = sb.windows(pel, tp, v, vt, valid & np.asarray(truth.valid, bool))
                found[name] += [{**w, "protocol": clip["protocol"]} for w in ws]
        for name, ws in found.items():
            moving = [w for w in ws if w["protocol"] != "static"]
            static = [w for w in ws if w["protocol"] == "static"]
            r = [sb.summary(x).get("ratio", float("nan")) for x in (ws, moving, static)]
            print(
                f"| {os.path.basename(root)} | {name} | {r[0]:.2f} | {r[1]:.2f} | {r[2]:.2f} | {len(ws)} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
