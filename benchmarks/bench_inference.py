"""ONNX inference speed of the WATCH model on this CPU (target: > 2,000 frames/s).

    .venv/bin/python benchmarks/bench_inference.py [--model M.onnx] [--frames 20000] [--threads 2]

Without --model it uses the bundled watch_blender/core/assets/watch_small.onnx, or, when there is none, exports
an untrained network of the cpu_small architecture to a temporary folder (speed does not depend on
the weights). Prints frames/s of the windowed network run, of the decoder, and of both.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from watch_blender.core.model.decoder import decode  # noqa: E402
from watch_blender.core.model.model_file import DEFAULT_MODEL  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner  # noqa: E402
from watch_blender.core.model.output_layout import CONDITION_NAMES  # noqa: E402
from watch_blender.core.model.trajectory_fusion import fuse_trajectories  # noqa: E402
from watch_blender.core.window_spec import CONDITIONS  # noqa: E402


def _model(path: str | None) -> tuple[Path, str]:
    if path:
        return Path(path), "given"
    if DEFAULT_MODEL.is_file():
        return DEFAULT_MODEL, "bundled"
    import torch

    from training.export import export_onnx
    from training.network import NetConfig, WatchNet
    from training.train import load_config

    cfg = load_config(Path(__file__).resolve().parent.parent / "training/configs/cpu_small.toml")
    torch.manual_seed(0)
    out = Path(tempfile.mkdtemp(prefix="watch_bench_")) / "untrained.onnx"
    return export_onnx(WatchNet(NetConfig(**cfg["model"])), out), "untrained cpu_small architecture"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model")
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--threads", type=int, default=0, help="onnxruntime intra-op threads (0 = all cores)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    path, kind = _model(args.model)
    runner = WatchRunner(path, threads=args.threads)
    T = args.frames
    rng = np.random.default_rng(0)
    cond = {
        n: (np.cumsum(rng.normal(0, 0.05, (T,) + CONDITIONS[n][0]), 0)).astype(np.float32)
        for n in CONDITION_NAMES
    }
    cond["cam_angvel"] = np.tile(np.float32([1, 0, 0, 0, 1, 0]), (T, 1))
    valid = np.ones(T, bool)
    runner(cond, valid)  # warm-up
    net_t, dec_t, fuse_t = [], [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        raw = runner(cond, valid)
        t1 = time.perf_counter()
        dec = decode(raw, cond["cam_angvel"], cond["bbox"], valid)
        t2 = time.perf_counter()
        fuse_trajectories(
            dec.pelvis_w, dec.cam_t, dec.R_cam, dec.transl_c, valid, dec.contact, cond["cam_vel"]
        )
        t3 = time.perf_counter()
        net_t.append(t1 - t0)
        dec_t.append(t2 - t1)
        fuse_t.append(t3 - t2)
    n, d, f = min(net_t), min(dec_t), min(fuse_t)
    size = path.stat().st_size / 1e6
    print(f"model: {path} ({kind}, {size:.1f} MB), threads={args.threads or 'all'}, frames={T}")
    print(f"network (windows 120/30, onnxruntime CPU): {T / n:10.0f} frames/s")
    print(f"decoder (numpy):                           {T / d:10.0f} frames/s")
    print(f"network + decoder:                         {T / (n + d):10.0f} frames/s")
    print(f"camera fusion (core.model.trajectory_fusion): {T / f:7.0f} frames/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
