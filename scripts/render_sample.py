"""Render the bundled sample video and its ground truth: samples/sample.mp4 + samples/sample_truth.npz.

    .venv/bin/python scripts/render_sample.py [--cache cache/motion] [--clip 29_01] [--seconds 8]

A training-subject CMU walk (29_01 "walk": out, turn round, back; never a held-out subject) on the
CC0 default body, 640x360 at 30 fps, filmed by a camera that walks beside the person and pans after
them, over a textured ground in front of textured walls so camera tracking has texture.
Deterministic for a given cache.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from scipy.ndimage import gaussian_filter1d

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from training.mocap import load_motion_cache  # noqa: E402
from training.render.benchmark import shot_quality  # noqa: E402
from training.render.clip_render import Look, RenderSettings, render_clip, truth_path  # noqa: E402
from training.render.clip_truth import ClipMotion, motion_from_clip  # noqa: E402
from training.simulation.cameras import CameraTrack, Intrinsics, look_at  # noqa: E402
from watch_blender.core.errors import InputFormatError  # noqa: E402
from watch_blender.core.frames import fov_to_focal  # noqa: E402
from watch_blender.core.geometry import rot_x  # noqa: E402

WIDTH, HEIGHT, FPS = 640, 360, 30
LOOK = Look(
    skin=(0.89, 0.69, 0.56), hair=(0.22, 0.13, 0.07), shirt=(0.78, 0.25, 0.18), trousers=(0.16, 0.22, 0.38),
    shoes=(0.9, 0.9, 0.9), long_sleeves=False, texture_seed=7, texture_saturation=0.55, texture_brightness=1.15,
    tile_m=3.0, studio_light="Default", light_rotation=0.8, exposure=0.6,
)  # fmt: skip


def sample_camera(motion: ClipMotion, distance: float = 4.2, height: float = 1.45, pitch_deg: float = -4.0):
    """A camera that walks beside the person: it keeps ``distance`` metres to the side of the
    person's heavily smoothed path (across the main direction of walking, so it trucks along
    as the person walks out and back) and pans after the lightly smoothed pelvis.
    -> (CameraTrack, Intrinsics)."""
    pel = motion.pelvis_w
    xz = pel[:, [0, 2]] - pel[:, [0, 2]].mean(axis=0)
    main = np.linalg.svd(xz, full_matrices=False)[2][0]  # the main direction of walking
    side = np.array([-main[1], 0.0, main[0]])
    c = gaussian_filter1d(pel, 45.0, axis=0, mode="nearest") + distance * side
    c[:, 1] = -height
    aim = gaussian_filter1d(pel, 8.0, axis=0, mode="nearest")
    R = look_at(c, aim) @ rot_x(np.deg2rad(pitch_deg))
    intr = Intrinsics(fov_to_focal(np.deg2rad(60.0), WIDTH), WIDTH, HEIGHT)
    return CameraTrack("following", R, c), intr


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="cache/motion")
    ap.add_argument("--clip", default="29_01")
    ap.add_argument("--start", type=int, default=30, help="first frame (30 Hz)")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--out", default="samples/sample.mp4")
    ap.add_argument("--antialias", default="8")
    args = ap.parse_args(argv)
    clips = {c.meta["name"]: c for c in load_motion_cache(args.cache, "train")}
    if args.clip not in clips:
        raise InputFormatError(f"clip {args.clip} is not in the train split of {args.cache}")
    motion = motion_from_clip(clips[args.clip], args.start, int(round(args.seconds * FPS)))
    track, intr = sample_camera(motion)
    q = shot_quality(motion, track, intr)
    print(f"camera: focal {intr.focal_px:.1f} px, person seen {q['seen']:.2f}, whole {q['whole']:.2f}, "
          f"height {q['height']:.2f} of the picture")  # fmt: skip
    t0 = time.perf_counter()
    truth, stats = render_clip(
        motion, track.R, track.c, intr.focal_px, (WIDTH, HEIGHT), args.out, fps=FPS, look=LOOK,
        settings=RenderSettings(antialias=args.antialias),
    )  # fmt: skip
    print(
        f"{args.out}: {stats.frames} frames in {time.perf_counter() - t0:.1f} s "
        f"({stats.fps:.2f} frames/s rendering), {stats.video_bytes / 1e6:.2f} MB; "
        f"truth {truth_path(args.out)} ({os.path.getsize(truth_path(args.out)) / 1e3:.0f} kB), "
        f"valid {truth.valid.mean():.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
