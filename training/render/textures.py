"""Procedural high-contrast textures (numpy + OpenCV) for tracking-friendly synthetic scenes."""

from __future__ import annotations

import cv2
import numpy as np


def tracking_texture(size: int = 1024, seed: int = 0) -> np.ndarray:
    """A colourful multi-scale texture rich in corners: (size, size, 3) float32 RGB in [0, 1].

    Band-passed noise at several scales gives texture at every distance the camera sees it from;
    random filled rectangles and discs add sharp corners that a KLT tracker locks on to.
    """
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    for cells, weight in ((8, 0.5), (32, 0.35), (128, 0.25)):
        small = rng.random((cells, cells, 3)).astype(np.float32)
        img += weight * cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC)
    img = (img - img.min()) / max(float(np.ptp(img)), 1e-6)
    n_shapes = size // 4
    for _ in range(n_shapes):
        colour = tuple(float(v) for v in rng.random(3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        r = int(rng.integers(size // 200 + 2, size // 40 + 4))
        if rng.random() < 0.5:
            cv2.rectangle(img, (x - r, y - r), (x + r, y + int(r * rng.uniform(0.5, 1.5))), colour, -1)
        else:
            cv2.circle(img, (x, y), r, colour, -1)
    return np.clip(img, 0.0, 1.0)


def flat_texture(rgb: tuple[float, float, float], size: int = 8) -> np.ndarray:
    """A uniform (size, size, 3) float32 RGB image (for objects that should show one colour)."""
    return np.broadcast_to(np.asarray(rgb, np.float32), (size, size, 3)).copy()
