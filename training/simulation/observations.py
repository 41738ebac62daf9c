"""What the network is shown: detector keypoints and boxes, and the gyro / VO / lm3d cues.

All functions take the ground truth of one window (T frames) and a numpy Generator and return
noisy observations. Keypoint order is DESIGN.md's 21 (COCO-17, heels, toes).
"""

from __future__ import annotations

import numpy as np

from watch_blender.core.cliff import box_from_keypoints
from watch_blender.core.frames import project_points
from watch_blender.core.geometry import axis_angle_to_matrix, matrix_to_6d
from watch_blender.core.heading import body_angular_velocity
from watch_blender.core.keypoint_layout import MIRROR, depth_mirrored, hip_centred

from .cameras import Intrinsics, ar1_noise, band_noise
from .config import SimConfig

# Detector error per keypoint relative to the torso joints: the face, wrists and feet are the
# ones that jump (small, fast or often blurred).
KP_NOISE_FACTOR = np.array(
    [1.5, 1.5, 1.5, 1.6, 1.6, 1.0, 1.0, 1.3, 1.3, 2.0, 2.0, 1.1, 1.1, 1.3, 1.3, 1.6, 1.6, 1.8, 1.8, 1.8, 1.8]
)
SWAP_PAIRS = np.array(
    [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16), (17, 18), (19, 20)]
)
LEG_PAIRS = SWAP_PAIRS[5:]
FLIP_BIN_DEG = 30.0  # width of SimConfig.flip_share's view bins
CONF_LEVELS = np.linspace(0.0, 1.0, 11)  # the quantile levels of SimConfig.conf_quantiles
OCCLUSION_GROUPS: tuple[tuple[int, ...], ...] = (
    (0, 1, 2, 3, 4),  # face (turned away, hat)
    (5, 7, 9),  # left arm
    (6, 8, 10),  # right arm
    (9,),  # left hand
    (10,),  # right hand
    (11, 13, 15, 17, 19),  # left leg
    (12, 14, 16, 18, 20),  # right leg
    (13, 14, 15, 16, 17, 18, 19, 20),  # legs (behind a table, a car)
    (15, 16, 17, 18, 19, 20),  # feet (grass, crop)
    (1, 3, 5, 7, 9, 11, 13, 15, 17, 19),  # left side (self-occlusion in profile)
    (2, 4, 6, 8, 10, 12, 14, 16, 18, 20),  # right side
)


def project_keypoints(
    kp3d_w: np.ndarray, cam_R: np.ndarray, cam_t: np.ndarray, intr: Intrinsics
) -> np.ndarray:
    """Pinhole projection: kp3d_w (T, K, 3), cam_R (T, 3, 3), cam_t (T, 3) -> (T, K, 3) pixels + depth."""
    return project_points(kp3d_w, cam_R, cam_t, intr.K)


def in_image(proj: np.ndarray, intr: Intrinsics, min_depth: float = 0.1) -> np.ndarray:
    """Keypoints in front of the camera and inside the image: proj (T, K, 3) -> (T, K) bool."""
    x, y, z = proj[..., 0], proj[..., 1], proj[..., 2]
    return (z > min_depth) & (x >= 0) & (x < intr.width) & (y >= 0) & (y < intr.height)


def true_boxes(uv: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CLIFF boxes of the keypoints that are in view: uv (T, K, 2), seen (T, K) -> (box (T, 3), ok (T,))."""
    return box_from_keypoints(np.concatenate([uv, seen[..., None].astype(np.float64)], axis=-1))


def jitter_boxes(box: np.ndarray, rng: np.random.Generator, cfg: SimConfig) -> np.ndarray:
    """A detector's box: centre and size errors, half white and half slowly drifting. (T, 3) -> (T, 3)."""
    n = len(box)
    if cfg.box_jitter_centre <= 0 and cfg.box_jitter_scale <= 0:
        return box.copy()
    e = 0.7 * rng.standard_normal((n, 3)) + 0.7 * band_noise(rng, (n, 3), 5.0)
    out = box.copy()
    out[:, :2] += e[:, :2] * cfg.box_jitter_centre * box[:, 2:3]
    out[:, 2] *= np.exp(e[:, 2] * cfg.box_jitter_scale)
    return out


def _spans(
    rng: np.random.Generator, n: int, rate: float, length: tuple[float, float]
) -> list[tuple[int, int]]:
    """Poisson(rate) random [start, stop) spans of integer length in ``length``."""
    out = []
    for _ in range(int(rng.poisson(rate)) if rate > 0 else 0):
        size = int(rng.integers(int(length[0]), int(length[1]) + 1))
        start = int(rng.integers(0, max(n, 1)))
        out.append((start, min(start + size, n)))
    return out


def offsets_from_mean(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """x (T, K, D) less each keypoint's mean over the frames ``ok`` (T, K)."""
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(ok, dtype=np.float64)[..., None]
    return x - (x * w).sum(0) / np.maximum(w.sum(0), 1.0)


def shrink_about_mean(x: np.ndarray, factor: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """x (T, K, D) with each keypoint's offset from its mean over the frames ``ok`` (T, K) scaled
    by ``factor`` (K,): a detector that keeps close to a mean pose under-states how far each limb
    moves (SimConfig.kp_shrink, lm3d_shrink)."""
    d = offsets_from_mean(x, ok)
    return np.asarray(x, dtype=np.float64) + (np.asarray(factor, dtype=np.float64)[:, None] - 1.0) * d


def detect_keypoints(
    uv: np.ndarray,
    seen: np.ndarray,
    box: np.ndarray,
    intr: Intrinsics,
    rng: np.random.Generator,
    cfg: SimConfig,
    flipped: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A 2D detector's output from the true pixels.

    uv (T, K, 2) true pixels, seen (T, K) in view, box (T, 3) true boxes
    -> (kp (T, K, 3) pixels and conf, 0 where missing; frame_miss (T,) bool, frames the detector lost).
    Noise is per keypoint, proportional to the box size and heavier for face, wrists and feet;
    conf falls with the error (as weakly as the front end's with ``cfg.conf_quantiles``:
    :func:`calibrated_confidence`); then dropout, occlusion spans, left/right swaps and lost frames.
    With ``cfg.kp_shrink`` the keypoints first move less about the hips than the body does.
    ``flipped`` (T,) bool: frames whose labels are all left/right swapped (:func:`facing_flips`).
    """
    n, K = uv.shape[:2]
    if cfg.kp_shrink is not None:
        rel = hip_centred(uv)
        uv = (uv - rel) + shrink_about_mean(rel, np.asarray(cfg.kp_shrink, dtype=np.float64), seen)
    size = np.maximum(box[:, 2], 1.0)[:, None, None]
    level = rng.uniform(*cfg.kp_noise)
    factor = (
        KP_NOISE_FACTOR if cfg.kp_noise_factor is None else np.asarray(cfg.kp_noise_factor, dtype=np.float64)
    )
    sigma = level * factor[None, :, None] * size
    if cfg.kp_noise_frames > 0:
        err = ar1_noise(rng, (n, K, 2), cfg.kp_noise_frames) * sigma
    else:
        err = (0.6 * rng.standard_normal((n, K, 2)) + 0.8 * band_noise(rng, (n, K, 2), 2.0)) * sigma
    if cfg.p_outlier > 0:
        gross = rng.random((n, K)) < cfg.p_outlier
        err = err + gross[..., None] * rng.normal(0.0, cfg.outlier_std, (n, K, 2)) * size
    xy = uv + err
    if cfg.conf_quantiles is not None:
        conf = calibrated_confidence(np.linalg.norm(err, axis=-1) / sigma[..., 0].clip(1e-9), rng, cfg)
    else:
        rel = np.linalg.norm(err, axis=-1) / size[..., 0]
        conf = np.clip(0.95 - 3.0 * rel + rng.normal(0.0, 0.04, (n, K)) * (level > 0), 0.05, 1.0)
    conf = np.where(seen, conf, 0.0)
    if flipped is not None and np.any(flipped):
        xy[flipped], conf[flipped] = xy[flipped][:, MIRROR], conf[flipped][:, MIRROR]
    # occluded joints: half of the spans are dropped, half guessed with low confidence
    for a, b in _spans(rng, n, cfg.occlusion_rate, cfg.occlusion_len):
        group = list(OCCLUSION_GROUPS[int(rng.integers(len(OCCLUSION_GROUPS)))])
        if rng.random() < 0.5:
            conf[a:b, group] = 0.0
        else:
            xy[a:b, group] += rng.normal(0.0, 0.05, (b - a, len(group), 2)) * size[a:b]
            conf[a:b, group] = np.minimum(conf[a:b, group], rng.uniform(0.05, 0.3, (b - a, len(group))))
    if cfg.p_swap > 0 and rng.random() < cfg.p_swap:
        for a, b in _spans(rng, n, 1.5, cfg.swap_len):
            pairs = SWAP_PAIRS if rng.random() < 0.5 else LEG_PAIRS
            left, right = pairs[:, 0], pairs[:, 1]
            xy[a:b, left], xy[a:b, right] = xy[a:b, right].copy(), xy[a:b, left].copy()
            conf[a:b, left], conf[a:b, right] = conf[a:b, right].copy(), conf[a:b, left].copy()
    drop = rng.uniform(*cfg.kp_dropout)
    if drop > 0:
        conf = np.where(rng.random((n, K)) < drop, 0.0, conf)
    outside = (xy[..., 0] < 0) | (xy[..., 0] >= intr.width) | (xy[..., 1] < 0) | (xy[..., 1] >= intr.height)
    conf = np.where(outside, 0.0, conf)
    frame_miss = rng.random(n) < cfg.p_frame_miss
    conf[frame_miss] = 0.0
    kp = np.concatenate([np.where(conf[..., None] > 0, xy, 0.0), conf[..., None]], axis=-1)
    return kp, frame_miss


def calibrated_confidence(r: np.ndarray, rng: np.random.Generator, cfg: SimConfig) -> np.ndarray:
    """Confidences (T, K) as the front end's: each keypoint's own distribution
    (``cfg.conf_quantiles``), tied to the error by a Gaussian copula.

    r (T, K): each keypoint's error over its noise's std (Rayleigh for the 2D Gaussian noise; a
    gross error is far out). Its normal score z_e = Phi^-1(1 - exp(-r^2 / 2)) and a smooth
    unit noise n (``cfg.conf_smooth`` frames) give z = -rho z_e + sqrt(1 - rho^2) n per keypoint
    (rho = ``cfg.conf_error_corr``, 0.3 where None); the confidence is the keypoint's quantile at
    Phi(z), so a large error tends to a low confidence, as weakly as the front end's does.
    """
    from scipy.special import ndtr, ndtri

    n, K = r.shape
    q = np.asarray(cfg.conf_quantiles, dtype=np.float64).reshape(K, len(CONF_LEVELS))
    rho = np.full(K, 0.3) if cfg.conf_error_corr is None else np.asarray(cfg.conf_error_corr, float)
    u = np.clip(1.0 - np.exp(-0.5 * np.asarray(r, dtype=np.float64) ** 2), 1e-6, 1.0 - 1e-6)
    z = -rho * ndtri(u) + np.sqrt(1.0 - rho**2) * band_noise(rng, (n, K), cfg.conf_smooth)
    p = ndtr(z)
    conf = np.stack([np.interp(p[:, k], CONF_LEVELS, q[k]) for k in range(K)], axis=1)
    return np.clip(conf, 0.01, 1.0)  # 0 means missing


def view_angle(R_hw: np.ndarray, cam_R: np.ndarray) -> np.ndarray:
    """Degrees (T,) in [0, 180] between the way the body faces and the way to the camera, about the
    camera's vertical: 0 facing the camera, 180 facing away. R_hw, cam_R (T, 3, 3)."""
    fwd = np.einsum("tji,tj->ti", cam_R, np.asarray(R_hw)[:, :, 2])  # the body's Z in C
    return np.degrees(np.arctan2(np.abs(fwd[:, 0]), -fwd[:, 2]))


def view_bins(view_deg: np.ndarray, nbins: int) -> np.ndarray:
    """Index (T,) of each view's ``FLIP_BIN_DEG`` bin, the last bin taking 180 deg itself."""
    return np.clip((np.asarray(view_deg) // FLIP_BIN_DEG).astype(int), 0, nbins - 1)


def simulated_flips(
    R_hw: np.ndarray, cam_R: np.ndarray, rng: np.random.Generator, cfg: SimConfig
) -> np.ndarray | None:
    """The frames (T,) the simulated detector flips front to back for a body turned R_hw (T, 3, 3)
    before a camera cam_R (T, 3, 3), or None (no rng used) when ``cfg.flip_share`` is None."""
    if cfg.flip_share is None:
        return None
    return facing_flips(view_angle(R_hw, cam_R), rng, cfg.flip_share, cfg.flip_len)


def facing_flips(
    view_deg: np.ndarray, rng: np.random.Generator, share: tuple[float, ...], mean_len: float
) -> np.ndarray:
    """Frames (T,) bool on which the detector takes the body for its mirror image: seen from the
    front or the back, BlazePose labels a body facing away as one facing the camera (and the other
    way round): all left/right labels swapped, its 3D landmarks mirrored in depth with them.

    ``share[i]``: the share of frames flipped with the view (:func:`view_angle`) in bin i of
    ``FLIP_BIN_DEG``; runs start with the hazard that gives that share for runs of geometric
    length with mean ``mean_len`` frames. The draws do not depend on the view (same rng use).
    """
    share = np.asarray(share, dtype=np.float64)
    T = len(view_deg)
    s = share[view_bins(view_deg, len(share))]
    mean_len = max(float(mean_len), 1.0)
    hazard = s / (mean_len * np.maximum(1.0 - s, 1e-3))
    start = rng.random(T) < hazard
    length = rng.geometric(1.0 / mean_len, T)
    out = np.zeros(T, dtype=bool)
    t = 0
    while t < T:
        if start[t]:
            out[t : t + length[t]] = True
            t += int(length[t])
        else:
            t += 1
    return out


def gyro_angvel(cam_R: np.ndarray, rng: np.random.Generator, cfg: SimConfig) -> np.ndarray:
    """Measured body-frame angular velocity of the camera: cam_R (T, 3, 3) -> dR (T, 3, 3).

    ``dR_t = R_t^T R_{t+1}`` times the rotation of a bias that random-walks plus white noise,
    like a phone gyro or visual odometry; ``p_gyro_clean`` of windows are exact.
    """
    dR = body_angular_velocity(cam_R)
    if rng.random() < cfg.p_gyro_clean:
        return dR
    n = len(cam_R)
    bias = rng.normal(0.0, cfg.gyro_bias, 3) + np.cumsum(rng.normal(0.0, cfg.gyro_walk, (n, 3)), axis=0)
    white = rng.normal(0.0, 1.0, (n, 3)) * rng.uniform(*cfg.gyro_white)
    return dR @ axis_angle_to_matrix(bias + white)


def vo_direction(
    cam_t: np.ndarray, cam_R: np.ndarray, rng: np.random.Generator, cfg: SimConfig
) -> np.ndarray:
    """The VO translation cue: unit direction of the camera's motion in C and a flag -> (T, 4).

    ``R_t^T (c_{t+1} - c_t)`` normalised, with angular noise; flag 0 (and zeros) where the camera
    moves slower than ``vo_min_speed``, in random gaps, and for whole windows (``p_vo_missing``).
    """
    n = len(cam_t)
    out = np.zeros((n, 4))
    if n < 2 or rng.random() < cfg.p_vo_missing:
        return out
    d = np.einsum("tji,tj->ti", cam_R[:-1], cam_t[1:] - cam_t[:-1])
    d = np.concatenate([d, d[-1:]], axis=0)
    step = np.linalg.norm(d, axis=-1)
    ok = step * cfg.fps > cfg.vo_min_speed
    u = d / np.maximum(step, 1e-12)[:, None]
    noise = rng.uniform(*cfg.vo_dir_noise)
    if noise > 0:
        u = u + rng.normal(0.0, noise, (n, 3))
        u /= np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    for a, b in _spans(rng, n, cfg.vo_gap_rate, cfg.vo_gap_len):
        ok[a:b] = False
    out[:, :3] = np.where(ok[:, None], u, 0.0)
    out[:, 3] = ok
    return out


def lm3d_cue(
    kp3d_w: np.ndarray,
    cam_R: np.ndarray,
    visible: np.ndarray,
    rng: np.random.Generator,
    cfg: SimConfig,
    flipped: np.ndarray | None = None,
) -> np.ndarray:
    """Body-relative 3D keypoints in C as a 3D-landmark detector gives them, and a flag -> (T, K*3 + 1).

    ``R_cam^T kp3d`` centred on the hips' midpoint (as the front end's are), on ``flipped`` frames
    (T,) the body's mirror image in depth with left and right swapped (:func:`facing_flips`), moved
    less about its mean pose with ``lm3d_shrink``, then a per-window size
    error, a rotation of the whole skeleton (a per-window part and a slowly varying part) and
    per-keypoint noise (``lm3d_kp_factor`` x a per-window level, low-passed over ``lm3d_smooth``
    frames); flagged only on ``visible`` frames outside random gaps; all zeros for
    ``p_lm3d_missing`` of windows.
    """
    n, K = kp3d_w.shape[:2]
    out = np.zeros((n, K * 3 + 1))
    if rng.random() < cfg.p_lm3d_missing:
        return out
    rel = hip_centred(np.einsum("tji,tkj->tki", cam_R, kp3d_w))
    if flipped is not None and np.any(flipped):
        rel[flipped] = depth_mirrored(rel[flipped])
    if cfg.lm3d_shrink is not None:
        seen = np.broadcast_to(np.asarray(visible, bool)[:, None], (n, K))
        rel = shrink_about_mean(rel, np.asarray(cfg.lm3d_shrink, dtype=np.float64), seen)
    if cfg.lm3d_scale_std > 0:
        rel = rel * np.exp(rng.normal(0.0, cfg.lm3d_scale_std))
    if cfg.lm3d_rot_deg > 0 or cfg.lm3d_wander_deg > 0:
        rotvec = np.radians(cfg.lm3d_rot_deg) * rng.standard_normal(3) + np.radians(
            cfg.lm3d_wander_deg
        ) * band_noise(rng, (n, 3), cfg.lm3d_wander_frames)
        rel = np.einsum("tij,tkj->tki", axis_angle_to_matrix(rotvec), rel)
    level = rng.uniform(*cfg.lm3d_noise)
    if level > 0:
        factor = np.ones(K) if cfg.lm3d_kp_factor is None else np.asarray(cfg.lm3d_kp_factor, float)
        rel = rel + level * factor[:, None] * band_noise(rng, (n, K, 3), cfg.lm3d_smooth)
    ok = visible.copy()
    for a, b in _spans(rng, n, cfg.lm3d_gap_rate, cfg.lm3d_gap_len):
        ok[a:b] = False
    out[:, :-1] = np.where(ok[:, None], rel.reshape(n, K * 3), 0.0)
    out[:, -1] = ok
    return out


def angvel_6d(dR: np.ndarray) -> np.ndarray:
    """(T, 3, 3) -> (T, 6), the cam_angvel condition."""
    return matrix_to_6d(dR)
