"""Throughput and statistics of the training-window simulation on one core.

    .venv/bin/python benchmarks/bench_simulation.py [--windows 500] [--length 120] [--workers 0]

Prints windows per second of ``sample_window`` (single process, BLAS pinned to one thread) and
what the windows look like (camera kinds, frames in view, box sizes, cue availability), on
synthetic clips (no data files needed). ``--workers N`` also times a torch DataLoader with N
worker processes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.simulation import CAMERA_KIND_NAMES, ClipPool, SimConfig, sample_window  # noqa: E402
from training.synthetic import synthetic_clips  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=500)
    ap.add_argument("--length", type=int, default=120)
    ap.add_argument("--clips", type=int, default=24)
    ap.add_argument("--workers", type=int, default=0)
    args = ap.parse_args()

    pool = ClipPool(synthetic_clips(np.random.default_rng(0), args.clips, 240))
    cfg = SimConfig(extra_info=True)
    rng = np.random.default_rng(1)
    for _ in range(20):  # warm caches (clip quaternions) and imports
        sample_window(pool, rng, args.length, cfg)
    t0, c0 = time.perf_counter(), time.process_time()
    ws = [sample_window(pool, rng, args.length, cfg) for _ in range(args.windows)]
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    # CPU time is the fair figure on a shared machine: wall time also counts other processes
    print(f"sample_window, {args.length} frames, 1 process: {args.windows / cpu:.0f} windows per CPU-second "
          f"({1e3 * cpu / args.windows:.2f} ms CPU each); {args.windows / dt:.0f} windows/s wall")  # fmt: skip

    kinds = np.array([int(w["camera_kind"]) for w in ws])
    print(f"{'camera':10s} {'share':>6s} {'in view':>8s} {'box/short side':>15s} {'VO flag':>8s}")
    for k, name in enumerate(CAMERA_KIND_NAMES):
        sel = [w for w, kk in zip(ws, kinds) if kk == k]
        if not sel:
            continue
        valid = np.mean([w["valid"].mean() for w in sel])
        rel = [w["box"][w["valid"], 2] / w["image_size"].min() for w in sel if w["valid"].any()]
        box = np.median(np.concatenate(rel)) if rel else float("nan")
        vo = np.mean([w["cam_vel"][:, 3].mean() for w in sel])
        print(f"{name:10s} {len(sel) / len(ws):6.2f} {valid:8.2f} {box:15.2f} {vo:8.2f}")
    conf = np.concatenate([w["kp2d"][w["valid"]][..., 2].ravel() for w in ws])
    print(f"keypoints with conf 0 in view: {np.mean(conf == 0):.3f}; windows with lm3d: "
          f"{np.mean([w['lm3d'][:, -1].any() for w in ws]):.2f}; shaken: {np.mean([bool(w['shaken']) for w in ws]):.2f}; "
          f"mirrored: {np.mean([bool(w['mirrored']) for w in ws]):.2f}")  # fmt: skip
    contact = np.concatenate([w["contact"][w["contact_mask"]] for w in ws])
    print("static-contact rate per joint (l_ankle l_foot r_ankle r_foot l_wrist r_wrist):",
          " ".join(f"{x:.2f}" for x in contact.mean(0)))  # fmt: skip

    if args.workers:
        import torch

        from training.simulation.torch_dataset import SimulatedWindows, collate_to_tensors

        ds = SimulatedWindows(pool, args.length, SimConfig(), seed=0)
        loader = torch.utils.data.DataLoader(ds, batch_size=32, num_workers=args.workers,
                                             collate_fn=collate_to_tensors)  # fmt: skip
        it = iter(loader)
        next(it)
        t0 = time.perf_counter()
        n = 0
        for _ in range(max(args.windows // 32, 4)):
            n += next(it)["valid"].shape[0]
        dt = time.perf_counter() - t0
        print(f"DataLoader with {args.workers} workers: {n / dt:.0f} windows/s")


if __name__ == "__main__":
    main()
