"""Perception front end benchmark: frames per second of each stage and of the whole front end,
and peak memory, on rendered 720p and 1080p clips (a walking person in a textured room, a
handheld panning camera). Prints a table; not a test.

    .venv/bin/python benchmarks/bench_perception.py [--frames 120] [--out /tmp/watch_bench]

Clips are rendered once with bpy (Workbench) in a subprocess and cached in --out.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

RENDER = """
import sys, numpy as np
sys.path.insert(0, {root!r})
from training.render.bodies import walking_body
from training.render.camera_paths import smooth_path
from training.render.room import BodySpec, render_room_clip
T, w, h = {T}, {w}, {h}
f = 0.866 * w
body = walking_body(T, position=(0.3, 1.5, 4.0), cycles=T / 30.0)
R, c = smooth_path(T, pan_deg_s=8, start_deg=(0, -8, 0), shake_deg=0.5, shake_m=0.005)
clip = render_room_clip({path!r}, R, c, f, w, h, body=BodySpec(body.vertices, body.faces, body.strip_v))
clip.save_ground_truth({path!r} + ".gt.npz")
"""


def _clip(out: str, w: int, h: int, T: int) -> str:
    path = os.path.join(out, f"bench_{w}x{h}_{T}.mp4")
    if not os.path.exists(path + ".gt.npz"):
        print(f"rendering {path} ...", flush=True)
        code = RENDER.format(root=ROOT, T=T, w=w, h=h, path=path)
        subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL)
    return path


def _fps(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("inf")


def bench(path: str) -> dict:
    from watch_blender.core.geometry import rotation_angle
    from watch_blender.core.perception.blazepose_onnx import BlazePoseOnnxDetector
    from watch_blender.core.perception.camera_motion import FeatureTracker, PairSolver
    from watch_blender.core.perception.frontend import run_frontend
    from watch_blender.core.perception.video import iter_frames, probe_video

    info = probe_video(path)
    gt = np.load(path + ".gt.npz")
    f = float(gt["focal_px"])
    row = {"clip": f"{info.width}x{info.height}", "frames": info.frame_count}

    t = time.perf_counter()
    frames = [fr for _, fr in iter_frames(path)]  # benchmark only: keep frames to time stages alone
    row["decode"] = _fps(len(frames), time.perf_counter() - t)

    det = BlazePoseOnnxDetector()
    det(frames[0])  # model load, not per-frame cost
    t = time.perf_counter()
    for fr in frames:
        det(fr)
    row["keypoints"] = _fps(len(frames), time.perf_counter() - t)
    det.close()

    tr = FeatureTracker(info.width, info.height)
    t = time.perf_counter()
    pairs = [p for p in (tr.push(fr) for fr in frames) if p is not None]
    row["tracking"] = _fps(len(frames), time.perf_counter() - t)
    t = time.perf_counter()
    solver = PairSolver(f, info.width, info.height, tr.scale, focal_known=True)
    for p in pairs:
        solver.add(p, None, None)
    solver.finish(len(frames))
    row["solve"] = _fps(len(frames), time.perf_counter() - t)
    del frames

    t = time.perf_counter()
    obs = run_frontend(path, focal_px=f)
    row["frontend"] = _fps(len(obs), time.perf_counter() - t)
    R = gt["R_cam"]
    dR = np.einsum("tji,tjk->tik", R[:-1], R[1:])
    err = np.rad2deg(rotation_angle(np.einsum("tji,tjk->tik", obs.camera.dR[:-1], dR)))
    row["rot_err_med_deg"] = float(np.median(err))
    row["person_frames"] = f"{int(obs.person_valid.sum())}/{len(obs)}"
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--out", default="/tmp/watch_bench")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    paths = [_clip(args.out, w, h, args.frames) for w, h in ((1280, 720), (1920, 1080))]
    rows = []
    for p in paths:
        rows.append(bench(p))
        rows[-1]["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    cols = ["clip", "frames", "decode", "keypoints", "tracking", "solve", "frontend", "rot_err_med_deg",
            "person_frames", "peak_rss_mb"]  # fmt: skip
    print(f"\ncores: {os.cpu_count()}  (stage columns: frames per second; stages timed alone)")
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join(f"{r[c]:.1f}" if isinstance(r[c], float) and c != "rot_err_med_deg" else
                         (f"{r[c]:.4f}" if c == "rot_err_med_deg" else str(r[c])) for c in cols))  # fmt: skip
    print("peak_rss_mb is the process high-water mark after that clip (it includes the decoded frames "
          "held for the per-stage timings; run_frontend itself streams).")  # fmt: skip


if __name__ == "__main__":
    main()
