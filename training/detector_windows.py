"""Detector-in-the-loop training windows: the add-on's own perception front end run on rendered
clips of training subjects (training.render.benchmark --split train), cut into windows of the
simulation's format (core.window_spec) with targets from the clips' ground truth.

The conditions are exactly what the add-on feeds the network (core.model.conditions on the cached
observations: detected keypoints and boxes, BlazePose's 3D landmarks, camera rotation and
translation cue from the pixels, the focal length the add-on guesses), so the network learns the
front end's real errors (swaps, the BlazePose hip bias, drift) instead of only the simulated ones.
The targets use that guessed focal length too: the decoder turns weak_cam back into a camera-space
translation through the same box feature at inference, so the target is the weak_cam that decodes
to the true translation.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from watch_blender.core.errors import InputFormatError
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.model.conditions import observations_to_conditions
from watch_blender.core.result import Result, load_result
from watch_blender.core.skeleton import forward_kinematics

from .observation_cache import observe_clip
from .render.benchmark import load_index
from .render.clip_truth import truth_at_net_rate
from .simulation.cameras import CameraTrack, Intrinsics, anchor_of, reanchor_points, reanchor_rotations
from .simulation.config import SimConfig
from .simulation.motion import Motion
from .simulation.observations import project_keypoints
from .simulation.targets import build_targets
from .simulation.windows import pack_window


@dataclass
class DetectorClip:
    """One rendered clip at the network's 30 Hz: the front end's conditions and the truth.

    conditions {name: (N, ...)} float32; valid (N,) where the front end found the person; box (N, 3)
    pixels; focal_px the add-on's focal length; motion, track, true_intr the truth in the clip's W
    (training.render.clip_truth.truth_at_net_rate: the renderer's lens in true_intr).
    """

    name: str
    conditions: dict[str, np.ndarray]
    valid: np.ndarray
    box: np.ndarray
    focal_px: float
    image_size: np.ndarray
    motion: Motion
    track: CameraTrack
    true_intr: Intrinsics
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return len(self.valid)


def detector_clip(
    obs: dict[str, np.ndarray], truth: Result, name: str = "", meta: dict | None = None
) -> DetectorClip:
    """Cached front-end observations of a rendered clip (training.observation_cache.observe_clip) and
    its truth Result -> a DetectorClip at 30 Hz (the truth taken on the network's frames)."""
    conditions, valid, info = observations_to_conditions(obs)
    motion, track, true_intr = truth_at_net_rate(truth)
    n = min(len(valid), motion.num_frames)
    if n < 2:
        raise InputFormatError(f"The clip '{name}' has fewer than 2 frames at 30 Hz.")
    return DetectorClip(
        name=name,
        conditions={key: a[:n] for key, a in conditions.items()},
        valid=valid[:n],
        box=np.asarray(info["box"])[:n],
        focal_px=float(info["focal_px"]),
        image_size=np.asarray(info["image_size"], np.float64),
        motion=replace(motion, local_rot=motion.local_rot[:n], pelvis_w=motion.pelvis_w[:n]),
        track=replace(track, R=track.R[:n], c=track.c[:n]),
        true_intr=true_intr,
        meta=dict(meta or {}),
    )


def load_detector_clips(dirs: Sequence[str], log=print) -> list[DetectorClip]:
    """Every clip of the rendered folders ``dirs`` (each with an index.json) as a DetectorClip; the
    front end runs once per clip and its observations are cached in ``<dir>/observations/``.
    Clips where the front end finds nobody are left out (and logged)."""
    out = []
    for d in dirs:
        for clip in load_index(d):
            obs, _ = observe_clip(d, clip)
            if obs is None:
                log(f"{clip['name']}: the front end found nobody; left out")
                continue
            truth = load_result(os.path.join(d, clip["truth"]))
            out.append(detector_clip(obs, truth, clip["name"], clip))
    if not out:
        raise InputFormatError(
            f"No rendered clip with a person in {', '.join(dirs)}: render training-subject clips first "
            "(python -m training.render.benchmark --split train --out DIR)."
        )
    return out


def detector_window(
    clip: DetectorClip, rng: np.random.Generator, length: int, config: SimConfig | None = None
) -> dict[str, np.ndarray]:
    """A random window of ``length`` frames (fewer for a short clip, padded) from a DetectorClip ->
    the simulation's window dict (training.simulation.windows.pack_window), W re-anchored to
    the window's first camera as the simulation does."""
    cfg = config or SimConfig()
    N = clip.num_frames
    n = min(int(length), N)
    a = int(rng.integers(0, N - n + 1))
    s = slice(a, a + n)
    m, track = clip.motion, clip.track
    A, c0 = anchor_of(track.R[a], track.c[a])
    cam_R = reanchor_rotations(track.R[s], A)
    cam_t = reanchor_points(track.c[s], A, c0)
    local_rot = m.local_rot[s].copy()
    local_rot[:, 0] = reanchor_rotations(local_rot[:, 0], A)
    pelvis = reanchor_points(m.pelvis_w[s], A, c0)
    global_rot, joints = forward_kinematics(local_rot, m.rest_joints, pelvis)
    kp3d = keypoints_3d(global_rot, joints, m.body_scale)
    valid, box = clip.valid[s], clip.box[s]
    targets = build_targets(local_rot, pelvis, joints, cam_R, cam_t, box, valid, clip.focal_px,
                            clip.image_size, m.body_scale, cfg.fps, cfg.contact_speed)  # fmt: skip
    targets["kp2d_px"] = project_keypoints(kp3d, cam_R, cam_t, clip.true_intr)[..., :2]
    targets["box"] = np.where(valid[:, None], box, 0.0)
    conditions = {k: v[s] for k, v in clip.conditions.items()}
    extra = {"camera_kind": clip.meta.get("camera_kind", ""), "shaken": clip.meta.get("shaken", False)}
    return pack_window(conditions, targets, valid, int(length), clip.focal_px, clip.image_size,
                       m.rest_joints, cfg, extra)  # fmt: skip


class DetectorPool:
    """DetectorClips drawn in proportion to their length."""

    def __init__(self, clips: Sequence[DetectorClip]):
        if not clips:
            raise InputFormatError("A detector pool needs at least one clip.")
        self.clips = list(clips)
        frames = np.array([c.num_frames for c in self.clips], np.float64)
        self._cdf = np.cumsum(frames / frames.sum())

    def window(self, rng: np.random.Generator, length: int, config: SimConfig | None = None) -> dict:
        i = int(min(np.searchsorted(self._cdf, rng.random(), side="right"), len(self.clips) - 1))
        return detector_window(self.clips[i], rng, length, config)
