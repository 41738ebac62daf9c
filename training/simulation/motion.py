"""What the simulation takes in: a motion clip in W, and the window-sized motion cut from it.

A clip is anything with ``local_rot (T, 22, 3, 3)`` (joint 0 = R_hw, body S -> W; joints 1..21
local to their parent), ``pelvis_w (T, 3)`` in W (Y down, floor at y = 0, the body at negative y),
``rest_joints (22, 3)`` in S already scaled by ``body_scale``, ``body_scale`` (float) and
optionally ``fps`` (default 30) and ``meta`` (dict; ``meta['kind']`` weights the sampling).
training.mocap's ``Clip`` has this shape; :class:`Motion` is a plain one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from watch_blender.core.errors import InputFormatError
from watch_blender.core.skeleton import NUM_BODY_JOINTS


class MotionClip(Protocol):
    """The fields the simulation reads from a clip (training.mocap.Clip satisfies it)."""

    local_rot: np.ndarray
    pelvis_w: np.ndarray
    rest_joints: np.ndarray
    body_scale: float


@dataclass
class Motion:
    """A motion at the network's rate: local_rot (T, 22, 3, 3), pelvis_w (T, 3), rest_joints (22, 3)."""

    local_rot: np.ndarray
    pelvis_w: np.ndarray
    rest_joints: np.ndarray
    body_scale: float = 1.0
    fps: float = 30.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.pelvis_w.shape[0])


def clip_fps(clip: MotionClip) -> float:
    return float(getattr(clip, "fps", 30.0) or 30.0)


def clip_kind(clip: MotionClip) -> str:
    meta = getattr(clip, "meta", None) or {}
    return str(meta.get("kind", "other"))


def check_clip(clip: MotionClip) -> int:
    """Validate a clip's arrays and return its number of frames; raises InputFormatError."""
    name = (getattr(clip, "meta", None) or {}).get("name", type(clip).__name__)
    try:
        rot = np.asarray(clip.local_rot)
        pel = np.asarray(clip.pelvis_w)
        rest = np.asarray(clip.rest_joints)
        scale = float(clip.body_scale)
    except AttributeError as exc:
        raise InputFormatError(
            f"motion clip {name!r} lacks {exc.name!r}: a clip needs local_rot, pelvis_w, rest_joints and body_scale"
        ) from exc
    if rot.ndim != 4 or rot.shape[1] < NUM_BODY_JOINTS or rot.shape[2:] != (3, 3):
        raise InputFormatError(
            f"motion clip {name!r}: local_rot has shape {rot.shape}, expected (T, 22, 3, 3)"
        )
    if pel.shape != (rot.shape[0], 3):
        raise InputFormatError(
            f"motion clip {name!r}: pelvis_w has shape {pel.shape}, expected ({rot.shape[0]}, 3)"
        )
    if rest.ndim != 2 or rest.shape[0] < NUM_BODY_JOINTS or rest.shape[1] != 3:
        raise InputFormatError(f"motion clip {name!r}: rest_joints has shape {rest.shape}, expected (22, 3)")
    if not (np.isfinite(scale) and scale > 0):
        raise InputFormatError(f"motion clip {name!r}: body_scale {scale} must be a positive number")
    if clip_fps(clip) <= 0:
        raise InputFormatError(f"motion clip {name!r}: fps must be positive")
    return int(rot.shape[0])
