"""Synthetic motion clips for tests and benchmarks (no mocap files needed).

Gait-like sinusoids on hips, knees, arms and spine, small band-limited noise on every joint, and
a pelvis that walks a curved path at a chosen speed (speed 0: in place). Feet are not locked to
the floor; this is motion for exercising the simulation, not for training a model.
"""

from __future__ import annotations

import numpy as np

from core import default_body
from core.geometry import axis_angle_to_matrix, rot_x, rot_y, rot_z

from .cameras import band_noise
from .motion import Motion


def rest_skeleton() -> np.ndarray:
    """Default rest joints (22, 3) in S: core.default_body's (the bundled asset)."""
    return default_body.default_rest_joints()[:22].copy()


def upright_facing(heading: np.ndarray | float) -> np.ndarray:
    """R_hw of an upright body facing W's horizontal direction (sin h, 0, cos h) -> (..., 3, 3).

    heading 0 faces +Z (away from a frame-0 camera); R_x(180 deg) (DESIGN.md) is heading pi.
    """
    return rot_y(np.asarray(heading, dtype=np.float64) + np.pi) @ rot_x(np.pi)


def synthetic_motion(
    num_frames: int,
    rng: np.random.Generator,
    speed: float = 1.3,
    turn_rate: float = 0.0,
    body_scale: float = 1.0,
    kind: str = "walking",
    noise_deg: float = 3.0,
    fps: float = 30.0,
) -> Motion:
    """A smooth gait-like clip: ``speed`` m/s along a path turning ``turn_rate`` rad/s, in W."""
    t = np.arange(num_frames) / fps
    freq = 0.9 + 0.35 * speed if speed > 0 else rng.uniform(0.3, 1.0)  # strides per second
    amp = np.clip(0.25 + 0.15 * speed, 0.2, 0.8) if speed > 0 else 0.15
    phase = 2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi)
    s = np.sin(phase)
    J = 22
    rot = np.repeat(np.eye(3)[None, None], num_frames, axis=0).repeat(J, axis=1)
    rot[:, 1] = rot_x(-amp * s)  # left hip: flexion brings the leg forward
    rot[:, 2] = rot_x(amp * s)
    rot[:, 4] = rot_x(amp * 1.2 * (1 + np.cos(phase)) / 2)  # knees bend backward
    rot[:, 5] = rot_x(amp * 1.2 * (1 - np.cos(phase)) / 2)
    rot[:, 16] = rot_z(np.full(num_frames, -1.2)) @ rot_x(amp * 0.8 * s)  # arms down, swinging
    rot[:, 17] = rot_z(np.full(num_frames, 1.2)) @ rot_x(-amp * 0.8 * s)
    rot[:, 18] = rot_y(np.full(num_frames, -0.3))
    rot[:, 19] = rot_y(np.full(num_frames, 0.3))
    rot[:, 3] = rot_y(0.1 * s)
    wiggle = band_noise(rng, (num_frames, J, 3), 6.0) * np.deg2rad(noise_deg)
    rot[:, 1:] = rot[:, 1:] @ axis_angle_to_matrix(wiggle[:, 1:])

    heading = rng.uniform(-np.pi, np.pi) + turn_rate * t
    rest = rest_skeleton() * body_scale
    # pelvis height over the floor: pelvis to foot joints plus the foot joints' height over the sole
    leg = float(rest[0, 1] - min(rest[10, 1], rest[11, 1])) + 0.02 * body_scale
    step = speed / fps * np.stack([np.sin(heading), np.zeros_like(t), np.cos(heading)], -1)
    pelvis = np.concatenate([np.zeros((1, 3)), np.cumsum(step[:-1], axis=0)], axis=0)
    pelvis += np.array([rng.uniform(-1, 1), 0.0, rng.uniform(-1, 1)])
    pelvis[:, 1] = -leg + 0.02 * np.cos(2 * phase) * (speed > 0)  # Y down: the body is above y = 0
    rot[:, 0] = upright_facing(heading) @ rot_y(0.05 * s)
    return Motion(rot, pelvis, rest, float(body_scale), fps, {"kind": kind, "name": f"synthetic_{kind}"})


def synthetic_clips(rng: np.random.Generator, count: int = 8, num_frames: int = 180) -> list[Motion]:
    """A mix of walking, running, turning and in-place clips of varying length and body scale."""
    kinds = [("walking", 1.3, 0.0), ("running", 3.0, 0.0), ("walking", 1.0, 0.6), ("dance", 0.0, 0.0)]
    out = []
    for i in range(count):
        kind, speed, turn = kinds[i % len(kinds)]
        n = int(num_frames * rng.uniform(0.5, 1.5))
        out.append(synthetic_motion(n, rng, speed * rng.uniform(0.8, 1.2), turn * rng.choice([-1, 1]),
                                    float(rng.uniform(0.9, 1.1)), kind))  # fmt: skip
    return out
