"""Keypoints a user already has (another detector), read into the 21-point layout.

Accepted files (pixels of the original frame, origin top-left; confidence in 0..1, 0 = missing):

- ``.npz`` with ``keypoints`` shaped (T, 17|21, 3) for one person or (T, P, 17|21, 3) for up to P
  people (rows of zeros for absent people), and optionally ``frame_index`` (T,) video frame
  numbers (default 0..T-1).
- ``.json``, either COCO results -- a list of ``{"image_id" | "frame": int, "keypoints": [51
  numbers], ...}``, one entry per person and frame -- or ``{"frames": [{"frame": int,
  "keypoints": [...]} | {"frame": int, "people": [{"keypoints": [...]}, ...]}]}``. Keypoints may be
  a flat list of 51 (or 63) numbers or a list of 17 (or 21) [x, y, conf] triples.

COCO-17 input gets heels and toes with confidence 0 (unknown).
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..errors import InputFormatError
from ..npz_limits import KEYPOINT_SPECS, check_npz


def to_21(kp: np.ndarray, source: str = "keypoints") -> np.ndarray:
    """(..., 17 | 21, 3) -> (..., 21, 3), heels and toes missing for COCO-17."""
    kp = np.asarray(kp, dtype=np.float64)
    if kp.shape[-1] != 3 or kp.shape[-2] not in (17, 21):
        raise InputFormatError(
            f"{source}: keypoints must have shape (..., 17, 3) or (..., 21, 3) as (x, y, conf); got {kp.shape}."
        )
    if not np.isfinite(kp).all():
        raise InputFormatError(
            f"{source}: keypoints contain NaN or infinite values; use conf 0 for missing points."
        )
    if kp.shape[-2] == 17:
        kp = np.concatenate([kp, np.zeros(kp.shape[:-2] + (4, 3))], axis=-2)
    kp[..., 2] = np.clip(kp[..., 2], 0.0, 1.0)
    kp[kp[..., 2] <= 0] = 0.0
    return kp


MAX_JSON_BYTES = 512 * 2**20
MAX_PEOPLE = 64  # per frame
MAX_PIXELS = 1e6  # |x|, |y|: no video is a million pixels wide (sides are at most 16384)
MAX_FRAME_NUMBER = 2**31 - 1


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _person(e, source: str, where: str) -> np.ndarray:
    """One person's keypoints from JSON: 51 | 63 numbers, or 17 | 21 [x, y, conf] triples."""
    if not isinstance(e, list):
        raise InputFormatError(
            f"{source}, {where}: 'keypoints' must be a list of numbers or of [x, y, conf] triples, "
            f"got {type(e).__name__}."
        )
    if e and all(isinstance(t, list) for t in e):
        if len(e) not in (17, 21):
            raise InputFormatError(
                f"{source}, {where}: {len(e)} keypoints; expected 17 (COCO) or 21 triples."
            )
        bad = next((i for i, t in enumerate(e) if len(t) != 3), None)
        if bad is not None:
            raise InputFormatError(
                f"{source}, {where}: keypoint {bad} has {len(e[bad])} values; each must be [x, y, conf]."
            )
        flat = [v for t in e for v in t]
    else:
        if len(e) not in (51, 63):
            raise InputFormatError(
                f"{source}, {where}: a flat keypoint list must have 51 or 63 numbers, got {len(e)}."
            )
        flat = e
    bad = next((v for v in flat if not _is_number(v)), "ok")
    if bad != "ok":
        raise InputFormatError(
            f"{source}, {where}: keypoint values must be numbers, got {type(bad).__name__} {bad!r} "
            "(use conf 0 for a missing point)."
        )
    k = np.asarray(flat, dtype=np.float64).reshape(-1, 3)
    return _checked(k, source, where)


def _checked(k: np.ndarray, source: str, where: str = "keypoints") -> np.ndarray:
    if not np.isfinite(k).all():
        raise InputFormatError(
            f"{source}, {where}: keypoints contain NaN or infinite values; use conf 0 for missing points."
        )
    if np.abs(k[..., :2]).max(initial=0.0) > MAX_PIXELS:
        raise InputFormatError(
            f"{source}, {where}: keypoint coordinates up to {np.abs(k[..., :2]).max():.3g}; they must be "
            f"pixels of the video frame (at most {MAX_PIXELS:.0g} from its corner)."
        )
    return to_21(k, source)


def _frame_of(e: dict, source: str, i: int) -> int:
    f = e.get("frame", e.get("image_id"))
    if isinstance(f, float) and np.isfinite(f) and f == int(f):
        f = int(f)
    if not isinstance(f, int) or isinstance(f, bool) or not (0 <= f <= MAX_FRAME_NUMBER):
        raise InputFormatError(
            f"{source}, entry {i}: 'frame' (or 'image_id') must be a video frame number in "
            f"0..{MAX_FRAME_NUMBER}, got {f!r}."
        )
    return f


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _from_json(path: str) -> dict[int, np.ndarray]:
    if os.path.getsize(path) > MAX_JSON_BYTES:
        raise InputFormatError(
            f"Keypoint file {path} is {os.path.getsize(path) / 2**20:.0f} MiB, above the {MAX_JSON_BYTES // 2**20} "
            "MiB read; use the .npz form for long videos."
        )
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh, parse_constant=_reject_constant)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputFormatError(f"Keypoint file {path} is not readable JSON ({exc}).") from exc
    shape_hint = (
        f"Keypoint file {path}: expected a COCO results list or {{'frames': [...]}} with 'frame' and "
        "'keypoints' per entry"
    )
    if isinstance(data, dict) and isinstance(data.get("frames"), list):
        entries = data["frames"]
    elif isinstance(data, list):
        entries = data
    else:
        raise InputFormatError(f"{shape_hint}; got {type(data).__name__}.")
    per_frame: dict[int, list] = {}
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise InputFormatError(f"{shape_hint}; entry {i} is {type(e).__name__}, not an object.")
        frame = _frame_of(e, path, i)
        if "people" in e and isinstance(data, dict):
            people = e["people"]
            if not isinstance(people, list) or not all(
                isinstance(p, dict) and "keypoints" in p for p in people
            ):
                raise InputFormatError(
                    f"{shape_hint}; entry {i}: 'people' must be a list of {{'keypoints': ...}}."
                )
            kps = [p["keypoints"] for p in people]
        elif "keypoints" in e:
            kps = [e["keypoints"]]
        else:
            raise InputFormatError(f"{shape_hint}; entry {i} has no 'keypoints'.")
        got = per_frame.setdefault(frame, [])
        got.extend(_person(k, path, f"frame {frame}") for k in kps)
        if len(got) > MAX_PEOPLE:
            raise InputFormatError(f"{path}, frame {frame}: more than {MAX_PEOPLE} people.")
    return {f: np.stack(v) if v else np.zeros((0, 21, 3)) for f, v in per_frame.items()}


def _from_npz(path: str) -> dict[int, np.ndarray]:
    check_npz(path, KEYPOINT_SPECS, InputFormatError, what="keypoint file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "keypoints" not in z.files:
                raise InputFormatError(f"Keypoint file {path} has no 'keypoints' array (found {z.files}).")
            kp_raw = z["keypoints"]
            if kp_raw.ndim == 4 and kp_raw.shape[1] > MAX_PEOPLE:
                raise InputFormatError(
                    f"{path}: 'keypoints' has {kp_raw.shape[1]} people; at most {MAX_PEOPLE}."
                )
            kp = np.asarray(kp_raw, dtype=np.float64)
            frames = np.asarray(z["frame_index"]) if "frame_index" in z.files else np.arange(len(kp))
    except (OSError, ValueError) as exc:
        raise InputFormatError(f"Keypoint file {path} is not a readable .npz ({exc}).") from exc
    if kp.ndim == 3:
        kp = kp[:, None]
    if kp.ndim != 4:
        raise InputFormatError(f"{path}: 'keypoints' must be (T, K, 3) or (T, P, K, 3), got {kp.shape}.")
    if frames.shape != (len(kp),):
        raise InputFormatError(f"{path}: 'frame_index' has shape {frames.shape}, expected ({len(kp)},).")
    if frames.dtype.kind not in "iu" or (
        len(frames) and (frames.min() < 0 or frames.max() > MAX_FRAME_NUMBER)
    ):
        raise InputFormatError(
            f"{path}: 'frame_index' must be whole video frame numbers in 0..{MAX_FRAME_NUMBER}."
        )
    if len(np.unique(frames)) != len(frames):
        raise InputFormatError(f"{path}: 'frame_index' lists a frame more than once.")
    if kp.shape[-1] == 3 and kp.shape[-2] in (17, 21):
        kp = _checked(kp, path)
    else:
        kp = to_21(kp, path)
    out = {}
    for f, k in zip(frames.astype(int), kp):
        present = (k[..., 2] > 0).any(-1)
        out[int(f)] = k[present]
    return out


def load_keypoints(path: str | os.PathLike) -> dict[int, np.ndarray]:
    """Read a keypoint file -> {video frame index: (P, 21, 3) people in that frame}."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputFormatError(f"Keypoint file not found: '{path}'.")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npz":
        return _from_npz(path)
    if ext == ".json":
        return _from_json(path)
    raise InputFormatError(f"Keypoint file '{path}' must be .npz or .json (COCO-17 layout), not '{ext}'.")


def keypoints_for_frames(per_frame: dict[int, np.ndarray], frame_index: np.ndarray) -> list[np.ndarray]:
    """Per-frame people for the given video frames (frames not in the file have nobody)."""
    empty = np.zeros((0, 21, 3))
    return [per_frame.get(int(f), empty) for f in frame_index]
