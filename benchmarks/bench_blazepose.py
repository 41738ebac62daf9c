"""Speed (and agreement) of BlazePose on onnxruntime vs mp.solutions.pose, video mode.

Renders a short clip of the CC0 body with bpy (Workbench) at 640x360 and 1280x720, then runs
both pipelines over it (looped ``--repeat`` times) pinned to 1 and to 2 CPU cores. Our side uses
as many onnxruntime threads as cores; mediapipe's thread use is its own (XNNPACK at its default,
calculators on its executor), so pinning is what makes the two comparable. Prints a Markdown
table: frames/s, and the landmark distance between the two outputs (median / max, pixels).

    python -m benchmarks.bench_blazepose [--frames 20] [--repeat 3] [--models DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def render_frames(width: int, height: int, n: int) -> np.ndarray:
    """(n, height, width, 3) RGB frames of the default body walking towards a panning camera."""
    from training.render.bodies import walking_body
    from training.render.camera_paths import smooth_path
    from training.render.room import BodySpec, RoomSpec, render_room_frames

    body = walking_body(n, position=(0.3, 1.5, 4.0), swing_rad=0.5)
    R, c = smooth_path(n, pan_deg_s=6, start_deg=(0, -8, 0), shake_deg=0.3, seed=1)
    focal = 520.0 * width / 640
    frames = render_room_frames(
        R,
        c,
        focal,
        width,
        height,
        30.0,
        RoomSpec(texture_px=256),
        BodySpec(body.vertices, body.faces, body.strip_v),
        antialias="OFF",  # 4x faster to render; the detector does not care
    )
    return np.array([cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames])


def _timed(process, frames: np.ndarray, repeat: int) -> tuple[float, list]:
    """Frames/s over the clip played repeat times in a row (no reset: the walk loops smoothly)."""
    for f in frames[:3]:
        process(f)  # warm-up: sessions, thread pools, first detection
    t0 = time.perf_counter()
    for _ in range(repeat):
        outs = [process(f) for f in frames]
    return repeat * len(frames) / (time.perf_counter() - t0), outs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--models", default=None, help="folder with the .onnx files (default: assets, else convert)"
    )
    args = ap.parse_args(argv)

    import mediapipe as mp

    from watch_blender.core.perception.blazepose_onnx import MODEL_DIR, BlazePoseOnnx

    model_dir = Path(args.models) if args.models else MODEL_DIR
    if not (model_dir / "pose_detection.onnx").is_file():
        from scripts.convert_blazepose import convert_all

        model_dir = Path(tempfile.mkdtemp(prefix="blazepose_onnx_"))
        convert_all(model_dir)
    cores = sorted(os.sched_getaffinity(0))
    rows = []
    for w, h in ((640, 360), (1280, 720)):
        frames = render_frames(w, h, args.frames)
        for n_threads in (1, 2):
            if n_threads > len(cores):
                continue
            os.sched_setaffinity(0, cores[:n_threads])  # threads created from here on inherit it
            ours = BlazePoseOnnx(model_dir, num_threads=n_threads)
            fps_ours, res_ours = _timed(ours.process, frames, args.repeat)
            with mp.solutions.pose.Pose(model_complexity=1) as pose:
                fps_mp, res_mp = _timed(pose.process, frames, args.repeat)
            d = [
                np.linalg.norm(
                    o.landmarks[:, :2] - [[p.x * w, p.y * h] for p in r.pose_landmarks.landmark], axis=1
                )
                for o, r in zip(res_ours, res_mp)
                if o is not None and r.pose_landmarks is not None
            ]
            d = np.concatenate(d) if d else np.array([np.nan])
            rows.append((f"{w}x{h}", n_threads, fps_ours, fps_mp, float(np.median(d)), float(d.max())))
            os.sched_setaffinity(0, cores)
    print("| frame | cores | onnxruntime fps | mediapipe fps | landmark diff median / max (px) |")
    print("|---|---|---|---|---|")
    for size, n, fo, fm, med, mx in rows:
        print(f"| {size} | {n} | {fo:.1f} | {fm:.1f} | {med:.3f} / {mx:.3f} |")


if __name__ == "__main__":
    main()
