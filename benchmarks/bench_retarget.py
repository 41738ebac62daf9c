"""Seconds to retarget a long WATCH motion onto real rigs (watch_blender.addon.retarget).

    .venv/bin/python benchmarks/bench_retarget.py [--frames 10000] [--foot-lock] [--rigify-generated]

Source: the SMPL-X armature that scene_build makes from known motion (tests/known_motion.py).
Targets: Rigify's human metarig (FK path) and a CMU-named BVH rig imported by Blender's BVH importer
(Euler bones); --rigify-generated adds a generated Rigify rig (EVALUATED path; takes ~10 s to
generate, and the process then ends with os._exit because Blender hangs at exit after generation).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="watch_bench_"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--foot-lock", action="store_true")
    ap.add_argument("--rigify-generated", action="store_true")
    a = ap.parse_args()

    import bpy  # noqa: I001  (bpy first: it puts addon_utils on the path)
    import addon_utils
    from known_motion import known_result
    from test_blender_retarget import write_cmu_bvh

    from watch_blender.addon import retarget, scene_build

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    t = time.perf_counter()
    src = scene_build.build_scene(known_result(T=a.frames, seed=0)).armature
    print(f"source armature ({a.frames} frames, scene_build): {time.perf_counter() - t:.2f} s")
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    targets = {"rigify metarig": bpy.context.active_object}
    bpy.ops.object.mode_set(mode="OBJECT")
    with tempfile.TemporaryDirectory() as d:
        bpy.ops.import_anim.bvh(filepath=write_cmu_bvh(os.path.join(d, "cmu.bvh")))
    targets["CMU BVH"] = bpy.context.active_object
    if a.rigify_generated:
        targets["rigify metarig"].select_set(True)
        bpy.context.view_layer.objects.active = targets["rigify metarig"]
        bpy.ops.pose.rigify_generate()
        bpy.ops.object.mode_set(mode="OBJECT")
        targets["rigify generated"] = bpy.data.objects["rig"]
    for name, obj in targets.items():
        t = time.perf_counter()
        rep = retarget.retarget(src, obj, frame_start=1, frame_end=a.frames, foot_lock=a.foot_lock)
        dt = time.perf_counter() - t
        print(f"{name}: {dt:.2f} s for {a.frames} frames ({rep.map_name}, {rep.method}, "
              f"{len(rep.bone_map)} bones, foot lock {a.foot_lock})")  # fmt: skip
    sys.stdout.flush()
    if a.rigify_generated:
        os._exit(0)


if __name__ == "__main__":
    main()
