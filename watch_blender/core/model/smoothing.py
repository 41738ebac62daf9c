"""Temporal filters over time-major arrays (T, ...) at 30 Hz: the smoothing post-process."""

from __future__ import annotations

import numpy as np

# Chosen on the training-subject renders (cache/detector_mix, moving cameras; docs/MODEL_CARD.md):
# against the earlier 15-frame running median and sigma 2.5, Jitter 31.0 -> 21.4 at PA-MPJPE
# 69.5 -> 70.0 mm and W-MPJPE100 542 -> 539 mm.
SMOOTH_SIGMA = 4.0  # frames at 30 Hz (133 ms)
MEDIAN_FRAMES = 21  # frames at 30 Hz (0.7 s): the Hampel filter's window
OUTLIER_MADS = 1.5  # a value further than this many (scaled) MADs from its window's median is replaced
_MEDIAN_CHUNK = 1024  # frames per np.median call (its copy is chunk x channels x window floats)


def hold_edges(x: np.ndarray, r: int) -> np.ndarray:
    """x (T, ...) with its first and last rows repeated r times before and after: (T + 2r, ...)."""
    return np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)], axis=0)


def gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """x (T, ...) smoothed along time by a Gaussian of ``sigma`` frames, edges held."""
    x = np.asarray(x, dtype=np.float64)
    if sigma <= 0 or len(x) < 2:
        return x
    r = int(np.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = hold_edges(x, r)
    out = np.zeros_like(x)
    for i, w in enumerate(k):
        out += w * pad[i : i + len(x)]
    return out


def hampel(x: np.ndarray, window: int = MEDIAN_FRAMES, k: float = OUTLIER_MADS) -> np.ndarray:
    """x (T, C) with each value that lies more than ``k`` scaled MADs from the median of its
    ``window``-frame neighbourhood replaced by that median; the others are left as they are."""
    x = np.asarray(x, dtype=np.float64)
    r = int(window) // 2
    win = np.lib.stride_tricks.sliding_window_view(
        hold_edges(x, r), 2 * r + 1, axis=0
    )  # (T, C, 2r+1), a view
    out = x.copy()
    for a in range(0, len(x), _MEDIAN_CHUNK):  # np.median copies its input: bound the copy
        w = win[a : a + _MEDIAN_CHUNK]
        med = np.median(w, axis=-1)
        mad = 1.4826 * np.median(np.abs(w - med[..., None]), axis=-1)
        part = out[a : a + _MEDIAN_CHUNK]
        far = np.abs(part - med) > k * np.maximum(mad, 1e-9)
        part[far] = med[far]
    return out


def smooth_outputs(
    outputs: np.ndarray, sigma: float = SMOOTH_SIGMA, median: int = MEDIAN_FRAMES
) -> np.ndarray:
    """A Hampel filter over ``median`` frames, then Gaussian smoothing of raw outputs (T, C) along
    time, edges held; both in 30 Hz frames.

    A post-process for what a small network leaves on its outputs: with a real detector's keypoints
    (a left/right swap for a few frames, a jump) the heading and pose flip for a few frames and back,
    which the Hampel filter replaces by the local median (a Gaussian would smear it into the
    neighbours). Unlike a running median it leaves the values that are not outliers alone, so it
    does not turn noise into small steps, which the Gaussian would leave as Jitter. The Gaussian
    then takes the per-frame noise. Applied to the raw output space, so 6D rotations are
    re-orthonormalised by the decoder's Gram-Schmidt.
    """
    x = np.asarray(outputs, dtype=np.float64)
    if len(x) < 3:
        return x
    if median > 1:
        x = hampel(x, median)
    return gaussian_smooth(x, sigma)
