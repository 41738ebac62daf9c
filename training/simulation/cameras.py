"""Camera trajectories in W (Y down, floor at y = 0) that film a moving person, and intrinsics.

A track is ``R (T, 3, 3)`` camera-to-world in the OpenCV camera frame C (X right, Y down, Z along
the optical axis) and ``c (T, 3)`` the camera centre. Kinds: static (on a tripod), panning
(fixed centre, turning to keep the person in view), following (translating with the person's
smoothed path, behind, beside or ahead), orbiting (circling the person); any of them may get
handheld shake. :func:`reanchor` then moves the window so that the frame-0 camera has identity
heading and sits at the origin (paper A.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import lfilter

from watch_blender.core.frames import fov_to_focal, intrinsics_matrix
from watch_blender.core.geometry import axis_angle_to_matrix, rot_x, rot_y, rot_z
from watch_blender.core.heading import heading_of

from .config import SimConfig

DOWN = np.array([0.0, 1.0, 0.0])  # gravity in W


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera with square pixels and the principal point at the image centre."""

    focal_px: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        return intrinsics_matrix(self.focal_px, self.width, self.height)

    @property
    def image_size(self) -> np.ndarray:
        return np.array([self.width, self.height], dtype=np.float64)

    def half_fov_min(self) -> float:
        """Half the field of view across the image's shorter side (radians)."""
        return float(np.arctan(0.5 * min(self.width, self.height) / self.focal_px))


@dataclass(frozen=True)
class CameraTrack:
    kind: str
    R: np.ndarray  # (T, 3, 3) camera-to-W
    c: np.ndarray  # (T, 3) centre in W
    shaken: bool = False


def sample_intrinsics(rng: np.random.Generator, cfg: SimConfig) -> Intrinsics:
    """Random image size from ``cfg.image_sizes`` and focal length from ``cfg.fov_deg``.

    The field of view spans the image's longer side (horizontal for landscape), so a portrait
    video gets the same lens as a landscape one held upright.
    """
    w, h = cfg.image_sizes[int(rng.integers(len(cfg.image_sizes)))]
    fov = np.deg2rad(rng.uniform(*cfg.fov_deg))
    return Intrinsics(fov_to_focal(fov, max(w, h)), int(w), int(h))


def look_at(c: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-W rotations looking from c (..., 3) at target (..., 3), level (no roll) -> (..., 3, 3)."""
    f = np.asarray(target, dtype=np.float64) - np.asarray(c, dtype=np.float64)
    f = f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-9)
    r = np.cross(DOWN, f)
    n = np.linalg.norm(r, axis=-1, keepdims=True)
    # looking straight up or down: any right vector will do
    r = np.where(n > 1e-6, r / np.maximum(n, 1e-9), np.array([1.0, 0.0, 0.0]))
    d = np.cross(f, r)
    return np.stack([r, d, f], axis=-1)


def band_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma_frames: float) -> np.ndarray:
    """Unit-std noise along axis 0, low-passed by a Gaussian of ``sigma_frames``."""
    white = rng.standard_normal(shape)
    if sigma_frames <= 0 or shape[0] < 2:
        return white
    # unit std in expectation: white noise through a unit-sum kernel k has std sqrt(sum k^2)
    x = np.arange(-int(4 * sigma_frames + 0.5), int(4 * sigma_frames + 0.5) + 1)
    k = np.exp(-0.5 * (x / sigma_frames) ** 2)
    gain = np.sqrt(np.sum(k**2)) / np.sum(k)
    return gaussian_filter1d(white, sigma_frames, axis=0, mode="reflect") / gain


def ar1_noise(rng: np.random.Generator, shape: tuple[int, ...], frames: float) -> np.ndarray:
    """Unit-std noise along axis 0 whose autocorrelation at lag L is exp(-L / frames) (a stationary
    first-order autoregression; white for frames <= 0)."""
    white = rng.standard_normal(shape)
    if frames <= 0 or shape[0] < 2:
        return white
    phi = float(np.exp(-1.0 / frames))
    drive = white.copy()
    drive[1:] *= np.sqrt(1.0 - phi**2)  # the first sample is already at the stationary std
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def _horizontal(v: np.ndarray) -> np.ndarray:
    out = np.array(v, dtype=np.float64)
    out[..., 1] = 0.0
    return out


def _unit_azimuth(a: np.ndarray | float) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=-1)


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    return gaussian_filter1d(x, sigma, axis=0, mode="nearest") if len(x) > 1 and sigma > 0 else x.copy()


def _attitude(rng: np.random.Generator, cfg: SimConfig) -> np.ndarray:
    """Extra pitch and roll, applied in the camera frame after the look-at."""
    pitch = np.deg2rad(rng.uniform(-cfg.pitch_jitter_deg, cfg.pitch_jitter_deg))
    if rng.random() < cfg.p_big_roll:
        roll = np.deg2rad(rng.uniform(-20.0, 20.0))
    else:
        roll = np.deg2rad(rng.normal(0.0, cfg.roll_std_deg))
    return rot_x(pitch) @ rot_z(roll)


def _fit_distance(pelvis: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig) -> float:
    """A camera distance from ``distance_range``, pushed back so the path mostly fits the view."""
    centre = pelvis.mean(axis=0)
    extent = float(np.max(np.linalg.norm(_horizontal(pelvis - centre), axis=-1)))
    d = rng.uniform(*cfg.distance_range)
    d_fit = extent / np.tan(intr.half_fov_min()) * rng.uniform(0.6, 1.3)
    return float(min(max(d, d_fit), cfg.max_distance))


def static_camera(
    pelvis: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A camera on a tripod aimed near the middle of the person's path."""
    n = len(pelvis)
    centre = pelvis.mean(axis=0)
    d = _fit_distance(pelvis, intr, rng, cfg)
    c = centre + d * _unit_azimuth(rng.uniform(-np.pi, np.pi))
    c[1] = -rng.uniform(*cfg.height_range)
    aim = centre + rng.normal(0.0, 0.15, 3)
    R = look_at(c, aim) @ _attitude(rng, cfg)
    return CameraTrack("static", np.repeat(R[None], n, axis=0), np.repeat(c[None], n, axis=0))


def panning_camera(
    pelvis: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A fixed camera that turns after the person's smoothed, slightly late position."""
    n = len(pelvis)
    centre = pelvis.mean(axis=0)
    extent = float(np.max(np.linalg.norm(_horizontal(pelvis - centre), axis=-1)))
    d = min(rng.uniform(*cfg.distance_range) + extent, cfg.max_distance + extent)
    c = centre + d * _unit_azimuth(rng.uniform(-np.pi, np.pi))
    c[1] = -rng.uniform(*cfg.height_range)
    target = _smooth(pelvis, rng.uniform(3.0, 15.0))
    lag = int(rng.integers(0, 11))
    target = target[np.maximum(np.arange(n) - lag, 0)]
    target = target + band_noise(rng, (n, 3), rng.uniform(5.0, 15.0)) * rng.uniform(0.0, 0.15)
    R = look_at(c[None], target) @ _attitude(rng, cfg)
    return CameraTrack("panning", R, np.repeat(c[None], n, axis=0))


def _path_directions(path: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Unit horizontal direction of travel per frame (T, 3); a random one where the person stands."""
    n = len(path)
    vel = _horizontal(np.gradient(path, axis=0)) if n > 1 else np.zeros_like(path)
    total = _horizontal(path[-1] - path[0])
    if np.linalg.norm(total) > 0.3:
        fallback = total / np.linalg.norm(total)
    else:
        fallback = _unit_azimuth(rng.uniform(-np.pi, np.pi))
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    u = np.where(speed > 0.3 / 30.0, vel / np.maximum(speed, 1e-9), fallback)
    u = _smooth(u, 10.0)
    u = _horizontal(u)
    return u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)


def following_camera(
    pelvis: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A camera that walks with the person: behind, beside or ahead of the smoothed path."""
    path = _smooth(pelvis, rng.uniform(8.0, 25.0))
    u = _path_directions(_smooth(pelvis, 20.0), rng)
    side = [np.pi, np.pi / 2, -np.pi / 2, 0.0][int(rng.choice(4, p=[0.4, 0.25, 0.25, 0.1]))]
    side += rng.normal(0.0, 0.3)
    offset = (u @ rot_y(side).T) * rng.uniform(*cfg.follow_distance)
    c = path + offset
    c[:, 1] = -rng.uniform(*cfg.height_range)
    aim = path + rng.normal(0.0, 0.1, 3)
    R = look_at(c, aim) @ _attitude(rng, cfg)
    return CameraTrack("following", R, c)


def orbiting_camera(
    pelvis: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A camera circling the person's smoothed position at constant radius and angular speed."""
    n = len(pelvis)
    centre = _smooth(pelvis, 30.0)
    radius = rng.uniform(*cfg.orbit_radius)
    rate = np.deg2rad(rng.uniform(*cfg.orbit_speed_deg)) * rng.choice([-1.0, 1.0]) / cfg.fps
    az = rng.uniform(-np.pi, np.pi) + rate * np.arange(n)
    c = centre + radius * _unit_azimuth(az)
    c[:, 1] = -rng.uniform(*cfg.height_range)
    R = look_at(c, centre) @ _attitude(rng, cfg)
    return CameraTrack("orbiting", R, c)


CAMERA_KINDS = {
    "static": static_camera,
    "panning": panning_camera,
    "following": following_camera,
    "orbiting": orbiting_camera,
}
CAMERA_KIND_NAMES: tuple[str, ...] = tuple(CAMERA_KINDS)


def add_shake(track: CameraTrack, rng: np.random.Generator, cfg: SimConfig) -> CameraTrack:
    """Handheld shake: band-limited noise on rotation (camera frame) and position."""
    n = len(track.c)
    sigma = rng.uniform(*cfg.shake_sigma_frames)
    rot = band_noise(rng, (n, 3), sigma) * np.deg2rad(rng.uniform(*cfg.shake_rot_deg))
    pos = band_noise(rng, (n, 3), sigma) * rng.uniform(*cfg.shake_pos_m)
    return CameraTrack(track.kind, track.R @ axis_angle_to_matrix(rot), track.c + pos, True)


def sample_camera(
    pelvis_w: np.ndarray, intr: Intrinsics, rng: np.random.Generator, cfg: SimConfig
) -> CameraTrack:
    """A random camera track filming a person whose pelvis follows ``pelvis_w (T, 3)`` in W."""
    kinds = list(cfg.camera_kinds)
    p = np.array([cfg.camera_kinds[k] for k in kinds], dtype=np.float64)
    kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
    track = CAMERA_KINDS[kind](np.asarray(pelvis_w, dtype=np.float64), intr, rng, cfg)
    if cfg.p_shake > 0 and rng.random() < cfg.p_shake:
        track = add_shake(track, rng, cfg)
    return track


def anchor_of(R_cam0: np.ndarray, c0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid map ``x -> A (x - c0)`` that gives the frame-0 camera identity heading at the origin.

    -> (A (3, 3) = R_yaw0^T, c0 (3,)). Rotations R become A R.
    """
    return heading_of(np.asarray(R_cam0, dtype=np.float64)).T, np.asarray(c0, dtype=np.float64)


def reanchor_points(x: np.ndarray, A: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """Points (..., 3) in the old W -> the anchored W."""
    return (np.asarray(x) - c0) @ A.T


def reanchor_rotations(R: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Thing-to-W rotations (..., 3, 3) in the old W -> the anchored W."""
    return A @ np.asarray(R)
