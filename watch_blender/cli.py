"""The 'watch' command line: ``blender -b --command watch ...`` or ``python -m watch_blender.cli ...``.

    watch import clip.mp4 --out scene.blend [--frames A:B] [--fov 60 | --focal PX] [--camera static]
                          [--mesh default] [--render preview.png] [--result r.npz] [--save-result r.npz]
                          [--export-bvh m.bvh] [--export-fbx m.fbx] [--keypoints kp.json] [--threads N]
    watch import clip.mp4 --out r.npz                 # the Result only, no scene
    watch import videos/ --out out/ [--output npz]    # batch: one .blend (or .npz) per video
    watch import-result r.npz --out scene.blend [--video clip.mp4] [--render preview.png] [--export-bvh m.bvh]

Progress goes to stdout as ``[watch] stage 42%`` lines; errors to stderr as ``[watch] error: ...``
with exit status 1 (2 for a bad command line).
"""

from __future__ import annotations

import argparse
import os
import sys

from . import api
from ._core import errors, import_options
from ._core import result as result_io
from .job_runner import ProgressPrinter

CAMERA_CHOICES = {"estimate": "ESTIMATE", "static": "STATIC", "gyro": "GYRO"}
MESH_CHOICES = {"none": "NONE", "default": "DEFAULT", "smplx": "SMPLX"}


class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # never sys.exit inside Blender
        raise _ArgumentError(f"{self.prog}: {message}")


def parse_frames(text: str) -> tuple[int, int | None]:
    """'A:B' (0-based video frames, end exclusive; either side may be empty) -> (start, end or None)."""
    try:
        a, b = text.split(":")
        start = int(a) if a.strip() else 0
        end = int(b) if b.strip() else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"--frames wants A:B (e.g. 0:300 or 120:), got '{text}'") from None
    if start < 0 or (end is not None and end <= start):
        raise argparse.ArgumentTypeError(f"--frames {text}: need 0 <= A < B")
    return start, end


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mesh", choices=sorted(MESH_CHOICES), default="none", help="body mesh (default: none)")
    p.add_argument("--smplx-model", metavar="NPZ", help="SMPL-X model file for --mesh smplx")
    p.add_argument("--collection", metavar="NAME", help="put the import's collection inside this collection")
    p.add_argument("--render", nargs="?", const="auto", metavar="PNG",
                   help="render a low-resolution Workbench preview (default name: beside --out)")  # fmt: skip
    p.add_argument(
        "--into-current",
        action="store_true",
        help="add the import to the file Blender has open (default: a .blend --out starts from an empty scene)",
    )
    p.add_argument("--export-bvh", metavar="BVH", help="also write the armature's motion as BVH")
    p.add_argument(
        "--export-fbx", metavar="FBX", help="also write the armature (and mesh) with its motion as FBX"
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="watch", description="WATCH: video of a person -> SMPL-X armature + camera in Blender")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    imp = sub.add_parser("import", help="analyse a video (or a folder of videos) and build the scene")
    imp.add_argument("input", help="a video file, or a folder of videos (batch)")
    imp.add_argument("--out", required=True, help=".blend (scene) or .npz (Result only); a folder for batch")
    imp.add_argument("--frames", type=parse_frames, metavar="A:B", help="video frames A..B-1 (0-based)")
    foc = imp.add_mutually_exclusive_group()
    foc.add_argument("--fov", type=float, metavar="DEG", help="horizontal field of view in degrees")
    foc.add_argument("--focal", type=float, metavar="PX", help="focal length in pixels")
    imp.add_argument(
        "--camera", choices=sorted(CAMERA_CHOICES), default="estimate", help="camera motion source"
    )
    imp.add_argument("--gyro", metavar="CSV", help="gyro CSV for --camera gyro")
    imp.add_argument("--no-foot-lock", action="store_true", help="do not lock static feet")
    imp.add_argument(
        "--pin-feet", action="store_true", help="also bend the legs so planted feet stay still (leg IK)"
    )
    imp.add_argument(
        "--no-camera-fusion",
        action="store_true",
        help="keep the model's trajectory alone (do not solve it with where the video shows the body)",
    )
    imp.add_argument("--result", metavar="NPZ", help="use this Result instead of analysing the video")
    imp.add_argument("--save-result", metavar="NPZ", help="also write the Result here")
    imp.add_argument("--output", choices=("blend", "npz"), default="blend", help="batch output kind")
    imp.add_argument(
        "--keypoints", metavar="FILE", help="2D keypoints (.npz/.json, COCO-17) instead of BlazePose"
    )
    imp.add_argument(
        "--threads", type=int, default=None, metavar="N", help="CPU threads (default: all cores)"
    )
    imp.add_argument("--model", metavar="ONNX", help="a WATCH model other than the bundled one")
    _scene_args(imp)
    res = sub.add_parser("import-result", help="build the scene of a Result .npz")
    res.add_argument("result", help="a WATCH Result .npz")
    res.add_argument("--out", help=".blend to write")
    res.add_argument("--video", help="the source video (default: the Result's source, or beside the .npz)")
    _scene_args(res)
    return p


def _render_path(render: str | None, out: str | None, fallback: str) -> str | None:
    if render != "auto":
        return render
    base = out if out and out.lower().endswith(".blend") else fallback
    return os.path.splitext(base)[0] + ".png"


def _options(a) -> dict:
    opts = {
        "camera_motion": CAMERA_CHOICES[a.camera],
        "gyro_csv": a.gyro,
        "foot_lock": not a.no_foot_lock,
        "pin_feet": a.pin_feet,
        "camera_fusion": not a.no_camera_fusion,
        "mesh": MESH_CHOICES[a.mesh],
        "smplx_model_path": a.smplx_model,
        "collection_name": a.collection,
        "focal_px": a.focal,
        "fov_deg": a.fov,
        "keypoints_file": a.keypoints,
        "model_path": a.model,
    }
    if a.threads is not None:
        opts["threads"] = a.threads
    if a.frames:
        opts["frame_start"], opts["frame_end"] = a.frames
    return opts


def _say(info: dict) -> None:
    wrote = [info[k] for k in ("blend", "result_path", "render") if info.get(k)]
    wrote += list(info.get("exports", {}).values())
    secs = info.get("seconds", {}).get("total")
    frames = f"{info['frames']} frames at {info['fps']:.3f} fps" if "frames" in info else ""
    print(f"[watch] done: {frames}; wrote {', '.join(map(str, wrote)) or 'nothing'}"
          + (f" in {secs:.2f} s" if secs is not None else ""), flush=True)  # fmt: skip


def run(argv: list[str]) -> int:
    """Parse and run; returns the exit status."""
    try:
        a = build_parser().parse_args(argv)
    except _ArgumentError as e:
        print(f"[watch] error: {e}", file=sys.stderr, flush=True)
        return 2
    except SystemExit as e:  # --help
        return int(e.code or 0)
    progress_fn = ProgressPrinter()
    try:
        empty = bool(a.out) and a.out.lower().endswith(".blend") and not a.into_current
        if a.command == "import-result":
            info = api.import_result(
                a.result, video_path=a.video, out=a.out, render=_render_path(a.render, a.out, a.result),
                mesh=MESH_CHOICES[a.mesh], smplx_model_path=a.smplx_model, collection_name=a.collection,
                progress_fn=progress_fn, export_bvh=a.export_bvh, export_fbx=a.export_fbx, empty_scene=empty,
            )  # fmt: skip
            _say(info)
        elif (a.export_bvh or a.export_fbx) and (os.path.isdir(a.input) or a.out.lower().endswith(".npz")):
            print("[watch] error: --export-bvh/--export-fbx need a scene: import one video to a .blend "
                  "(or use import-result on each Result)", file=sys.stderr, flush=True)  # fmt: skip
            return 2
        elif os.path.isdir(a.input):
            report = api.import_folder(a.input, a.out, output=a.output, render=a.render is not None,
                                       progress_fn=progress_fn, **_options(a))  # fmt: skip
            failed = [e for e in report if "error" in e]
            for e in report:
                status = f"error: {e['error']}" if "error" in e else (e.get("blend") or e.get("result_path"))
                print(f"[watch] {os.path.basename(e['video'])}: {status}", flush=True)
            print(f"[watch] batch: {len(report) - len(failed)} of {len(report)} videos done", flush=True)
            return 1 if failed else 0
        elif a.out.lower().endswith(".npz"):
            opts = import_options.ImportOptions.from_kwargs(**_options(a))
            res = (
                result_io.load_result(a.result) if a.result else api.analyse_video(a.input, opts, progress_fn)
            )
            path = result_io.save_result(a.out, res)
            _say({"frames": res.num_frames, "fps": res.fps, "result_path": path})
        else:
            info = api.import_video(
                a.input, out=a.out, render=_render_path(a.render, a.out, a.input), save_result=a.save_result,
                result=a.result, export_bvh=a.export_bvh, export_fbx=a.export_fbx, progress_fn=progress_fn,
                empty_scene=empty,
                **_options(a),
            )  # fmt: skip
            _say(info)
    except errors.WatchError as e:
        print(f"[watch] error: {e}", file=sys.stderr, flush=True)
        return 1
    return 0


def blender_command(argv: list[str]) -> int:
    """The handler registered with bpy.utils.register_cli_command('watch', ...)."""
    return run(list(argv))


def main() -> None:
    sys.exit(run(sys.argv[1:]))


if __name__ == "__main__":
    main()
