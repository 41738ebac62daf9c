"""Gravity and the floor: a camera roll-pitch that agrees with the measured rotation, the floor
plane fitted to the stance feet, and the rigid change of W that stands that floor at y = 0.

The network predicts the camera's roll and pitch frame by frame (``cam_rp``); on a tripod the
prediction wanders by 4-8 deg over a clip although the camera does not turn. The front end
measures how the camera turned between frames far better than that (~0.02 deg a frame), so the
gravity the network sees in each frame is carried into the first frame's camera by the measured
rotation and averaged there (over the clip for a camera without parallax, over a running
``GRAVITY_SECONDS`` window for one that travels, whose measured rotation drifts slowly), then
carried back: one roll-pitch track, consistent with the measured rotation.

The floor is then found from the body: fitted robustly (IRLS, Tukey weights) to the sole points
of the stance feet. Its height always; its plane only with ``PLANE_CORRECTS_GRAVITY`` (off: see
there), where the footprints spread over ``MIN_SPREAD`` along their main axis, the plane's normal
then correcting gravity (the camera's roll and pitch with it). :func:`level_transform` gives the rotation and origin that make the
normal W's +Y (down) and put the floor point below the frame-0 camera at the origin, the frame-0
camera's heading kept (DESIGN.md "The floor").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..heading import heading_of, integrate_angular_velocity
from .foot_lock import rotation_between
from .smoothing import gaussian_smooth

GRAVITY_SECONDS = 4.0  # s: sigma of the running gravity average for a travelling camera
MIN_SPREAD = 0.5  # m: footprints spread at least this far before their plane corrects gravity
MAX_TILT = np.radians(20.0)  # a fitted plane further than this from gravity is not believed
TUKEY_C = 0.06  # m: Tukey's biweight constant on the footprints' distances to the plane
MIN_STANCE_FRAMES = 10
# The footprints' plane is measured worse than the camera's own gravity on the training-subject
# renders (mean error of gravity in the camera 8.4 deg with the plane, 5.1 without, 14 clips,
# benchmarks/grounding_variants.py): a footprint's height moves with the camera-space depth's
# error along a ray that looks down, so depth errors that follow the walk tilt the plane. So by
# default the feet give the floor's height and the camera's averaged roll-pitch its level.
PLANE_CORRECTS_GRAVITY = False
_IRLS_STEPS = 10
_DOWN = np.array([0.0, 1.0, 0.0])

FLOOR_PLANE = "plane of the stance feet"
FLOOR_HEIGHT = "height of the stance feet, gravity from the camera"
FLOOR_NONE = "none: gravity from the camera, no stance found"


def roll_pitch_from_gravity(g_c: np.ndarray) -> np.ndarray:
    """Yaw-free roll-pitch rotations R_rp (T, 3, 3), camera -> heading frame, whose gravity
    ``R_rp^T e_y`` is the unit vector g_c (T, 3) in camera coordinates."""
    y = g_c / np.linalg.norm(g_c, axis=-1, keepdims=True)
    z = np.array([0.0, 0.0, 1.0]) - y[:, 2:3] * y
    z /= np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-9)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)  # rows: the heading frame's axes in camera coordinates


def consistent_roll_pitch(
    cam_rp: np.ndarray, cam_dR: np.ndarray, travelling: bool, fps: float = 30.0
) -> np.ndarray:
    """The network's roll-pitch (T, 3, 3) made consistent with the measured body-frame camera
    rotation cam_dR (T, 3, 3) (module doc) -> R_rp (T, 3, 3)."""
    R_rel = integrate_angular_velocity(cam_dR)  # camera t -> camera 0
    g_c = np.asarray(cam_rp, dtype=np.float64)[:, 1, :]  # gravity in camera t: R_rp^T e_y
    g0 = np.einsum("tij,tj->ti", R_rel, g_c)
    if travelling and len(g0) > 1:
        g0 = gaussian_smooth(g0, GRAVITY_SECONDS * fps)
    else:
        g0 = np.broadcast_to(g0.mean(0), g0.shape)
    return roll_pitch_from_gravity(np.einsum("tji,tj->ti", R_rel, g0))


@dataclass
class Floor:
    """A floor plane n . x = d in W (n unit, pointing down) and how it was found."""

    normal: np.ndarray
    d: float
    source: str


def footprint_spread(points: np.ndarray) -> float:
    """P95 - P5 extent (m) of points (N, 3) along their main horizontal (XZ) axis."""
    if len(points) < 3:
        return 0.0
    xz = points[:, [0, 2]] - points[:, [0, 2]].mean(0)
    _, _, vt = np.linalg.svd(xz, full_matrices=False)
    a = xz @ vt[0]
    return float(np.percentile(a, 95) - np.percentile(a, 5))


def _weighted_plane(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    c = (w[:, None] * p).sum(0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    n = vt[-1]
    n = n if n[1] >= 0 else -n
    return n, float(n @ c)


def fit_floor(
    points: np.ndarray, weights: np.ndarray, gravity: np.ndarray = _DOWN, plane: bool | None = None
) -> Floor:
    """The floor from stance sole points (N, 3) in W with weights (N,) in [0, 1] (module doc).

    IRLS with Tukey's biweight on the distances to the plane (or, for the height alone, to the
    level through the feet). With ``plane`` (default: ``PLANE_CORRECTS_GRAVITY``) the plane is kept
    where the footprints spread over MIN_SPREAD and it lies within MAX_TILT of ``gravity`` (unit,
    down); otherwise the floor is ``gravity``'s plane through the stance feet's robust height.
    """
    plane = PLANE_CORRECTS_GRAVITY if plane is None else plane
    p = np.asarray(points, dtype=np.float64)
    w0 = np.asarray(weights, dtype=np.float64)
    keep = w0 > 0
    p, w0 = p[keep], w0[keep]
    if len(p) < MIN_STANCE_FRAMES:
        return Floor(np.asarray(gravity, float), 0.0, FLOOR_NONE)
    spread = footprint_spread(p)
    n, d = np.asarray(gravity, float), 0.0
    plane = plane and spread >= MIN_SPREAD
    w = w0.copy()
    for _ in range(_IRLS_STEPS):
        if plane:
            n, d = _weighted_plane(p, w)
        else:
            h = p @ n
            d = float(np.sum(w * h) / np.sum(w))
        r = p @ n - d
        u = np.clip(np.abs(r) / TUKEY_C, 0.0, 1.0)
        w = w0 * (1.0 - u**2) ** 2
        if w.sum() < 1e-6:
            w = w0.copy()
            break
    if plane and np.arccos(np.clip(n @ gravity, -1.0, 1.0)) > MAX_TILT:
        plane = False
        n = np.asarray(gravity, float)
        d = float(np.median(p @ n))
    source = FLOOR_PLANE if plane else FLOOR_HEIGHT
    return Floor(n, d, source)


def level_transform(floor: Floor, cam_R0: np.ndarray, cam_t0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q (3, 3), o (3,)) with which ``x' = Q (x - o)`` and ``R' = Q R`` put ``floor`` at y' = 0
    with its normal along +Y, the frame-0 camera above the origin, and the frame-0 camera's
    horizontal forward on +Z (its heading kept)."""
    Q = rotation_between(floor.normal[None], _DOWN[None])[0]  # the normal points down: never opposite
    Q = heading_of(Q @ cam_R0).T @ Q  # undo the heading the tilt gave the first camera
    c0 = np.asarray(cam_t0, dtype=np.float64)
    o = c0 + (floor.d - floor.normal @ c0) * floor.normal
    return Q, o
