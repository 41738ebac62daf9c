"""Motion augmentation before simulation: a window cut at a new speed, mirroring, body scale and
heading. Each takes and returns a :class:`Motion` (T frames at 30 Hz)."""

from __future__ import annotations

import numpy as np

from watch_blender.core.geometry import (
    matrix_to_quat,
    quat_continuous,
    quat_to_matrix,
    resample_linear,
    resample_rotations,
    rot_y,
    slerp_quat,
)
from watch_blender.core.skeleton import MIRROR_INDEX, NUM_BODY_JOINTS

from .config import SimConfig
from .motion import Motion, MotionClip, clip_fps

# Reflection of X, in S (the body's left) and in W (right): both frames mirror across their YZ plane.
MIRROR = np.diag([-1.0, 1.0, 1.0])
_MIRROR_SIGN = np.outer(np.diag(MIRROR), np.diag(MIRROR))  # F R F flips the signs of these entries
_MIRROR_BODY = MIRROR_INDEX[:NUM_BODY_JOINTS]


def clip_quaternions(clip: MotionClip) -> np.ndarray:
    """Hemisphere-continuous w-first quaternions of a clip's body rotations (T, 22, 4)."""
    return quat_continuous(matrix_to_quat(np.asarray(clip.local_rot)[:, :NUM_BODY_JOINTS]), axis=0)


def cut_window(
    clip: MotionClip,
    start: float,
    length: int,
    speed: float = 1.0,
    fps: float = 30.0,
    quats: np.ndarray | None = None,
) -> Motion:
    """Frames ``start + k * step`` (k < length, in the clip's frames) with step = speed * clip_fps / fps.

    Rotations are slerped (as core.geometry.resample_rotations does; ``quats`` from
    :func:`clip_quaternions` saves converting them per window) and the pelvis is interpolated
    linearly; integer times are copied exactly. The caller keeps ``start + (length - 1) * step <= T - 1``.
    """
    step = speed * clip_fps(clip) / fps
    rest = np.asarray(clip.rest_joints, dtype=np.float64)[:NUM_BODY_JOINTS]
    meta = dict(getattr(clip, "meta", None) or {})
    if abs(step - 1.0) < 1e-12 and float(start).is_integer():
        s = int(start)
        rot = np.asarray(clip.local_rot[s : s + length, :NUM_BODY_JOINTS], dtype=np.float64)
        pel = np.asarray(clip.pelvis_w[s : s + length], dtype=np.float64)
        return Motion(rot, pel, rest, float(clip.body_scale), fps, dict(meta, speed=speed))
    t = start + step * np.arange(length)
    lo = int(np.floor(t[0]))
    hi = min(int(np.ceil(t[-1])) + 1, len(clip.pelvis_w))
    src = np.arange(lo, hi, dtype=np.float64)
    if quats is None:
        rot = resample_rotations(np.asarray(clip.local_rot[lo:hi, :NUM_BODY_JOINTS]), src, t)
    else:  # the same slerp on cached quaternions, without scipy's per-call conversions
        q = quats[lo:hi]
        i = np.clip(np.floor(t).astype(np.int64) - lo, 0, max(hi - lo - 2, 0))
        j = np.minimum(i + 1, hi - lo - 1)
        w = np.clip(t - lo - i, 0.0, 1.0)
        rot = quat_to_matrix(slerp_quat(q[i], q[j], np.broadcast_to(w[:, None], (len(t), q.shape[1]))))
    pel = resample_linear(np.asarray(clip.pelvis_w[lo:hi]), src, t)
    return Motion(rot, pel, rest, float(clip.body_scale), fps, dict(meta, speed=speed))


def sample_cut(
    clip: MotionClip,
    num_frames: int,
    rng: np.random.Generator,
    length: int,
    cfg: SimConfig,
    quats: np.ndarray | None = None,
) -> Motion:
    """A random window of at most ``length`` frames from a clip of ``num_frames``, maybe at a new speed."""
    speed = 1.0
    if cfg.p_speed > 0 and rng.random() < cfg.p_speed:
        lo, hi = np.log(cfg.speed_range[0]), np.log(cfg.speed_range[1])
        speed = float(np.exp(rng.uniform(lo, hi)))
    step = speed * clip_fps(clip) / cfg.fps
    n = min(length, int(np.floor((num_frames - 1) / step + 1e-9)) + 1)
    slack = (num_frames - 1) - (n - 1) * step
    if abs(step - 1.0) < 1e-12:
        start: float = float(rng.integers(0, int(round(slack)) + 1))
    else:
        start = float(rng.uniform(0.0, max(slack, 0.0)))
    return cut_window(clip, start, n, speed, cfg.fps, quats)


def mirror_motion(m: Motion) -> Motion:
    """Left/right mirror: reflect X in S and in W and swap left and right joints.

    A rotation R becomes F R F (F = diag(-1, 1, 1)), a point p becomes F p; FK of the result
    equals F times the original joints with left and right exchanged.
    """
    rot = m.local_rot[:, _MIRROR_BODY] * _MIRROR_SIGN
    rest = m.rest_joints[_MIRROR_BODY] @ MIRROR
    return Motion(rot, m.pelvis_w @ MIRROR, rest, m.body_scale, m.fps, dict(m.meta, mirrored=True))


def scale_body(m: Motion, factor: float) -> Motion:
    """A bigger or smaller person: rest joints, pelvis path and body_scale times ``factor``.

    The pelvis path scales about W's origin, so the floor (y = 0) stays where it is.
    """
    return Motion(
        m.local_rot, m.pelvis_w * factor, m.rest_joints * factor, m.body_scale * factor, m.fps, m.meta
    )


def rotate_heading(m: Motion, angle: float) -> Motion:
    """Turn the whole motion about W's vertical (Y) axis through the origin by ``angle`` radians."""
    Ry = rot_y(angle)
    rot = m.local_rot.copy()
    rot[:, 0] = Ry @ rot[:, 0]
    return Motion(rot, m.pelvis_w @ Ry.T, m.rest_joints, m.body_scale, m.fps, m.meta)


def augment_motion(m: Motion, rng: np.random.Generator, cfg: SimConfig) -> Motion:
    """Mirror (p_mirror), scale (scale_range) and turn (random_heading) a motion, in that order."""
    if cfg.p_mirror > 0 and rng.random() < cfg.p_mirror:
        m = mirror_motion(m)
    lo, hi = cfg.scale_range
    if hi > lo or lo != 1.0:
        m = scale_body(m, float(rng.uniform(lo, hi)))
    if cfg.random_heading:
        m = rotate_heading(m, float(rng.uniform(-np.pi, np.pi)))
    return m
