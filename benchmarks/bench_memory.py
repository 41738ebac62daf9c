"""Peak memory of a long import: video -> Result (pipeline) -> Blender scene, for growing lengths.

    .venv/bin/python benchmarks/bench_memory.py [--frames 10000 100000] [--size 32] [--no-scene]
                                                [--model M.onnx] [--cache DIR]

For each length a synthetic video (``size`` x ``size`` mp4v, a grey level per frame) and a user
keypoint file (a walking body projected by a static camera, so the detector is not run 100k times)
are written to the cache folder. A fresh child process (only what the add-on imports: bpy, core,
watch_blender) then warms up on a 1,000-frame video (libraries, onnxruntime arenas, Blender's
pools) and measures the peak RSS (VmHWM, reset through /proc/self/clear_refs before the measured
import) above the RSS before it: of the pipeline to a Result, then of that plus building the
scene of that Result. Frames are never held, so the growth per frame is that of the output
itself: the Result's arrays and the intermediate per-frame arrays of the model stage and, for the
scene, Blender's keyframes (about 105 F-curves x one key per frame). Reported per frame in bytes
next to the size of a decoded frame, which a pipeline that kept frames would add per frame.

The model is the bundled one when present, else an untrained tiny export (needs torch; cached).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]
WARMUP_FRAMES = 1000


def write_inputs(folder: str, frames: int, size: int) -> tuple[str, str]:
    """(video, keypoints .npz) of ``frames`` frames; reused when already there."""
    import cv2
    import numpy as np

    os.makedirs(folder, exist_ok=True)
    video = os.path.join(folder, f"grey_{frames}_{size}.mp4")
    kp_path = os.path.join(folder, f"grey_{frames}_{size}_kp.npz")
    if os.path.isfile(video) and os.path.isfile(kp_path):
        return video, kp_path
    out = cv2.VideoWriter(video + ".tmp.mp4", cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (size, size))
    img = np.zeros((size, size, 3), np.uint8)
    for k in range(frames):
        img[:] = (k * 7) % 256
        out.write(img)
    out.release()
    os.replace(video + ".tmp.mp4", video)

    from training.render.bodies import walking_body
    from watch_blender.core.frames import intrinsics_matrix, project_points

    period = 120
    body = walking_body(period, position=(0.0, 1.0, 6.0), cycles=1)
    f = 0.95 * size
    kp = project_points(body.keypoints, np.tile(np.eye(3), (period, 1, 1)), np.zeros((period, 3)),
                        intrinsics_matrix(f, size, size))  # fmt: skip
    rows = kp[np.arange(frames) % period][:, :17, :2]
    np.savez(kp_path, keypoints=np.concatenate([rows, np.ones((frames, 17, 1))], -1).astype(np.float32))
    return video, kp_path


def model_path(cache: str, given: str | None) -> str | None:
    if given:
        return given
    from watch_blender.core.model.model_file import DEFAULT_MODEL

    if DEFAULT_MODEL.is_file():
        return None
    path = os.path.join(cache, "tiny.onnx")
    if not os.path.isfile(path):
        from model_helpers import tiny_net

        from training.export import export_onnx

        export_onnx(tiny_net(), path)
    return path


def _peak_mb() -> float:
    """The process's peak RSS (VmHWM) since the last :func:`_reset_peak` (or since it started)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reset_peak() -> None:
    """Reset VmHWM to the current RSS (Linux >= 4.0), so a peak belongs to one step only."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def _now_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def child(video: str, kp: str, warm_video: str, warm_kp: str, model: str | None, scene: bool) -> dict:
    """Runs in a fresh process: warm up, then the measured import. Returns MB figures."""
    import bpy

    from watch_blender.addon import api, scene_build
    from watch_blender.core.import_options import ImportOptions

    bpy.ops.wm.read_homefile(use_empty=True)
    out = {"imports_peak_mb": _peak_mb()}

    def opts(k):
        return ImportOptions(camera_motion="STATIC", keypoints_file=k, model_path=model, threads=1)

    res = api.analyse_video(warm_video, opts(warm_kp))
    if scene:
        built = scene_build.build_scene(res)
        bpy.data.batch_remove([built.collection, built.armature, built.camera])
        bpy.data.orphans_purge(do_recursive=True)
        del built
    del res
    out["warm_peak_mb"] = _peak_mb()
    _reset_peak()
    out["before_rss_mb"] = _now_mb()
    t = time.perf_counter()
    res = api.analyse_video(video, opts(kp))
    out["pipeline_s"] = time.perf_counter() - t
    out["pipeline_peak_mb"] = _peak_mb()
    out["result_frames"] = res.num_frames
    if scene:
        t = time.perf_counter()
        scene_build.build_scene(res)
        out["scene_s"] = time.perf_counter() - t
        out["scene_peak_mb"] = _peak_mb()
    out["end_rss_mb"] = _now_mb()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--no-scene", action="store_true", help="measure the pipeline only")
    ap.add_argument("--model", help="a WATCH .onnx (default: bundled, else a tiny untrained export)")
    ap.add_argument("--cache", default=os.path.join(ROOT, "cache", "bench_memory"))
    ap.add_argument("--json", help="also write the figures here")
    ap.add_argument("--child", nargs=5, metavar=("VIDEO", "KP", "WARM_VIDEO", "WARM_KP", "MODEL"),
                    help=argparse.SUPPRESS)  # fmt: skip
    a = ap.parse_args(argv)
    if a.child:
        video, kp, wv, wk, model = a.child
        print(
            "RESULT " + json.dumps(child(video, kp, wv, wk, model if model != "-" else None, not a.no_scene))
        )
        return 0

    model = model_path(a.cache, a.model)
    warm = write_inputs(a.cache, WARMUP_FRAMES, a.size)
    rows = []
    for n in a.frames:
        video, kp = write_inputs(a.cache, n, a.size)
        cmd = [sys.executable, os.path.abspath(__file__), "--size", str(a.size), "--child", video, kp, *warm,
               model or "-"] + (["--no-scene"] if a.no_scene else [])  # fmt: skip
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        line = next((x for x in p.stdout.splitlines() if x.startswith("RESULT ")), None)
        if p.returncode != 0 or line is None:
            print(p.stdout[-3000:], p.stderr[-3000:])
            return 1
        r = {"frames": n, **json.loads(line[7:])}
        r["pipeline_added_mb"] = r["pipeline_peak_mb"] - r["before_rss_mb"]
        if "scene_peak_mb" in r:
            r["scene_added_mb"] = r["scene_peak_mb"] - r["before_rss_mb"]
        rows.append(r)
        print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in r.items()}), flush=True)
    frame_bytes = a.size * a.size * 3
    if len(rows) >= 2:
        lo, hi = rows[0], rows[-1]
        dn = hi["frames"] - lo["frames"]
        per = {k: (hi[k] - lo[k]) * 2**20 / dn for k in ("pipeline_added_mb", "scene_added_mb") if k in hi}
        print(f"growth {lo['frames']} -> {hi['frames']} frames: "
              + ", ".join(f"{k.replace('_added_mb', '')} {v:.0f} B/frame" for k, v in per.items())
              + f" (a decoded {a.size}x{a.size} frame is {frame_bytes} B)")  # fmt: skip
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
