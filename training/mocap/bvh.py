"""BVH files: a tolerant parser and vectorised forward kinematics to joint world positions.

Our own small parser rather than a PyPI one: ``bvh`` (2017) parses per frame in Python and is
slow on 100-joint files, and ``bvhio`` pins PyGLM and builds one object per joint per frame. Here
the motion block is one ``numpy`` conversion and FK is one scipy Euler conversion per joint over
all frames. Handles ``.gz``, CRLF/LF/mixed line endings, any channel order, position channels on
any joint (added to OFFSET, as the CC_Base files need: root OFFSET 105 cm + Yposition -2),
End Sites (kept as ``<joint>_end`` joints), header frame rates that lie (pass ``fps``) and an
added T-pose frame 0 (``drop_first``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from watch_blender.core.errors import InputFormatError

from .source import UNIT_TO_M, SourceMotion, read_text


@dataclass
class BvhData:
    """A parsed BVH file in file units.

    names (N,) joints incl. end sites; parents (N,) int64; offsets (N, 3); channels: per joint a
    list of channel names (``Xrotation`` ...); channel_start (N,) column of each joint's first
    channel in ``motion``; motion (F, C) float64; frame_time: seconds per frame as the header says.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[list[str]]
    channel_start: np.ndarray
    motion: np.ndarray
    frame_time: float


def parse_bvh(text: str, source: str = "BVH") -> BvhData:
    """Parse BVH text (any line endings) into :class:`BvhData`; raises InputFormatError."""
    head, sep, body = text.partition("MOTION")
    if not sep or "HIERARCHY" not in head:
        raise InputFormatError(f"{source}: not a BVH file (no HIERARCHY/MOTION sections).")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    pending: int | None = None
    tokens = head.split()
    i = tokens.index("HIERARCHY") + 1
    try:
        while i < len(tokens):
            t = tokens[i]
            if t in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif t == "End":  # "End Site"
                names.append(f"{names[stack[-1]]}_end")
                parents.append(stack[-1])
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif t == "{":
                if pending is None:
                    raise InputFormatError(f"{source}: '{{' without a joint before it.")
                stack.append(pending)
                pending = None
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                offsets[stack[-1]] = [float(v) for v in tokens[i + 1 : i + 4]]
                i += 4
            elif t == "CHANNELS":
                n = int(tokens[i + 1])
                channels[stack[-1]] = tokens[i + 2 : i + 2 + n]
                i += 2 + n
            else:
                raise InputFormatError(f"{source}: unexpected token {t!r} in the HIERARCHY.")
    except (IndexError, ValueError) as exc:
        raise InputFormatError(f"{source}: malformed HIERARCHY ({exc}).") from exc
    if not names or stack:
        raise InputFormatError(f"{source}: the HIERARCHY has no joints or unbalanced braces.")

    lines = body.replace("\r", "\n").split("\n")
    n_frames = frame_time = None
    k = 0
    while k < len(lines) and (n_frames is None or frame_time is None):
        line = lines[k].strip()
        if line.startswith("Frames:"):
            n_frames = int(line.split(":")[1])
        elif line.startswith("Frame Time:"):
            frame_time = float(line.split(":")[1])
        elif line:
            break
        k += 1
    if n_frames is None or frame_time is None:
        raise InputFormatError(f"{source}: the MOTION section lacks 'Frames:' or 'Frame Time:'.")
    n_ch = sum(len(c) for c in channels)
    try:
        values = np.array(" ".join(lines[k:]).split(), dtype=np.float64)
    except ValueError as exc:
        raise InputFormatError(f"{source}: non-numeric motion data ({exc}).") from exc
    if n_ch == 0 or values.size < n_ch:
        raise InputFormatError(f"{source}: no motion data.")
    got = values.size // n_ch
    if got < n_frames:  # a truncated file: keep the complete frames, say so via motion's length
        n_frames = got
    motion = values[: n_frames * n_ch].reshape(n_frames, n_ch)
    start = np.cumsum([0] + [len(c) for c in channels[:-1]]).astype(np.int64)
    return BvhData(
        names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=channels,
        channel_start=start,
        motion=motion,
        frame_time=frame_time,
    )


def bvh_local_transforms(data: BvhData) -> tuple[np.ndarray, np.ndarray]:
    """Per joint local rotations (F, N, 3, 3) and translations (F, N, 3) in file units.

    Rotation channels compose in file order as intrinsic rotations (``Zrotation Xrotation
    Yrotation`` -> Rz @ Rx @ Ry), the BVH convention; position channels add to OFFSET.
    """
    F, N = data.motion.shape[0], len(data.names)
    rot = np.broadcast_to(np.eye(3), (F, N, 3, 3)).copy()
    trans = np.broadcast_to(data.offsets, (F, N, 3)).copy()
    for j, chans in enumerate(data.channels):
        axes, cols = "", []
        for c, name in enumerate(chans):
            col = data.channel_start[j] + c
            kind = name[1:].lower()
            if kind == "rotation":
                axes += name[0].upper()
                cols.append(col)
            elif kind == "position":
                trans[:, j, "XYZ".index(name[0].upper())] += data.motion[:, col]
            else:
                raise InputFormatError(f"BVH joint {data.names[j]}: unknown channel {name!r}.")
        if axes:
            rot[:, j] = Rotation.from_euler(axes, data.motion[:, cols], degrees=True).as_matrix()
    return rot, trans


def forward_positions(parents: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """World positions (F, N, 3) from local rotations (F, N, 3, 3) and translations (F, N, 3)."""
    F, N = trans.shape[:2]
    g = np.empty_like(rot)
    pos = np.empty_like(trans)
    for j in range(N):
        p = parents[j]
        if p < 0:
            g[:, j], pos[:, j] = rot[:, j], trans[:, j]
        else:
            g[:, j] = g[:, p] @ rot[:, j]
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", g[:, p], trans[:, j])
    return pos


def guess_unit(positions: np.ndarray) -> str:
    """Unit of a human skeleton from its first frame's size (standing or T-posed, 1.4-2 m)."""
    size = float(np.max(np.ptp(positions[0], axis=0)))
    if size < 4.0:
        return "m"
    if size < 45.0:
        return "cmu"  # Acclaim units, e.g. amc2bvh output: 1.7 m is about 30
    if size < 90.0:
        return "inch"
    if size < 400.0:
        return "cm"
    return "mm"


def leading_jump_frames(positions: np.ndarray, unit_m: float = 1.0, max_frames: int = 12) -> int:
    """How many frames at the start are a pasted-in pose and its settling (cgspeed's T-pose).

    cgspeed's files start with a T-pose frame, and the next few frames swing the arms down at
    tens of m/s (a retarget filter settling); real mocap at 60-120 fps moves a joint a few cm
    per frame. Counts the leading frames whose largest joint step to the next frame is over
    6x the clip's median step and over 5 cm (a median, so that a short excerpt whose few first
    frames are a large share still works). positions (F, N, 3) in file units.
    """
    if len(positions) < 3:
        return 0
    step = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(axis=-1) * unit_m
    limit = max(6.0 * float(np.median(step)), 0.05)
    n = 0
    while n < min(max_frames, len(step)) and step[n] > limit:
        n += 1
    return n


def load_bvh(
    path: str | Path,
    fps: float | None = None,
    unit: str = "auto",
    up: str = "y",
    drop_first: int | str = "auto",
) -> SourceMotion:
    """Load a BVH file (plain or .gz) as joint world positions in metres.

    fps: the true frame rate (None: trust the header's Frame Time). unit: "m", "cm", "mm",
    "inch", "cmu" or "auto" (from the skeleton's size). up: the file's up axis ("y" or "z").
    drop_first: frames to drop at the start (an added T-pose); "auto" drops what
    :func:`leading_jump_frames` finds; "auto+1" drops at least one frame (a file known to start
    with a T-pose).
    """
    data = parse_bvh(read_text(path), source=str(path))
    rot, trans = bvh_local_transforms(data)
    pos = forward_positions(data.parents, rot, trans)
    if unit == "auto":
        unit = guess_unit(pos)
    if unit not in UNIT_TO_M:
        raise InputFormatError(f"Unknown length unit {unit!r}; use one of {sorted(UNIT_TO_M)} or 'auto'.")
    if drop_first in ("auto", "auto+1"):
        drop_first = max(leading_jump_frames(pos, UNIT_TO_M[unit]), int(drop_first == "auto+1"))
    drop = int(drop_first)
    if drop >= len(pos):
        raise InputFormatError(f"{path}: only {len(pos)} frames, nothing left after dropping {drop}.")
    header_fps = 1.0 / data.frame_time if data.frame_time > 0 else float("nan")
    true_fps = float(fps) if fps else header_fps
    if not np.isfinite(true_fps) or true_fps <= 0:
        raise InputFormatError(f"{path}: the header's Frame Time is {data.frame_time}; pass fps=.")
    return SourceMotion(
        positions=pos[drop:] * UNIT_TO_M[unit],
        names=data.names,
        parents=data.parents,
        fps=true_fps,
        up=up,
        meta={
            "path": str(path),
            "format": "bvh",
            "unit": unit,
            "header_fps": header_fps,
            "dropped_frames": drop,
        },
    )
