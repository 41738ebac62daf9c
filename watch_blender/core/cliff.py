"""CLIFF-style box features, keypoint normalisation and the weak-perspective camera.

Shared by the simulation (encoding ground truth), the pipeline (encoding detector output) and the
decoder, so the three agree by construction. A box is ``(cx, cy, s)`` in pixels: centre and the
side of a square (DESIGN.md: s = 1.2 x the keypoints' larger extent).
"""

from __future__ import annotations

import numpy as np

BOX_SCALE = 1.2
MIN_DEPTH = 0.3  # metres; CLIFF/WHAM depth threshold (supp. B.4)


def box_from_keypoints(kp: np.ndarray, min_conf: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Square boxes from keypoints (..., K, 3) pixels + conf -> (box (..., 3), ok (...,) bool).

    Keypoints with conf <= ``min_conf`` are ignored; a frame with fewer than two is not ok
    (its box is zeros).
    """
    kp = np.asarray(kp, dtype=np.float64)
    use = kp[..., 2] > min_conf
    big = np.where(use[..., None], kp[..., :2], np.nan)
    ok = use.sum(-1) >= 2
    with np.errstate(all="ignore"):
        lo = np.nanmin(np.where(ok[..., None, None], big, 0.0), axis=-2)
        hi = np.nanmax(np.where(ok[..., None, None], big, 0.0), axis=-2)
    centre = (lo + hi) / 2.0
    size = BOX_SCALE * np.max(hi - lo, axis=-1)
    box = np.concatenate([centre, size[..., None]], axis=-1)
    return np.where(ok[..., None] & (size[..., None] > 0), box, 0.0), ok & (size > 0)


def normalize_keypoints(kp: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Keypoints (..., K, 3) in pixels -> ((x - cx)/(s/2), (y - cy)/(s/2), conf); missing stay 0."""
    kp = np.asarray(kp, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    half = np.maximum(box[..., None, 2:3] / 2.0, 1e-6)
    xy = (kp[..., :2] - box[..., None, :2]) / half
    conf = kp[..., 2:3]
    return np.concatenate([np.where(conf > 0, xy, 0.0), conf], axis=-1)


def bbox_feature(box: np.ndarray, focal_px: np.ndarray | float, image_size: np.ndarray) -> np.ndarray:
    """CLIFF box feature ((cx - W/2)/f, (cy - H/2)/f, s/f): box (..., 3) -> (..., 3)."""
    box = np.asarray(box, dtype=np.float64)
    f = np.asarray(focal_px, dtype=np.float64)[..., None] if np.ndim(focal_px) else float(focal_px)
    wh = np.asarray(image_size, dtype=np.float64)
    return np.concatenate([(box[..., :2] - wh / 2.0) / f, box[..., 2:3] / f], axis=-1)


def translation_to_weak_cam(
    transl_c: np.ndarray, box: np.ndarray, focal_px: np.ndarray | float, image_size: np.ndarray
) -> np.ndarray:
    """Camera-space root translation (..., 3) -> CLIFF weak camera (s, tx, ty) on the box (..., 3).

    Inverse of :func:`weak_cam_to_translation`: ``tz = 2 f / (s * b)``,
    ``t_x = tx_full - 2 (cx - W/2) / (s b)``, same for y.
    """
    t = np.asarray(transl_c, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    f = np.asarray(focal_px, dtype=np.float64)
    wh = np.asarray(image_size, dtype=np.float64)
    tz = np.maximum(t[..., 2], MIN_DEPTH)
    s = 2.0 * f / (np.maximum(box[..., 2], 1e-6) * tz)
    off = (box[..., :2] - wh / 2.0) * (tz / f)[..., None]
    return np.concatenate([s[..., None], t[..., :2] - off], axis=-1)


def weak_cam_to_translation(
    weak_cam: np.ndarray, box: np.ndarray, focal_px: np.ndarray | float, image_size: np.ndarray
) -> np.ndarray:
    """CLIFF weak camera (..., 3) on the box -> camera-space root translation (..., 3)."""
    wc = np.asarray(weak_cam, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    f = np.asarray(focal_px, dtype=np.float64)
    wh = np.asarray(image_size, dtype=np.float64)
    bs = np.maximum(wc[..., 0], 1e-6) * np.maximum(box[..., 2], 1e-6)
    tz = 2.0 * f / bs
    txy = wc[..., 1:3] + 2.0 * (box[..., :2] - wh / 2.0) / bs[..., None]
    return np.concatenate([txy, tz[..., None]], axis=-1)
