"""The rendered benchmark: held-out motion (split 'test' of the motion cache) filmed under five camera
protocols, as .mp4 videos with ground-truth Results that an evaluation scores any Result against.

    python -m training.render.benchmark --cache cache/motion --out cache/benchmark [--clips N] [--seconds S]

Protocols: static (tripod), panning (fixed centre, turning after the person), following (walking
with the person), orbiting (circling), handheld (static, panning or following plus hand shake).
Every val clip is cut into segments of at most ``--seconds`` (20 s) of equal length, and each
segment is filmed under ``--protocols-per-segment`` (3) of the protocols, rotating, so the 4.1 min
of held-out motion give ~57 clips and ~12 min. Clips alternate 640x360 / 1280x720 and 30 / 60 fps.
Each clip's camera, look and body scale come from a generator seeded by its name, so a rebuild
gives the same benchmark; clips already rendered (video and truth present) are skipped, so an
interrupted build resumes. ``index.json`` lists every clip with its settings and render time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import zlib
from dataclasses import dataclass

import numpy as np

from watch_blender.core.errors import InputFormatError
from watch_blender.core.frames import fov_to_focal
from watch_blender.core.progress import CancelToken, ProgressFn, no_progress, scaled
from watch_blender.core.result import load_result

from ..simulation.cameras import CAMERA_KINDS, CameraTrack, Intrinsics, add_shake
from ..simulation.config import SimConfig
from .clip_truth import ClipMotion, motion_from_clip, project_truth

PROTOCOLS: tuple[str, ...] = ("static", "panning", "following", "orbiting", "handheld")
FORMATS: tuple[tuple[int, int, int], ...] = ((640, 360, 30), (1280, 720, 30), (640, 360, 60), (1280, 720, 60))
BODY_SCALES = (0.92, 1.0, 1.08)  # on top of the clip's own
INDEX_NAME = "index.json"
MIN_SEGMENT_S = 3.0


@dataclass(frozen=True)
class PlannedClip:
    """One benchmark clip: frames [start, stop) of a val clip filmed under ``protocol``."""

    name: str
    source: str  # the motion clip's name
    start: int
    stop: int
    protocol: str
    width: int
    height: int
    fps: int

    @property
    def seed(self) -> int:
        return zlib.crc32(self.name.encode())


def segments(
    num_frames: int, fps: float, seconds: float, min_seconds: float = MIN_SEGMENT_S
) -> list[tuple[int, int]]:
    """Equal cuts of a clip, each at most ``seconds`` long; a clip shorter than ``min_seconds`` gives none."""
    if num_frames < min_seconds * fps or num_frames < 2:
        return []
    n = int(np.ceil(num_frames / (seconds * fps)))
    cuts = np.linspace(0, num_frames, n + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]


def plan_benchmark(
    clips: list,
    seconds: float = 20.0,
    protocols_per_segment: int = 3,
    protocols: tuple[str, ...] = PROTOCOLS,
    formats: tuple[tuple[int, int, int], ...] = FORMATS,
    min_seconds: float = MIN_SEGMENT_S,
) -> list[PlannedClip]:
    """Every (segment, protocol) pair of the benchmark, ordered so that any prefix mixes protocols,
    image sizes and frame rates (the first five clips are one of each protocol); ``formats`` are
    (width, height, fps), taken in turn."""
    k = max(1, min(protocols_per_segment, len(protocols)))
    by_protocol: dict[str, list[tuple[str, int, int]]] = {p: [] for p in protocols}
    i = 0
    for clip in clips:
        name = clip.meta.get("name", f"clip{i}")
        for s, (a, b) in enumerate(segments(clip.num_frames, clip.fps, seconds, min_seconds)):
            for j in range(k):
                by_protocol[protocols[(i + j) % len(protocols)]].append((f"{name}_s{s}", a, b))
            i += 1
    order: list[tuple[str, tuple[str, int, int]]] = []
    for rank in range(max((len(v) for v in by_protocol.values()), default=0)):
        order += [(p, by_protocol[p][rank]) for p in protocols if rank < len(by_protocol[p])]
    out = []
    for n, (protocol, (seg, a, b)) in enumerate(order):
        w, h, fps = formats[n % len(formats)]
        out.append(PlannedClip(f"{seg}_{protocol}", seg.rsplit("_s", 1)[0], a, b, protocol, w, h, fps))
    return out


def protocol_camera(
    protocol: str, pelvis_w: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A camera track of one protocol (the simulation's generators; 'handheld' = a static, panning or
    following camera with hand shake)."""
    if protocol == "handheld":
        base = ("static", "panning", "following")[int(rng.integers(3))]
        return add_shake(CAMERA_KINDS[base](pelvis_w, intr, rng, cfg), rng, cfg)
    if protocol not in CAMERA_KINDS:
        raise InputFormatError(f"Unknown camera protocol '{protocol}'; use one of {', '.join(PROTOCOLS)}.")
    return CAMERA_KINDS[protocol](pelvis_w, intr, rng, cfg)


def shot_quality(motion: ClipMotion, track: CameraTrack, intr: Intrinsics) -> dict[str, float]:
    """How well a camera films the motion: fraction of frames with the person seen, with the whole
    body (all 21 keypoints) in the picture, and the median person height in image heights."""
    kp2d, valid = project_truth(motion, track.R, track.c, intr.focal_px, (intr.width, intr.height))
    y = kp2d[..., 1]
    height = (y.max(axis=1) - y.min(axis=1)) / intr.height
    return {
        "seen": float(valid.mean()),
        "whole": float((kp2d[..., 2] > 0).all(axis=1).mean()),
        "height": float(np.median(np.where(valid, height, 0.0))),
    }


def good_shot(q: dict[str, float]) -> bool:
    return q["seen"] >= 0.97 and q["whole"] >= 0.85 and 0.2 <= q["height"] <= 0.85


def sample_shot(
    motion: ClipMotion,
    protocol: str,
    width: int,
    height: int,
    rng: np.random.Generator,
    cfg: SimConfig | None = None,
    tries: int = 40,
) -> tuple[CameraTrack, Intrinsics, dict[str, float]]:
    """A camera of ``protocol`` with a random focal length (cfg.fov_deg across the longer side),
    height, pitch and roll that keeps the person in view (:func:`good_shot`); the best of ``tries``
    draws if none passes."""
    cfg = cfg or SimConfig(fps=motion.fps)
    best = None
    for _ in range(tries):
        fov = np.deg2rad(rng.uniform(*cfg.fov_deg))
        intr = Intrinsics(fov_to_focal(fov, max(width, height)), width, height)
        track = protocol_camera(protocol, motion.pelvis_w, intr, rng, cfg)
        q = shot_quality(motion, track, intr)
        if good_shot(q):
            return track, intr, q
        score = q["seen"] + q["whole"] - abs(q["height"] - 0.5)
        if best is None or score > best[0]:
            best = (score, track, intr, q)
    return best[1], best[2], best[3]


def _clip_done(out_dir: str, name: str) -> bool:
    from .clip_render import truth_path

    video = os.path.join(out_dir, f"{name}.mp4")
    if not (os.path.isfile(video) and os.path.getsize(video) > 0 and os.path.isfile(truth_path(video))):
        return False
    try:
        load_result(truth_path(video))
    except Exception:  # noqa: BLE001 - a damaged truth file means: render again
        return False
    return True


def _same_clip(entry: dict | None, item: PlannedClip) -> bool:
    """Whether an index entry was rendered from the planned clip (a plan with other ``--seconds``
    reuses names for other frames)."""
    if entry is None:
        return False
    have = (
        entry.get("start_frame_30hz"),
        entry.get("stop_frame_30hz"),
        entry.get("width"),
        entry.get("height"),
    )
    return have == (item.start, item.stop, item.width, item.height) and entry.get("fps") == item.fps


def render_planned(clip, item: PlannedClip, out_dir: str, settings=None, progress: ProgressFn = no_progress):
    """Render one planned clip from its motion clip -> (truth Result, RenderStats, entry for the index)."""
    from .clip_render import render_clip, sample_look

    rng = np.random.default_rng(item.seed)
    scale = float(BODY_SCALES[int(rng.integers(len(BODY_SCALES)))])
    motion = motion_from_clip(clip, item.start, item.stop - item.start, scale)
    track, intr, q = sample_shot(motion, item.protocol, item.width, item.height, rng)
    look = sample_look(rng)
    video = os.path.join(out_dir, f"{item.name}.mp4")
    truth, stats = render_clip(
        motion, track.R, track.c, intr.focal_px, (item.width, item.height), video, fps=item.fps,
        look=look, settings=settings, progress=progress,
    )  # fmt: skip
    entry = {
        "name": item.name, "video": f"{item.name}.mp4", "truth": os.path.basename(video)[:-4] + "_truth.npz",
        "source_clip": item.source, "start_frame_30hz": item.start, "stop_frame_30hz": item.stop,
        "protocol": item.protocol, "camera_kind": track.kind, "shaken": bool(track.shaken),
        "width": item.width, "height": item.height, "fps": item.fps, "frames": truth.num_frames,
        "seconds": truth.num_frames / item.fps, "focal_px": round(intr.focal_px, 3),
        "body_scale": round(motion.body_scale, 5), "seen": round(float(truth.valid.mean()), 4),
        "whole_body": round(q["whole"], 4), "person_height": round(q["height"], 4),
        "render_s": round(stats.render_s, 2), "render_fps": round(stats.fps, 2), "bytes": stats.video_bytes,
    }  # fmt: skip
    return truth, stats, entry


def _write_index(out_dir: str, index: dict) -> None:
    path = os.path.join(out_dir, INDEX_NAME)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(index, f, indent=1)
    os.replace(tmp, path)


def load_index(bench_dir: str) -> list[dict]:
    """The clips of a rendered benchmark folder whose video and truth are present."""
    path = os.path.join(bench_dir, INDEX_NAME)
    if not os.path.isfile(path):
        raise InputFormatError(
            f"No index.json in {bench_dir}: render the benchmark first "
            "(python -m training.render.benchmark --out DIR)."
        )
    with open(path) as f:
        clips = json.load(f).get("clips", [])
    return [c for c in clips if os.path.isfile(os.path.join(bench_dir, c["video"]))
            and os.path.isfile(os.path.join(bench_dir, c["truth"]))]  # fmt: skip


def build_benchmark(
    cache_dir: str,
    out_dir: str,
    max_clips: int | None = None,
    seconds: float = 20.0,
    protocols_per_segment: int = 3,
    settings=None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    log=print,
    formats: tuple[tuple[int, int, int], ...] = FORMATS,
    min_seconds: float = MIN_SEGMENT_S,
    split: str = "test",
    stride: int = 1,
) -> dict:
    """Render the benchmark from the cache's 'test' split into ``out_dir``; returns the index dict.

    ``split='train'`` renders training-subject motion the same way instead: the detector-in-the-loop
    clips whose front-end residuals fit the simulation's noise (never scored as a benchmark).
    Clips present already are kept (not rendered again); the index is rewritten after every clip.
    """
    from ..mocap import load_motion_cache

    cancel = cancel or CancelToken()
    clips = load_motion_cache(cache_dir, split)
    if not clips:
        raise InputFormatError(f"The motion cache {cache_dir} has no '{split}' clips; build it first.")
    if any(c.meta.get("split") != split for c in clips):
        raise InputFormatError(
            f"Every clip must come from the '{split}' split (held-out clips only for the benchmark)."
        )
    by_name = {c.meta["name"]: c for c in clips}
    plan = plan_benchmark(clips, seconds, protocols_per_segment, PROTOCOLS, formats, min_seconds)[
        :: max(1, stride)
    ]
    if max_clips:
        plan = plan[:max_clips]
    os.makedirs(out_dir, exist_ok=True)
    old = {}
    index_path = os.path.join(out_dir, INDEX_NAME)
    if os.path.isfile(index_path):
        with open(index_path) as f:
            old = {e["name"]: e for e in json.load(f).get("clips", [])}
    index = {
        "version": 1, "split": split, "cache": os.path.abspath(cache_dir), "seconds": seconds,
        "protocols_per_segment": protocols_per_segment, "protocols": list(PROTOCOLS), "clips": [],
    }  # fmt: skip
    for n, item in enumerate(plan):
        cancel.check()
        if _clip_done(out_dir, item.name) and _same_clip(old.get(item.name), item):
            index["clips"].append(old[item.name])
            log(f"[{n + 1}/{len(plan)}] {item.name}: present, skipped")
            continue
        t0 = time.perf_counter()
        _, stats, entry = render_planned(
            by_name[item.source],
            item,
            out_dir,
            settings,
            scaled(progress, n / len(plan), (n + 1) / len(plan)),
        )
        index["clips"].append(entry)
        _write_index(out_dir, index)
        log(
            f"[{n + 1}/{len(plan)}] {item.name}: {entry['frames']} frames {item.width}x{item.height}@{item.fps} "
            f"in {time.perf_counter() - t0:.1f} s ({stats.fps:.2f} frames/s rendering), seen {entry['seen']:.2f}"
        )
    index["total_seconds"] = round(sum(e["seconds"] for e in index["clips"]), 2)
    index["total_frames"] = int(sum(e["frames"] for e in index["clips"]))
    _write_index(out_dir, index)
    return index


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="cache/motion", help="motion cache (training.mocap)")
    ap.add_argument("--out", default="cache/benchmark", help="output folder")
    ap.add_argument(
        "--clips", type=int, default=0, help="render only the first N clips of the plan (0 = all)"
    )
    ap.add_argument("--seconds", type=float, default=20.0, help="longest segment, seconds")
    ap.add_argument("--protocols-per-segment", type=int, default=3)
    ap.add_argument("--antialias", default="OFF", help="Workbench render_aa: OFF, FXAA, 5, 8, ...")
    ap.add_argument("--plan", action="store_true", help="print the plan and its size, render nothing")
    ap.add_argument(
        "--split",
        default="test",
        help="'test' (the benchmark), 'val' or 'train' (detector-in-the-loop clips)",
    )
    ap.add_argument(
        "--stride", type=int, default=1, help="take every N-th clip of the plan (spread over subjects)"
    )
    ap.add_argument("--formats", default="", help="WxH@FPS,... instead of the four defaults, e.g. 640x360@30")
    args = ap.parse_args(argv)
    formats = FORMATS
    if args.formats:
        formats = tuple(
            (int(f.split("x")[0]), int(f.split("x")[1].split("@")[0]), int(f.split("@")[1]))
            for f in args.formats.split(",")
        )
    if args.plan:
        from ..mocap import load_motion_cache

        plan = plan_benchmark(load_motion_cache(args.cache, args.split), args.seconds, args.protocols_per_segment,
                              PROTOCOLS, formats)[:: max(1, args.stride)]  # fmt: skip
        if args.clips:
            plan = plan[: args.clips]
        frames = sum((p.stop - p.start) * p.fps / 30 for p in plan)
        secs = sum((p.stop - p.start) / 30 for p in plan)
        for p in plan:
            print(
                f"{p.name:<28} {p.protocol:<10} {p.width}x{p.height}@{p.fps} {(p.stop - p.start) / 30:6.1f} s"
            )
        print(f"{len(plan)} clips, {secs / 60:.1f} min, {frames:.0f} frames")
        return 0
    from .clip_render import RenderSettings

    index = build_benchmark(
        args.cache, args.out, args.clips or None, args.seconds, args.protocols_per_segment,
        RenderSettings(antialias=args.antialias), formats=formats, split=args.split, stride=args.stride,
    )  # fmt: skip
    print(f"{len(index['clips'])} clips, {index['total_seconds'] / 60:.1f} min in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
