"""Temporal filters over time-major arrays (T, ...) at 30 Hz: the smoothing post-process."""

from __future__ import annotations

import numpy as np

# frames at 30 Hz (83 ms): on the training-subject renders Jitter -20 % against 1.5, PA-MPJPE +0.5 mm
SMOOTH_SIGMA = 2.5
MEDIAN_FRAMES = 15  # frames at 30 Hz (0.5 s): a running median first removes short flips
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


def smooth_outputs(
    outputs: np.ndarray, sigma: float = SMOOTH_SIGMA, median: int = MEDIAN_FRAMES
) -> np.ndarray:
    """A running median of ``median`` frames, then Gaussian smoothing of raw outputs (T, C) along
    time, edges held; both in 30 Hz frames.

    A post-process for what a small network leaves on its outputs: with a real detector's keypoints
    (a left/right swap for a few frames, a jump) the heading and pose flip for a few frames and back,
    which the median removes outright (a Gaussian would smear it into the neighbours); the Gaussian
    then takes the per-frame noise (Jitter). Applied to the raw output space, so 6D rotations are
    re-orthonormalised by the decoder's Gram-Schmidt.
    """
    x = np.asarray(outputs, dtype=np.float64)
    if len(x) < 3:
        return x
    if median > 1:
        r = int(median) // 2
        win = np.lib.stride_tricks.sliding_window_view(
            hold_edges(x, r), 2 * r + 1, axis=0
        )  # (T, C, 2r+1), a view
        out = np.empty_like(x)
        for a in range(0, len(x), _MEDIAN_CHUNK):  # np.median copies its input: bound the copy
            out[a : a + _MEDIAN_CHUNK] = np.median(win[a : a + _MEDIAN_CHUNK], axis=-1)
        x = out
    return gaussian_smooth(x, sigma)
