"""The 'watch' command line: ``blender -b --command watch ...`` or ``python -m watch_blender ...``.

    watch import clip.mp4 --out scene.blend [--frames A:B] [--fov 60 | --focal PX] [--camera static]
                          [--mesh default] [--render preview.png] [--result r.npz] [--save-result r.npz]
                          [--export-bvh m.bvh] [--export-fbx m.fbx] [--keypoints kp.json] [--threads N]
                          [--person largest|central|N]
    watch import clip.mp4 --out r.npz                 # the Result only, no scene
    watch import videos/ --out out/ [--output npz]    # batch: one .blend (or .npz) per video
    watch import-result r.npz --out scene.blend [--video clip.mp4] [--render preview.png] [--export-bvh m.bvh]

Progress goes to stdout as ``[watch] stage 42%``: on a terminal one line updated in place, in a
log or a pipe a line per stage (job_runner.ProgressPrinter); warnings about the import's quality as
``[watch] warning: ...``, the outcome as ``[watch] done: ...``; errors to stderr as ``[watch] error: ...`` with exit status 1 (2 for a
bad command line). Ctrl-C (SIGINT) or SIGTERM at any stage cancels the job the way Esc does in
the UI: it stops at the next progress report (well within a second), writes nothing, leaves every
existing output as it was and exits with status 130.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading

from ..core import errors, import_options, progress
from ..core import result as result_io
from . import api, outputs
from .job_runner import ProgressPrinter

EXIT_CANCELLED = 130  # as a shell reports a command stopped by SIGINT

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
    mesh = {v: k for k, v in MESH_CHOICES.items()}[import_options.ImportOptions.mesh]  # core's default
    p.add_argument("--mesh", choices=sorted(MESH_CHOICES), default=mesh, help=f"body mesh (default: {mesh})")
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
        "--bvh-y-up",
        action="store_true",
        help="write the BVH with Y up (the usual BVH axes) instead of Blender's Z up",
    )
    p.add_argument(
        "--export-fbx", metavar="FBX", help="also write the armature (and mesh) with its motion as FBX"
    )


def _on(flag: bool) -> str:
    return "on" if flag else "off"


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
    defaults = import_options.ImportOptions  # core's defaults, as the operator and preferences read them
    camera = {v: k for k, v in CAMERA_CHOICES.items()}[defaults.camera_motion]
    imp.add_argument("--camera", choices=sorted(CAMERA_CHOICES), default=camera,
                     help=f"camera motion source (default: {camera})")  # fmt: skip
    imp.add_argument("--gyro", metavar="CSV", help="gyro CSV for --camera gyro")
    on_off = argparse.BooleanOptionalAction
    imp.add_argument("--foot-lock", action=on_off, default=defaults.foot_lock,
                     help=f"lock feet the model calls static (default: {_on(defaults.foot_lock)})")  # fmt: skip
    imp.add_argument("--pin-feet", action=on_off, default=defaults.pin_feet,
                     help="also bend the legs so planted feet stay still (leg IK; default: "
                     f"{_on(defaults.pin_feet)})")  # fmt: skip
    imp.add_argument("--camera-fusion", action=on_off, default=defaults.camera_fusion,
                     help="solve the trajectory with where the video shows the body (off: the model's "
                     f"trajectory alone; default: {_on(defaults.camera_fusion)})")  # fmt: skip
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
    imp.add_argument("--person", default=defaults.person, metavar="largest|central|N",
                     help="who is tracked when several people are in view: the largest, the one nearest "
                     "the centre, or the N-th from the left (0 = leftmost) on the first frame with anyone "
                     f"(default: {defaults.person})")  # fmt: skip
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
        "foot_lock": a.foot_lock,
        "pin_feet": a.pin_feet,
        "camera_fusion": a.camera_fusion,
        "mesh": MESH_CHOICES[a.mesh],
        "smplx_model_path": a.smplx_model,
        "collection_name": a.collection,
        "focal_px": a.focal,
        "fov_deg": a.fov,
        "keypoints_file": a.keypoints,
        "model_path": a.model,
        "person": a.person,  # checked by ImportOptions.validate (InputFormatError naming the values)
    }
    if a.threads is not None:
        opts["threads"] = a.threads
    if a.frames:
        opts["frame_start"], opts["frame_end"] = a.frames
    return opts


@contextlib.contextmanager
def interrupts_cancel(token: progress.CancelToken, restore: bool = True, before_message=None):
    """While the job runs, SIGINT (Ctrl-C) and SIGTERM set ``token`` instead of being ignored (Blender)
    or raising KeyboardInterrupt at an arbitrary point. Afterwards the previous Python handlers come
    back (``restore``); a handler installed outside Python (Blender's own, which signal.getsignal
    reports as None) cannot be put back, so this one stays: a late Ctrl-C then does nothing, as
    before. ``restore=False`` (python -m, which exits next) keeps it too, so that a second or third
    Ctrl-C while the process ends cannot kill it half-way. ``before_message`` (e.g. the progress
    printer's ``end``) is called before the 'interrupted' line is printed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    said = []

    def handler(signum, frame):
        token.cancel()
        if not said:
            said.append(signum)
            if before_message is not None:
                before_message()
            print("[watch] interrupted: stopping, nothing will be written ...", file=sys.stderr, flush=True)

    previous = {}
    for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
        if sig is not None:
            try:
                previous[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):  # not the main interpreter
                pass
    try:
        yield
    finally:
        for sig, h in previous.items():
            if restore and h is not None:
                signal.signal(sig, h)


def _warn(info_or_result) -> None:
    warnings = (
        info_or_result.get("warnings", [])
        if isinstance(info_or_result, dict)
        else api.import_warnings(info_or_result)
    )
    for w in warnings:
        print(f"[watch] warning: {w}", flush=True)


def _check_out(a) -> str | None:
    """A single import's --out must be a .blend or a .npz (a folder only for a folder of videos)."""
    if a.out is None:
        return None
    ext = os.path.splitext(a.out)[1].lower()
    if a.command == "import" and os.path.isdir(a.input):
        return None
    if os.path.isdir(a.out):
        raise errors.InputFormatError(f"--out '{a.out}' is a folder; give a .blend (or .npz) file name.")
    allowed = (".blend",) if a.command == "import-result" else (".blend", ".npz")
    if ext not in allowed:
        raise errors.InputFormatError(
            f"--out '{a.out}' must end in {' or '.join(allowed)} (a scene{' or a Result' if len(allowed) > 1 else ''}); "
            f"'{ext or 'no extension'}' is not written."
        )
    return a.out


def _say(info: dict) -> None:
    wrote = [info[k] for k in ("blend", "result_path", "render") if info.get(k)]
    wrote += list(info.get("exports", {}).values())
    secs = info.get("seconds", {}).get("total")
    frames = f"{info['frames']} frames at {info['fps']:.3f} fps" if "frames" in info else ""
    print(f"[watch] done: {frames}; wrote {', '.join(map(str, wrote)) or 'nothing'}"
          + (f" in {secs:.2f} s" if secs is not None else ""), flush=True)  # fmt: skip


def run(argv: list[str], restore_signals: bool = True) -> int:
    """Parse and run; returns the exit status (130 when interrupted, see :func:`interrupts_cancel`)."""
    try:
        a = build_parser().parse_args(argv)
    except _ArgumentError as e:
        print(f"[watch] error: {e}", file=sys.stderr, flush=True)
        return 2
    except SystemExit as e:  # --help
        return int(e.code or 0)
    progress_fn = ProgressPrinter()
    cancel = progress.CancelToken()
    try:
        with interrupts_cancel(cancel, restore=restore_signals, before_message=progress_fn.end):
            return _run(a, progress_fn, cancel)
    except errors.Cancelled:
        progress_fn.end()
        print("[watch] cancelled: nothing was written", file=sys.stderr, flush=True)
        return EXIT_CANCELLED
    except KeyboardInterrupt:  # a SIGINT before the handler was in place, or outside Blender
        progress_fn.end()
        print("[watch] cancelled: nothing was written", file=sys.stderr, flush=True)
        return EXIT_CANCELLED
    except errors.WatchError as e:
        progress_fn.end()
        print(f"[watch] error: {e}", file=sys.stderr, flush=True)
        return 1
    finally:
        progress_fn.end()  # a live progress line never stays unfinished


def _run(a, progress_fn, cancel) -> int:
    _check_out(a)
    empty = bool(a.out) and a.out.lower().endswith(".blend") and not a.into_current
    if a.command == "import-result":
        info = api.import_result(
            a.result, video_path=a.video, out=a.out, render=_render_path(a.render, a.out, a.result),
            mesh=MESH_CHOICES[a.mesh], smplx_model_path=a.smplx_model, collection_name=a.collection,
            progress_fn=progress_fn, cancel=cancel, export_bvh=a.export_bvh, export_fbx=a.export_fbx,
            empty_scene=empty, bvh_up="Y" if a.bvh_y_up else "Z",
        )  # fmt: skip
        progress_fn.end(clear=True)
        _warn(info)
        _say(info)
    elif (a.export_bvh or a.export_fbx) and (os.path.isdir(a.input) or a.out.lower().endswith(".npz")):
        print("[watch] error: --export-bvh/--export-fbx need a scene: import one video to a .blend "
              "(or use import-result on each Result)", file=sys.stderr, flush=True)  # fmt: skip
        return 2
    elif os.path.isdir(a.input):
        report = api.import_folder(a.input, a.out, output=a.output, render=a.render is not None,
                                   progress_fn=progress_fn, cancel=cancel, **_options(a))  # fmt: skip
        progress_fn.end(clear=True)
        failed = [e for e in report if "error" in e]
        for e in report:
            status = f"error: {e['error']}" if "error" in e else (e.get("blend") or e.get("result_path"))
            print(f"[watch] {os.path.basename(e['video'])}: {status}", flush=True)
            for w in e.get("warnings", []):
                print(f"[watch] {os.path.basename(e['video'])}: warning: {w}", flush=True)
        print(f"[watch] batch: {len(report) - len(failed)} of {len(report)} videos done", flush=True)
        return 1 if failed else 0
    elif a.out.lower().endswith(".npz"):
        opts = import_options.ImportOptions.from_kwargs(**_options(a))
        with outputs.Outputs() as plan:
            out = plan.add(a.out, (".npz",), "--out (.npz)")
            if a.result:
                res = result_io.load_result(a.result)
            else:
                res = api.analyse_video(a.input, opts, api._cancellable(progress_fn, cancel), cancel)
            result_io.save_result(plan.temp(out), res)
            plan.commit(cancel)
        progress_fn.end(clear=True)
        _warn(res)
        _say({"frames": res.num_frames, "fps": res.fps, "result_path": out})
    else:
        info = api.import_video(
            a.input, out=a.out, render=_render_path(a.render, a.out, a.input), save_result=a.save_result,
            result=a.result, export_bvh=a.export_bvh, export_fbx=a.export_fbx, progress_fn=progress_fn,
            cancel=cancel, empty_scene=empty, bvh_up="Y" if a.bvh_y_up else "Z",
            **_options(a),
        )  # fmt: skip
        progress_fn.end(clear=True)
        _warn(info)
        _say(info)
    return 0


def blender_command(argv: list[str]) -> int:
    """The handler registered with bpy.utils.register_cli_command('watch', ...)."""
    return run(list(argv))


def main() -> None:
    status = run(sys.argv[1:], restore_signals=False)
    if status == EXIT_CANCELLED:  # more Ctrl-C may follow while Python shuts down: ignore them
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    main()
