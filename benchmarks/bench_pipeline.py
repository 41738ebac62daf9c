"""End-to-end speed of the product chain (video -> perception -> model -> Result), no Blender.

    .venv/bin/python benchmarks/bench_pipeline.py [VIDEO ...]

Default videos: the bundled sample and the 720p / 1080p clips that benchmarks/bench_perception.py
renders into /tmp/watch_bench (run it first to have them). Prints frames/s and peak memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

DEFAULTS = [
    os.path.join(ROOT, "samples", "sample.mp4"),
    "/tmp/watch_bench/bench_1280x720_120.mp4",
    "/tmp/watch_bench/bench_1920x1080_120.mp4",
]


def main() -> int:
    from watch_blender.core.import_options import ImportOptions
    from watch_blender.core.perception.video import probe_video
    from watch_blender.core.pipeline import run_pipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("videos", nargs="*", default=[v for v in DEFAULTS if os.path.isfile(v)])
    a = ap.parse_args()
    print(f"cores: {os.cpu_count()}")
    print("video | size | frames | seconds | frames/s | person found | peak RSS MB")
    for v in a.videos:
        info = probe_video(v)
        t = time.perf_counter()
        res = run_pipeline(v, ImportOptions())
        dt = time.perf_counter() - t
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(f"{os.path.basename(v)} | {info.width}x{info.height} | {res.num_frames} | {dt:.2f} | "
              f"{res.num_frames / dt:.1f} | {res.valid.mean():.2f} | {rss:.0f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
