"""Training windows: pick a clip, cut and augment a window, film it with a simulated camera and
detector, and return the network's conditions, targets, ground truth and masks (core.window_spec).

``sample_window(clips, rng, length, config)`` is the entry point; it is deterministic in ``rng``.
Windows shorter than ``length`` (short clips) are padded by holding the last frame, with every
mask False on the padding.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from watch_blender.core import window_spec as spec
from watch_blender.core.cliff import bbox_feature, normalize_keypoints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.geometry import matrix_to_6d
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.skeleton import forward_kinematics

from .augment import augment_motion, clip_quaternions, sample_cut
from .cameras import (
    CAMERA_KIND_NAMES,
    CameraTrack,
    Intrinsics,
    anchor_of,
    reanchor_points,
    reanchor_rotations,
    sample_camera,
    sample_intrinsics,
)
from .config import SimConfig
from .motion import Motion, MotionClip, check_clip, clip_kind
from .observations import (
    angvel_6d,
    detect_keypoints,
    gyro_angvel,
    in_image,
    jitter_boxes,
    lm3d_cue,
    project_keypoints,
    simulated_flips,
    true_boxes,
    vo_direction,
)
from .targets import build_targets

_IDENTITY_6D = matrix_to_6d(np.eye(3))
# camera-space targets need the box; the rest is known from the mocap even when the person is out of view
_NEEDS_VIEW = {"weak_cam"}


class ClipPool:
    """Clips with sampling weights: each motion kind (meta['kind']) gets ``kind_weights[kind]``
    (default 1) of the probability, shared within the kind in proportion to clip length, so that
    minutes of dance do not drown walking and running."""

    def __init__(
        self, clips: Sequence[MotionClip], kind_weights: dict[str, float] | None = None, min_frames: int = 2
    ):
        frames = [check_clip(c) for c in clips]
        keep = [i for i, f in enumerate(frames) if f >= max(min_frames, 2)]
        if not keep:
            raise InputFormatError(
                f"no motion clip has at least {max(min_frames, 2)} frames ({len(clips)} given): pass longer clips"
            )
        self.clips = [clips[i] for i in keep]
        self.frames = np.array([frames[i] for i in keep])
        self.kinds = [clip_kind(c) for c in self.clips]
        kind_weights = kind_weights or {}
        totals: dict[str, int] = {}
        for k, f in zip(self.kinds, self.frames):
            totals[k] = totals.get(k, 0) + int(f)
        w = np.array([kind_weights.get(k, 1.0) * f / totals[k] for k, f in zip(self.kinds, self.frames)])
        if not np.all(np.isfinite(w)) or w.sum() <= 0:
            raise InputFormatError("clip kind weights must be finite and not all zero: check kind_weights")
        self.weights = w / w.sum()
        self._cdf = np.cumsum(self.weights)
        self._quats: dict[int, np.ndarray] = {}

    def quaternions(self, i: int) -> np.ndarray:
        """Clip i's body rotations as continuous quaternions (T, 22, 4), computed once."""
        q = self._quats.get(i)
        if q is None:
            q = self._quats[i] = clip_quaternions(self.clips[i])
        return q

    def __len__(self) -> int:
        return len(self.clips)

    def pick(self, rng: np.random.Generator) -> int:
        """Index of a random clip."""
        return int(
            min(np.searchsorted(self._cdf, rng.random() * self._cdf[-1], side="right"), len(self.clips) - 1)
        )

    def kind_probabilities(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for k, w in zip(self.kinds, self.weights):
            out[k] = out.get(k, 0.0) + float(w)
        return out


def _pad(a: np.ndarray, length: int, fill: np.ndarray | float | None = None) -> np.ndarray:
    """Pad axis 0 to ``length`` with ``fill`` (None: hold the last row)."""
    n = len(a)
    if n >= length:
        return a
    if fill is None:
        tail = np.repeat(a[-1:], length - n, axis=0)
    else:
        tail = np.broadcast_to(np.asarray(fill, dtype=a.dtype), (length - n,) + a.shape[1:])
    return np.concatenate([a, tail], axis=0)


def simulate_window(
    motion: Motion, rng: np.random.Generator, length: int | None = None, config: SimConfig | None = None
) -> dict[str, np.ndarray]:
    """Film one motion window (T frames at 30 Hz, W with the floor at y = 0) -> the window dict.

    Keys: exactly window_spec's CONDITIONS, OUTPUTS, GROUND_TRUTH, WINDOW_CONSTANTS and MASKS; with
    ``config.extra_info`` also 0-d ``camera_kind`` (index into CAMERA_KIND_NAMES), ``shaken``,
    ``speed`` and ``mirrored``. Per-frame arrays are ``(length,) + shape``; T < length is padded.
    """
    cfg = config or SimConfig()
    n = motion.num_frames
    length = n if length is None else int(length)
    if n < 1 or n > length:
        raise InputFormatError(f"a window needs 1..{length} frames of motion, got {n}")
    global_rot, joints = forward_kinematics(motion.local_rot, motion.rest_joints, motion.pelvis_w)
    kp3d = keypoints_3d(global_rot, joints, motion.body_scale)
    intr = sample_intrinsics(rng, cfg)
    track = sample_camera(motion.pelvis_w, intr, rng, cfg)

    # paper A.4 / DESIGN "Time": frame-0 camera at the origin with identity heading
    A, c0 = anchor_of(track.R[0], track.c[0])
    cam_R = reanchor_rotations(track.R, A)
    cam_t = reanchor_points(track.c, A, c0)
    local_rot = motion.local_rot.copy()
    local_rot[:, 0] = reanchor_rotations(local_rot[:, 0], A)
    pelvis = reanchor_points(motion.pelvis_w, A, c0)
    joints = reanchor_points(joints, A, c0)
    kp3d = reanchor_points(kp3d, A, c0)
    return _observe(local_rot, pelvis, joints, kp3d, motion, CameraTrack(track.kind, cam_R, cam_t, track.shaken),
                    intr, rng, length, cfg)  # fmt: skip


def film_motion(
    motion: Motion,
    track: CameraTrack,
    intr: Intrinsics,
    rng: np.random.Generator,
    config: SimConfig | None = None,
) -> dict[str, np.ndarray]:
    """Film a motion with a given camera through the simulation's detector, gyro and VO noise models.

    motion (T frames at 30 Hz) and track (T cameras) in the same W, used as they are (no
    re-anchoring); -> simulate_window's dict with length T. The rendered benchmark uses it to put
    the very motion and camera of a rendered clip through the simulation (the sim-to-real gap).
    """
    cfg = config or SimConfig()
    n = motion.num_frames
    if track.R.shape != (n, 3, 3) or track.c.shape != (n, 3):
        raise InputFormatError(f"the camera track must have {n} frames, like the motion")
    global_rot, joints = forward_kinematics(motion.local_rot, motion.rest_joints, motion.pelvis_w)
    kp3d = keypoints_3d(global_rot, joints, motion.body_scale)
    return _observe(motion.local_rot, motion.pelvis_w, joints, kp3d, motion, track, intr, rng, n, cfg)


def _observe(
    local_rot: np.ndarray,
    pelvis: np.ndarray,
    joints: np.ndarray,
    kp3d: np.ndarray,
    motion: Motion,
    track: CameraTrack,
    intr: Intrinsics,
    rng: np.random.Generator,
    length: int,
    cfg: SimConfig,
) -> dict[str, np.ndarray]:
    cam_R, cam_t = track.R, track.c
    proj = project_keypoints(kp3d, cam_R, cam_t, intr)
    uv = proj[..., :2]
    seen = in_image(proj, intr)
    box_true, box_ok = true_boxes(uv, seen)
    depth = np.einsum("ti,ti->t", cam_R[:, :, 2], pelvis - cam_t)
    visible = box_ok & (seen.sum(-1) >= cfg.min_visible_kp) & (depth > cfg.min_depth)
    box = np.where(visible[:, None], jitter_boxes(box_true, rng, cfg), 0.0)
    flipped = simulated_flips(local_rot[:, 0], cam_R, rng, cfg)
    kp_px, _ = detect_keypoints(uv, seen, box_true, intr, rng, cfg, flipped)

    targets = build_targets(local_rot, pelvis, joints, cam_R, cam_t, box, visible, intr.focal_px,
                            intr.image_size, motion.body_scale, cfg.fps, cfg.contact_speed)  # fmt: skip
    kp2d = np.where(
        visible[:, None, None], normalize_keypoints(kp_px, np.where(visible[:, None], box, 1.0)), 0.0
    )
    bbox = np.where(visible[:, None], bbox_feature(box, intr.focal_px, intr.image_size), 0.0)
    conditions = {
        "kp2d": kp2d,
        "bbox": bbox,
        "cam_angvel": angvel_6d(gyro_angvel(cam_R, rng, cfg)),
        "cam_vel": vo_direction(cam_t, cam_R, rng, cfg),
        "lm3d": lm3d_cue(kp3d, cam_R, visible, rng, cfg, flipped),
    }
    targets["kp2d_px"] = uv
    targets["box"] = box
    extra = {"camera_kind": track.kind, "shaken": track.shaken, "speed": motion.meta.get("speed", 1.0),
             "mirrored": motion.meta.get("mirrored", False)}  # fmt: skip
    return pack_window(conditions, targets, visible, length, intr.focal_px, intr.image_size,
                       motion.rest_joints, cfg, extra)  # fmt: skip


def pack_window(
    conditions: dict[str, np.ndarray],
    targets: dict[str, np.ndarray],
    visible: np.ndarray,
    length: int,
    focal_px: float,
    image_size: np.ndarray,
    rest_joints: np.ndarray,
    cfg: SimConfig,
    extra: dict,
) -> dict[str, np.ndarray]:
    """n frames of conditions (n, ...), targets (n, ...) and visibility (n,) -> the window dict of
    ``length`` >= n frames (padded; masks False on the padding). ``extra``: camera_kind (a name),
    shaken, speed, mirrored, kept when ``cfg.extra_info``."""
    n = len(visible)
    dtype = np.dtype(cfg.dtype)
    out: dict[str, np.ndarray] = {}
    for name, a in conditions.items():
        out[name] = _pad(a, length, _IDENTITY_6D if name == "cam_angvel" else 0.0).astype(dtype)
    for name in list(spec.OUTPUTS) + list(spec.GROUND_TRUTH):
        out[name] = _pad(targets[name], length).astype(dtype)
    out["focal_px"] = np.array([focal_px], dtype=dtype)
    out["image_size"] = np.asarray(image_size).astype(dtype)
    out["rest_joints"] = np.asarray(rest_joints[:22], dtype=dtype)

    real = _pad(np.ones(n, dtype=bool), length, False)
    valid = _pad(np.asarray(visible, bool), length, False)
    out["valid"] = valid
    for name in spec.OUTPUTS:
        out[f"{name}_mask"] = (valid if name in _NEEDS_VIEW else real).copy()
    if cfg.extra_info:
        kind = extra.get("camera_kind", "static")
        out["camera_kind"] = np.array(CAMERA_KIND_NAMES.index(kind) if kind in CAMERA_KIND_NAMES else -1,
                                      dtype=np.int64)  # fmt: skip
        out["shaken"] = np.array(bool(extra.get("shaken", False)))
        out["speed"] = np.array(extra.get("speed", 1.0), dtype=dtype)
        out["mirrored"] = np.array(bool(extra.get("mirrored", False)))
    return out


def sample_window(
    clips: Sequence[MotionClip] | ClipPool,
    rng: np.random.Generator,
    length: int = spec.WINDOW,
    config: SimConfig | None = None,
) -> dict[str, np.ndarray]:
    """One simulated training window from a random clip (see module doc); the same rng state
    gives the same window. Pass a :class:`ClipPool` to avoid re-weighting the clips per call."""
    cfg = config or SimConfig()
    pool = clips if isinstance(clips, ClipPool) else ClipPool(clips, cfg.kind_weights, cfg.min_clip_frames)
    i = pool.pick(rng)
    motion = sample_cut(pool.clips[i], int(pool.frames[i]), rng, length, cfg, pool.quaternions(i))
    motion = augment_motion(motion, rng, cfg)
    return simulate_window(motion, rng, length, cfg)


def window_for_seed(
    clips: Sequence[MotionClip] | ClipPool, seed: int | Sequence[int], length: int = spec.WINDOW,
    config: SimConfig | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """``sample_window`` with a fresh Generator from ``seed`` (an int or a tuple such as (run, index))."""
    return sample_window(clips, np.random.default_rng(seed), length, config)


def collate_windows(windows: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack windows of one length into a batch: every key gets a leading batch axis B."""
    if not windows:
        raise InputFormatError("collate_windows needs at least one window")
    keys = windows[0].keys()
    lengths = {len(w["valid"]) for w in windows}
    if len(lengths) != 1:
        raise InputFormatError(
            f"windows of different lengths {sorted(lengths)} cannot share a batch: sample one length"
        )
    return {k: np.stack([w[k] for w in windows]) for k in keys}


def window_keys() -> tuple[str, ...]:
    """Every array key of a window (camera_kind aside)."""
    return (
        tuple(spec.CONDITIONS) + tuple(spec.OUTPUTS) + tuple(spec.GROUND_TRUTH)
        + tuple(spec.WINDOW_CONSTANTS) + spec.MASKS
    )  # fmt: skip
