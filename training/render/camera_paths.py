"""Known camera trajectories in W (Y down, Z forward) for ground-truth rendering.

Each function returns ``(R_cam (T, 3, 3) camera-to-world, c (T, 3) camera centre)`` for T frames at
``fps``. Orientation is built as ``R_yaw(about Y) @ R_pitch(about X) @ R_roll(about Z)``, so a
positive pan rate turns the camera towards +X (its right) and frame 0 looks along +Z.
"""

from __future__ import annotations

import numpy as np

from watch_blender.core.geometry import rot_x, rot_y, rot_z


def _compose(
    yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(roll), np.asarray(c, np.float64)


def _time(T: int, fps: float) -> np.ndarray:
    return np.arange(T, dtype=np.float64) / float(fps)


def smooth_path(
    T: int,
    fps: float = 30.0,
    pan_deg_s: float = 0.0,
    tilt_deg_s: float = 0.0,
    roll_deg_s: float = 0.0,
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    shake_deg: float = 0.0,
    shake_m: float = 0.0,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    start_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Constant-rate pan/tilt/roll plus a constant velocity (in W) and handheld shake.

    ``start_deg`` is the initial (yaw, pitch, roll); negative pitch looks down. Shake is a sum of a few random sinusoids between 0.5 and 6 Hz with the given amplitude (degrees
    on each angle, metres on each axis), like a hand holding a phone.
    """
    t = _time(T, fps)
    rng = np.random.default_rng(seed)

    def shake(amp: float) -> np.ndarray:
        if amp == 0.0:
            return np.zeros_like(t)
        freqs = rng.uniform(0.5, 6.0, 4)
        phases = rng.uniform(0, 2 * np.pi, 4)
        weights = rng.uniform(0.5, 1.0, 4)
        s = (weights[:, None] * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None])).sum(0)
        return amp * s / weights.sum()

    d = np.deg2rad
    yaw = d(start_deg[0] + pan_deg_s * t + shake(shake_deg))
    pitch = d(start_deg[1] + tilt_deg_s * t + shake(shake_deg))
    roll = d(start_deg[2] + roll_deg_s * t + shake(shake_deg))
    c = np.asarray(start, np.float64) + t[:, None] * np.asarray(velocity_m_s, np.float64)
    c = c + np.stack([shake(shake_m), shake(shake_m), shake(shake_m)], -1)
    return _compose(yaw, pitch, roll, c)


def relative_rotations(R_cam: np.ndarray) -> np.ndarray:
    """Body-frame steps ``dR_t = R_t^T R_{t+1}`` (T-1, 3, 3) of a camera-to-world sequence."""
    R_cam = np.asarray(R_cam, np.float64)
    return np.einsum("tji,tjk->tik", R_cam[:-1], R_cam[1:])
