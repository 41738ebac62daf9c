"""Seconds to build the Blender scene of a long Result (armature + camera keys, properties).

    .venv/bin/python benchmarks/bench_scene.py [--frames 10000] [--mesh NONE|DEFAULT] [--save out.blend]

Prints one line per step; a Result from known motion (tests/known_motion.py), no video.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--mesh", default="NONE", choices=("NONE", "DEFAULT"))
    ap.add_argument("--save", help="also save the .blend here and time it")
    a = ap.parse_args()

    import bpy
    from known_motion import known_result

    from watch_blender.addon import api, scene_build

    t = time.perf_counter()
    res = known_result(T=a.frames, seed=0)
    print(f"result ({a.frames} frames, from known motion): {time.perf_counter() - t:.2f} s")
    bpy.ops.wm.read_homefile(use_empty=True)
    steps = {}
    t0 = time.perf_counter()

    def progress(stage, fraction):
        steps[round(fraction, 2)] = time.perf_counter() - t0

    t = time.perf_counter()
    built = scene_build.build_scene(res, mesh=a.mesh, progress_fn=progress)
    total = time.perf_counter() - t
    print(
        f"build_scene (mesh {a.mesh}): {total:.2f} s  [armature {steps[0.2]:.2f}, bone keys "
        f"{steps[0.6] - steps[0.2]:.2f}, camera {steps[0.7] - steps[0.6]:.2f}, rest {total - steps[0.7]:.2f}]"
    )
    keys = sum(len(fc.keyframe_points) for fc in _fcurves(built.armature) + _fcurves(built.camera))
    print(f"keyframes written: {keys:,}")
    t = time.perf_counter()
    bpy.context.scene.frame_set(a.frames // 2)
    print(f"one frame_set: {time.perf_counter() - t:.3f} s")
    if a.save:
        t = time.perf_counter()
        api.save_blend(a.save)
        print(f"save .blend: {time.perf_counter() - t:.2f} s ({os.path.getsize(a.save) / 1e6:.1f} MB)")


def _fcurves(obj):
    act = obj.animation_data.action
    if hasattr(act, "layers") and len(act.layers):
        return list(act.layers[0].strips[0].channelbag(obj.animation_data.action_slot).fcurves)
    return list(act.fcurves)


if __name__ == "__main__":
    main()
