"""Camera motion from outside the video: a static camera, a phone-gyro CSV, an existing camera's
animation. Each returns a :class:`~.camera_motion.CameraMotion` in the same conventions.

Gyro CSV (header row required, comma separated; see :func:`from_gyro_csv`):

- ``frame,qw,qx,qy,qz`` -- the camera-to-world orientation of each video frame as a w-first
  quaternion, camera axes as C (X right, Y down, Z along the view); the world frame may be anything
  (only relative rotations are used).
- ``frame,wx,wy,wz`` -- angular velocity in rad/s about the camera's C axes over each frame
  (a gyroscope already rotated into camera axes); ``dR_t = exp(w_t / fps)``.
- ``frame,rx,ry,rz`` -- the relative rotation dR_t itself as an axis-angle vector (radians).
"""

from __future__ import annotations

import csv
import os

import numpy as np

from ..errors import InputFormatError
from ..geometry import axis_angle_to_matrix, project_to_so3, quat_to_matrix
from ..heading import body_angular_velocity
from .camera_motion import CameraMotion, static_motion


def static_camera(T: int, focal_px: float) -> CameraMotion:
    """The user says the camera did not move (tripod)."""
    return static_motion(T, focal_px, source="static")


def _pad_last(x: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """Per-pair values (T-1, ...) -> per-frame (T, ...): the last frame repeats the previous one
    (DESIGN.md), or is ``fill`` for a single frame."""
    if len(x) == 0:
        return np.asarray(fill)[None]
    return np.concatenate([x, x[-1:]], axis=0)


def from_camera_rotations(
    R_cam: np.ndarray, focal_px: float, positions: np.ndarray | None = None, source: str = "camera_track"
) -> CameraMotion:
    """An existing camera's animation: R_cam (T, 3, 3) camera-to-world in W (e.g. from
    core.frames.camera_blender_to_w), optional positions (T, 3) in W for the translation cue."""
    R = np.asarray(R_cam, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or len(R) == 0:
        raise InputFormatError(f"Camera rotations must have shape (T, 3, 3), got {R.shape}.")
    if not np.isfinite(R).all():
        raise InputFormatError("Camera rotations contain NaN or infinite values.")
    R = project_to_so3(R)
    T = len(R)
    dR = body_angular_velocity(R)
    tdir = np.zeros((T, 3))
    tval = np.zeros(T, bool)
    if positions is not None:
        c = np.asarray(positions, dtype=np.float64)
        if c.shape != (T, 3):
            raise InputFormatError(f"Camera positions must have shape ({T}, 3), got {c.shape}.")
        step = np.einsum("tji,tj->ti", R[:-1], c[1:] - c[:-1])
        n = np.linalg.norm(step, axis=1)
        ok = n > 1e-6
        d = np.where(ok[:, None], step / np.maximum(n, 1e-12)[:, None], 0.0)
        tdir, tval = _pad_last(d, np.zeros(3)), _pad_last(ok, np.array(False))
    moving = not np.allclose(dR, np.eye(3), atol=1e-9) or bool(tval.any())
    return CameraMotion(dR, tdir, tval.astype(bool), np.ones(T), not moving, float(focal_px), source)


MAX_GYRO_BYTES = 256 * 2**20
MAX_RATE_RAD_S = 100.0  # a phone gyroscope saturates near 35 rad/s (2000 deg/s)
MAX_ROTVEC_RAD = 2 * np.pi
MAX_FRAME_NUMBER = 2**31 - 1
_GYRO_KINDS = {"quat": ("qw", "qx", "qy", "qz"), "rate": ("wx", "wy", "wz"), "rotvec": ("rx", "ry", "rz")}


def _frame_number(text: str, path: str, row: int) -> int:
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise InputFormatError(
            f"Gyro CSV {path}, data row {row}: frame {text!r} is not a number; frames are video frame "
            "numbers 0, 1, 2 ..."
        ) from None
    if not (np.isfinite(x) and x == int(x) and 0 <= x <= MAX_FRAME_NUMBER):
        raise InputFormatError(
            f"Gyro CSV {path}, data row {row}: frame {text!r} is not a whole video frame number in "
            f"0..{MAX_FRAME_NUMBER}."
        )
    return int(x)


def read_gyro_csv(path: str | os.PathLike) -> tuple[str, np.ndarray, np.ndarray]:
    """Read and check a gyro CSV -> (kind 'quat' | 'rate' | 'rotvec', frames (N,), values (N, 3|4)).

    Every frame must be a whole number in 0..2^31-1 and appear once; every value finite; rates at
    most MAX_RATE_RAD_S rad/s, rotation vectors at most 2 pi rad, quaternions of non-zero length.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputFormatError(f"Gyro CSV not found: '{path}'.")
    if os.path.getsize(path) > MAX_GYRO_BYTES:
        raise InputFormatError(
            f"Gyro CSV {path} is {os.path.getsize(path) / 2**20:.0f} MiB, above the "
            f"{MAX_GYRO_BYTES // 2**20} MiB read; keep only the rows of the video's frames."
        )
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputFormatError(f"Gyro CSV {path} is not readable ({exc}).") from exc
    if not rows:
        raise InputFormatError(f"Gyro CSV {path} has no data rows.")
    cols = {k.strip().lower(): k for k in rows[0] if k is not None}
    kind = next((k for k, names in _GYRO_KINDS.items() if all(n in cols for n in names)), None)
    if "frame" not in cols or kind is None:
        raise InputFormatError(
            f"Gyro CSV {path}: header must have 'frame' and one of qw,qx,qy,qz | wx,wy,wz | rx,ry,rz; "
            f"found {list(rows[0])}."
        )
    frames = np.array([_frame_number(r[cols["frame"]], path, i + 1) for i, r in enumerate(rows)], np.int64)
    try:
        vals = np.array([[float(r[cols[n]]) for n in _GYRO_KINDS[kind]] for r in rows])
    except (TypeError, ValueError) as exc:
        raise InputFormatError(f"Gyro CSV {path}: a value is not a number ({exc}).") from exc
    if not np.isfinite(vals).all():
        bad = int(np.flatnonzero(~np.isfinite(vals).all(axis=1))[0]) + 1
        raise InputFormatError(f"Gyro CSV {path}, data row {bad}: a value is NaN or infinite.")
    if len(np.unique(frames)) != len(frames):
        raise InputFormatError(f"Gyro CSV {path}: a frame number appears more than once.")
    big = np.abs(vals).max(axis=1)
    size = np.where(big > 1e100, big, np.linalg.norm(np.where(big[:, None] > 1e100, 0.0, vals), axis=1))
    if kind == "rate" and size.max() > MAX_RATE_RAD_S:
        row = int(np.argmax(size)) + 1
        raise InputFormatError(
            f"Gyro CSV {path}, data row {row}: a rotation rate of {size.max():.3g} rad/s is beyond any "
            f"gyroscope (at most {MAX_RATE_RAD_S:g} rad/s); rates are radians per second."
        )
    if kind == "rotvec" and size.max() > MAX_ROTVEC_RAD:
        raise InputFormatError(
            f"Gyro CSV {path}, data row {int(np.argmax(size)) + 1}: a per-frame rotation of {size.max():.3g} rad "
            f"(at most 2 pi); rotation vectors are radians."
        )
    if kind == "quat" and (size.min() < 1e-9 or size.max() > 1e6):
        raise InputFormatError(f"Gyro CSV {path}: a quaternion has zero (or absurd) length.")
    return kind, frames, vals


def from_gyro_csv(
    path: str | os.PathLike, T: int, fps: float, focal_px: float, first_frame: int = 0
) -> CameraMotion:
    """Read a gyro CSV (module docstring, :func:`read_gyro_csv`) for video frames first_frame .. first_frame+T-1."""
    path = os.fspath(path)
    kind, frames, vals = read_gyro_csv(path)
    lookup = {f: i for i, f in enumerate(frames)}
    wanted = np.arange(first_frame, first_frame + T)
    missing = [int(f) for f in wanted if f not in lookup]
    if missing:
        raise InputFormatError(
            f"Gyro CSV {path} has no row for frames {missing[:5]}{'...' if len(missing) > 5 else ''}; "
            f"it must cover frames {first_frame}..{first_frame + T - 1}."
        )
    v = vals[[lookup[int(f)] for f in wanted]]
    if not np.isfinite(v).all():
        raise InputFormatError(f"Gyro CSV {path} contains NaN or infinite values.")
    if kind == "quat":
        if (np.linalg.norm(v, axis=1) < 1e-9).any():
            raise InputFormatError(f"Gyro CSV {path}: a quaternion has zero length.")
        out = from_camera_rotations(quat_to_matrix(v), focal_px, source="gyro_csv")
        return out
    dR = axis_angle_to_matrix(v / float(fps) if kind == "rate" else v)
    moving = not np.allclose(dR, np.eye(3), atol=1e-9)
    return CameraMotion(
        dR, np.zeros((T, 3)), np.zeros(T, bool), np.ones(T), not moving, float(focal_px), "gyro_csv"
    )
