"""The motion library: shared mocap -> a cache of 30 fps SMPL-X clips, split by subject.

``build_motion_cache(data_dir, out_dir)`` converts every motion file (via ``index.csv`` when the
folder has one, else by scanning for .bvh/.amc/.npz) into one ``.npz`` per clip plus
``index.json``; a clip whose source, code version and default skeleton are unchanged is skipped,
so a build resumes where it stopped. ``load_motion_cache(dir, split)`` gives the clips back.

Cache file per clip: local_rot_quat (T,22,4) float32 w-first, pelvis_w (T,3) float32, rest_joints
(22,3) float32, body_scale, fps (30), fps_source, subject, trial, name, description, kind, split,
source, stamp, joint_error (22,) float32 metres (NaN for the collars).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.geometry import matrix_to_quat, quat_continuous, quat_to_matrix
from watch_blender.core.progress import CancelToken, ProgressFn, no_progress

from .amass_npz import find_amass_files, load_amass_npz
from .asf_amc import load_asf_amc
from .bvh import load_bvh
from .clip import Clip
from .retarget import GROUPS, RetargetResult, retarget
from .source import SourceMotion, base_name

CACHE_VERSION = 2  # 2: three splits (train / val / test); 1 had 91 and 94 as 'val'
INDEX_NAME = "index.json"
SPLITS = ("train", "val", "test")
# Whole subjects, never part of a trial (docs/MODEL_CARD.md, "Data and splits").
# test: the rendered benchmark's subjects, run once per bundled model and never tuned on: 91 is a
# locomotion subject (walks, figure-eight, turns, a jump turn; 1.9 min), 94 a dance subject (Indian
# dance, 2.5 min).
TEST_SUBJECTS: frozenset[int] = frozenset({91, 94})
# val: every choice of checkpoint, stage, loss weight or post-process constant. 38, 39 and 43 (walks,
# 0.65 min) came with the third extension and no bundled stage has seen them; 05 (modern dance and
# walks, 2.6 min) was in the training split of stages 0-15, so it flatters those and what starts
# from them.
VAL_SUBJECTS: frozenset[int] = frozenset({5, 38, 39, 43})
# Length units and skeleton styles of the shared folders (index.csv's ``folder`` column).
_FOLDER_UNIT = {"bvh_cgspeed_daz": "cm", "bvh_iclone_ccbase": "cm", "bvh_amc2bvh": "cmu"}

# (kind, keywords) in priority order: the first kind with a keyword in the description wins.
_KINDS = (
    ("dance", ("dance", "salsa", "pirouette", "arabesque")),
    ("basketball", ("basketball", "dribble")),
    ("stairs", ("stairs", "steps")),
    ("sit_stand", ("sit down", "stand up", "stool")),
    ("exercise", ("jumping jacks", "squat", "stretch", "exercise")),
    ("climb", ("climb", "ladder", "playground")),
    ("pantomime", ("nursery", "animal", "signal", "traffic", "pantomime", "alaska", "rhyme")),
    ("everyday", ("drink", "wash", "mop", "box", "laugh", "soda", "bottle", "sweep")),
    ("range_of_motion", ("range of motion",)),
    ("run", ("run", "jog")),
    ("jump", ("jump", "hop", "leap")),
    ("walk", ("walk", "veer", "turn", "step")),
)


def motion_kind(description: str) -> str:
    """A coarse motion kind from a CMU description ('walk', 'run', 'dance', ...; 'other')."""
    d = description.lower()
    for kind, words in _KINDS:
        if any(w in d for w in words):
            return kind
    return "other"


@dataclass
class SourceFile:
    """One motion file to convert: how to load it and what it is."""

    name: str  # unique clip name, e.g. "16_15"
    loader: str  # "bvh", "amc" or "amass"
    path: str
    asf: str = ""
    fps: float = 0.0  # true capture rate; 0: trust the file
    unit: str = "auto"
    drop_first: str = "auto"
    subject: int = -1
    trial: int = -1
    description: str = ""
    checksum: str = ""  # identifies the source bytes (sha256 from index.csv, else size+mtime)


def _file_checksum(path: Path) -> str:
    st = path.stat()
    return f"{st.st_size}:{int(st.st_mtime)}"


def discover_sources(data_dir: str | Path) -> list[SourceFile]:
    """The motion files of ``data_dir``: index.csv rows when present, else a scan."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputFormatError(f"Mocap folder {data_dir} does not exist; pass --data with the right path.")
    index = data_dir / "index.csv"
    out: list[SourceFile] = []
    if index.is_file():
        with open(index, newline="", encoding="utf-8") as f:
            for row in csv.DictReader(f):
                fmt = row["format"].upper()
                if fmt == "ASF":
                    continue
                path = data_dir / row["file"]
                subject = int(row["subject"])
                common = dict(
                    name=base_name(path),
                    path=str(path),
                    fps=float(row["fps"]),
                    subject=subject,
                    trial=int(row["trial"]) if row["trial"] else -1,
                    description=row["description"],
                    checksum=row.get("sha256_uncompressed") or _file_checksum(path),
                )
                if fmt == "AMC":
                    asf = path.parent / f"{subject:02d}.asf.gz"
                    out.append(SourceFile(loader="amc", asf=str(asf), **common))
                else:
                    drop = "auto+1" if row["tpose_first_frame"] == "yes" else "auto"
                    unit = _FOLDER_UNIT.get(row["folder"], "auto")
                    out.append(SourceFile(loader="bvh", unit=unit, drop_first=drop, **common))
        return out
    for p in sorted(data_dir.rglob("*")):
        low = p.name.lower()
        if low.endswith((".bvh", ".bvh.gz")):
            out.append(SourceFile(name=base_name(p), loader="bvh", path=str(p), checksum=_file_checksum(p)))
        elif low.endswith((".amc", ".amc.gz")):
            asfs = sorted(p.parent.glob("*.asf")) + sorted(p.parent.glob("*.asf.gz"))
            if asfs:
                out.append(
                    SourceFile(
                        name=base_name(p), loader="amc", path=str(p), asf=str(asfs[0]), fps=120.0,
                        checksum=_file_checksum(p),
                    )
                )  # fmt: skip
    for p in find_amass_files(data_dir):
        rel = p.relative_to(data_dir).with_suffix("")
        out.append(
            SourceFile(name="_".join(rel.parts), loader="amass", path=str(p), checksum=_file_checksum(p))
        )
    names = [s.name for s in out]
    if len(set(names)) != len(names):  # same base name in two folders: qualify by folder
        for s in out:
            s.name = "_".join(Path(s.path).relative_to(data_dir).parent.parts + (s.name,))
    return out


def load_source(src: SourceFile, default_rest: np.ndarray | None = None) -> SourceMotion:
    """Load one :class:`SourceFile` with the loader and options it names."""
    if src.loader == "amc":
        return load_asf_amc(src.asf, src.path, fps=src.fps or 120.0)
    if src.loader == "bvh":
        return load_bvh(src.path, fps=src.fps or None, unit=src.unit, drop_first=src.drop_first)
    if src.loader == "amass":
        return load_amass_npz(src.path, default_rest)
    raise InputFormatError(f"Unknown loader {src.loader!r} for {src.path}.")


def rest_stamp(default_rest: np.ndarray) -> str:
    """Identifies the code version and the default skeleton a cache was built with."""
    h = hashlib.sha256(np.ascontiguousarray(default_rest, dtype=np.float64).tobytes()).hexdigest()[:16]
    return f"v{CACHE_VERSION}-{h}"


def _split_of(subject: int, val_subjects: frozenset[int], test_subjects: frozenset[int]) -> str:
    return "test" if subject in test_subjects else "val" if subject in val_subjects else "train"


def group_errors(joint_error: np.ndarray) -> dict[str, float]:
    """Mean error (m) per joint group of :data:`training.mocap.retarget.GROUPS`."""
    from watch_blender.core.skeleton import JOINT_INDEX

    return {g: float(np.mean([joint_error[JOINT_INDEX[n]] for n in names])) for g, names in GROUPS.items()}


def contact_stats(res: RetargetResult) -> dict[str, float]:
    """Lowest-foot height over the floor at still-foot frames: 1st/99th percentile (m) and the
    share within 3 cm; NaN when no foot ever stands still."""
    h = res.contact_height[res.foot_still]
    if len(h) == 0:
        return {"contact_p01": float("nan"), "contact_p99": float("nan"), "contact_within_3cm": float("nan")}
    return {
        "contact_p01": float(np.percentile(h, 1)),
        "contact_p99": float(np.percentile(h, 99)),
        "contact_within_3cm": float(np.mean(np.abs(h) <= 0.03)),
    }


def save_clip(path: Path, clip: Clip, joint_error: np.ndarray) -> None:
    """Write one cache file atomically (a killed build leaves no half file)."""
    q = quat_continuous(matrix_to_quat(clip.local_rot), axis=0).astype(np.float32)
    meta = clip.meta
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(
        tmp,
        local_rot_quat=q,
        pelvis_w=clip.pelvis_w.astype(np.float32),
        rest_joints=clip.rest_joints.astype(np.float32),
        body_scale=np.float64(clip.body_scale),
        fps=np.float64(clip.fps),
        joint_error=np.asarray(joint_error, dtype=np.float32),
        meta_json=np.array(json.dumps(meta)),
    )
    os.replace(tmp, path)


def read_clip(path: str | Path) -> Clip:
    """One cache file -> :class:`Clip` (local_rot float32 matrices)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            q = z["local_rot_quat"]
            clip = Clip(
                local_rot=quat_to_matrix(q).astype(np.float32),
                pelvis_w=z["pelvis_w"].astype(np.float64),
                rest_joints=z["rest_joints"].astype(np.float64),
                body_scale=float(z["body_scale"]),
                fps=float(z["fps"]),
                meta=json.loads(str(z["meta_json"])),
            )
    except (OSError, ValueError, KeyError) as exc:
        raise InputFormatError(f"Motion cache file {path} is unreadable ({exc}); rebuild the cache.") from exc
    return clip


def _stored_stamp(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta_json"])).get("stamp")
    except (OSError, ValueError, KeyError):
        return None


def convert_one(
    src: SourceFile,
    out_dir: str,
    stamp: str,
    val_subjects: frozenset[int],
    test_subjects: frozenset[int] = TEST_SUBJECTS,
    force: bool = False,
) -> dict:
    """Convert one source file into the cache (skipped when up to date); returns its index entry.

    A file that fails to load or retarget yields an entry with ``error`` set instead of raising,
    so one bad file does not stop a build.
    """
    out = Path(out_dir) / f"{src.name}.npz"
    key = f"{stamp}:{src.checksum}"
    if not force and out.is_file() and _stored_stamp(out) == key:
        clip = read_clip(out)
        with np.load(out, allow_pickle=False) as z:
            err = z["joint_error"].astype(np.float64)
        return _entry(src, out, clip, err, clip.meta.get("contact", {}), skipped=True)
    t0 = time.perf_counter()
    try:
        motion = load_source(src)
        res = retarget(motion)
    except InputFormatError as exc:
        return {"name": src.name, "source": src.path, "error": str(exc)}
    clip = res.clip
    contact = contact_stats(res)
    clip.meta.update(
        name=src.name, subject=src.subject, trial=src.trial, description=src.description,
        kind=motion_kind(src.description), uneven_floor="uneven" in src.description.lower(), split=_split_of(src.subject, val_subjects, test_subjects), source=src.path,
        stamp=key, contact=contact, seconds_to_convert=time.perf_counter() - t0,
    )  # fmt: skip
    save_clip(out, clip, res.joint_error)
    return _entry(src, out, clip, res.joint_error, contact, skipped=False)


def _entry(src: SourceFile, out: Path, clip: Clip, err: np.ndarray, contact: dict, skipped: bool) -> dict:
    m = clip.meta
    return {
        "name": src.name, "file": out.name, "source": src.path, "subject": src.subject, "trial": src.trial,
        "description": src.description, "kind": m.get("kind", "other"), "split": m.get("split", "train"),
        "style": m.get("style", ""), "frames": clip.num_frames, "seconds": clip.seconds,
        "fps_source": m.get("fps_source"), "body_scale": clip.body_scale,
        "dropped_frames": m.get("dropped_frames", 0), "uneven_floor": bool(m.get("uneven_floor", False)),
        "mean_error_m": float(np.nanmean(err)), "group_error_m": group_errors(err), **contact,
        "skipped": skipped,
    }  # fmt: skip


def build_motion_cache(
    data_dir: str | Path,
    out_dir: str | Path,
    workers: int = 2,
    force: bool = False,
    val_subjects: frozenset[int] | set[int] = VAL_SUBJECTS,
    test_subjects: frozenset[int] | set[int] = TEST_SUBJECTS,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
) -> dict:
    """Convert ``data_dir`` into ``out_dir`` (see the module docstring); returns the index dict.

    workers: processes (2 is right on the shared 2-core machine; 1 runs in this process).
    """
    cancel = cancel or CancelToken()
    sources = discover_sources(data_dir)
    if not sources:
        raise InputFormatError(f"No motion files (.bvh, .amc, AMASS .npz) found in {data_dir}.")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = rest_stamp(default_rest_joints())
    val = frozenset(int(s) for s in val_subjects)
    test = frozenset(int(s) for s in test_subjects)
    if val & test:
        raise InputFormatError(f"Subjects {sorted(val & test)} are in both the val and the test split.")
    t0 = time.perf_counter()
    entries: list[dict] = []
    # longest files first so the two workers finish together
    order = sorted(sources, key=lambda s: -Path(s.path).stat().st_size if Path(s.path).exists() else 0)
    args = [(s, str(out_dir), stamp, val, test, force) for s in order]
    if workers <= 1:
        for i, a in enumerate(args):
            cancel.check()
            entries.append(convert_one(*a))
            progress("motion cache", (i + 1) / len(args))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(convert_one, *a) for a in args]
            try:
                for i, fut in enumerate(futures):
                    while True:
                        cancel.check()
                        try:
                            entries.append(fut.result(timeout=0.2))
                            break
                        except TimeoutError:
                            continue
                    progress("motion cache", (i + 1) / len(futures))
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    entries.sort(key=lambda e: e["name"])
    ok = [e for e in entries if "error" not in e]
    minutes = {s: sum(e["seconds"] for e in ok if e["split"] == s) / 60.0 for s in SPLITS}
    index = {
        "version": CACHE_VERSION,
        "stamp": stamp,
        "data_dir": str(Path(data_dir).resolve()),
        "val_subjects": sorted(val),
        "test_subjects": sorted(test),
        "fps": 30.0,
        "minutes": minutes,
        "build_seconds": time.perf_counter() - t0,
        "clips": ok,
        "failed": [e for e in entries if "error" in e],
    }
    tmp = out_dir / (INDEX_NAME + ".tmp")
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, out_dir / INDEX_NAME)
    return index


def read_index(cache_dir: str | Path) -> dict:
    """The cache's index.json; raises InputFormatError saying how to build it when missing."""
    path = Path(cache_dir) / INDEX_NAME
    if not path.is_file():
        raise InputFormatError(
            f"No motion cache in {cache_dir}: build it with "
            f"`python -m training.build_motion_cache --data <mocap folder> --out {cache_dir}`."
        )
    return json.loads(path.read_text())


def load_motion_cache(
    cache_dir: str | Path, split: str = "train", data_dir: str | Path | None = None
) -> list[Clip]:
    """The cached clips of ``split`` ('train', 'val', 'test' or 'all'), sorted by name.

    data_dir: when given and the cache is missing or stale (another default skeleton or code
    version), it is (re)built from there first.
    """
    if split not in (*SPLITS, "all"):
        raise InputFormatError(f"Unknown split {split!r}; use 'train', 'val', 'test' or 'all'.")
    if data_dir is not None:
        path = Path(cache_dir) / INDEX_NAME
        fresh = path.is_file() and json.loads(path.read_text()).get("stamp") == rest_stamp(
            default_rest_joints()
        )
        if not fresh:
            build_motion_cache(data_dir, cache_dir)
    index = read_index(cache_dir)
    if index.get("version") != CACHE_VERSION:
        raise InputFormatError(
            f"The motion cache in {cache_dir} is version {index.get('version')} (splits of then); this "
            f"code reads version {CACHE_VERSION}: rebuild it with `python -m training.build_motion_cache "
            f"--data <mocap folder> --out {cache_dir}`."
        )
    return [
        read_clip(Path(cache_dir) / e["file"])
        for e in index["clips"]
        if split == "all" or e["split"] == split
    ]


__all__ = [
    "SPLITS", "SourceFile", "TEST_SUBJECTS", "VAL_SUBJECTS", "build_motion_cache", "convert_one", "discover_sources", "load_motion_cache",
    "load_source", "motion_kind", "read_clip", "read_index",
]  # fmt: skip
