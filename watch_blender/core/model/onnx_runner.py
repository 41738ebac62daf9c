"""Run the WATCH ONNX model over a sequence of any length (1 .. 100k+ frames) at 30 Hz.

Long sequences are cut into overlapping windows (120 frames, 30 of overlap by default: what the
network saw in training), batched through onnxruntime, and blended at the seams with a linear
cross-fade of the raw outputs. Blending 6D rotations is fine because the decoder re-orthonormalises
them (Gram-Schmidt); the last window is aligned to the end so that no window needs padding.
"""

from __future__ import annotations

import os

import numpy as np

from ..progress import CancelToken, ProgressFn, no_progress
from ..window_spec import CONDITIONS, WINDOW
from .model_file import INPUT_NAMES, OUTPUT_NAME, ModelFile, load_model
from .output_layout import CONDITION_NAMES, OUTPUT_SIZE

DEFAULT_OVERLAP = 30


def window_starts(T: int, window: int, overlap: int) -> list[int]:
    """Start frames of the windows covering T frames; the last window ends at T."""
    if T <= window:
        return [0]
    stride = window - overlap
    starts = list(range(0, T - window, stride))
    return starts + [T - window]


def blend_weights(starts: list[int], window: int, T: int) -> np.ndarray:
    """Cross-fade weights (n_windows, window): smooth ramps over each overlap with a neighbour.

    The ramp is C2 (smootherstep): two windows disagree on the velocities, and a linear ramp's
    kinks put a spike into the integrated trajectory's third derivative (Jitter) at both ends of
    every seam.
    """
    n = min(window, T)
    w = np.ones((len(starts), n))
    i = np.arange(n) + 0.5
    for k, s in enumerate(starts):
        if k > 0:
            ov = starts[k - 1] + n - s
            w[k] *= _smootherstep(i / ov)
        if k + 1 < len(starts):
            ov = s + n - starts[k + 1]
            w[k] *= _smootherstep((n - i) / ov)
    return np.maximum(w, 1e-6)


def _smootherstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


class WatchRunner:
    """The ONNX network on the CPU: ``runner(conditions, valid) -> raw outputs (T, OUTPUT_SIZE)``."""

    def __init__(
        self,
        model: ModelFile | str | os.PathLike | None = None,
        threads: int = 0,
        window: int = WINDOW,
        overlap: int = DEFAULT_OVERLAP,
        batch_windows: int = 32,
    ) -> None:
        if not 0 <= overlap < window:
            raise ValueError(f"overlap must be in [0, window), got {overlap} for window {window}")
        self.model = model if isinstance(model, ModelFile) else load_model(model, threads=threads)
        self.window = int(window)
        self.overlap = int(overlap)
        self.batch_windows = int(batch_windows)

    def run_batch(self, conditions: dict[str, np.ndarray], valid: np.ndarray) -> np.ndarray:
        """One onnxruntime call: conditions {name: (B, L, ...)} and valid (B, L) -> (B, L, OUTPUT_SIZE)."""
        feed = {n: np.ascontiguousarray(conditions[n], dtype=np.float32) for n in CONDITION_NAMES}
        feed["valid"] = np.ascontiguousarray(valid, dtype=np.float32)
        return self.model.session.run([OUTPUT_NAME], {n: feed[n] for n in INPUT_NAMES})[0]  # type: ignore[attr-defined]

    def run_whole(self, conditions: dict[str, np.ndarray], valid: np.ndarray) -> np.ndarray:
        """The whole sequence as one window (no cutting): (T, ...) -> (T, OUTPUT_SIZE)."""
        return self.run_batch({n: conditions[n][None] for n in CONDITION_NAMES}, valid[None])[0]

    def __call__(
        self,
        conditions: dict[str, np.ndarray],
        valid: np.ndarray,
        progress: ProgressFn = no_progress,
        cancel: CancelToken | None = None,
    ) -> np.ndarray:
        """Windowed, blended run: conditions {name: (T, ...)} at 30 Hz, valid (T,) -> (T, OUTPUT_SIZE)."""
        valid = np.asarray(valid)
        T = int(valid.shape[0])
        check_conditions(conditions, T)
        if T == 0:
            return np.zeros((0, OUTPUT_SIZE), np.float32)
        starts = window_starts(T, self.window, self.overlap)
        n = min(self.window, T)
        weights = blend_weights(starts, self.window, T)
        acc = np.zeros((T, OUTPUT_SIZE), np.float64)
        wsum = np.zeros(T, np.float64)
        idx = np.arange(n)
        for b0 in range(0, len(starts), self.batch_windows):
            if cancel is not None:
                cancel.check()
            chunk = starts[b0 : b0 + self.batch_windows]
            rows = np.asarray(chunk)[:, None] + idx[None]  # (nb, n) frame indices
            out = self.run_batch({c: conditions[c][rows] for c in CONDITION_NAMES}, valid[rows])
            for k, s in enumerate(chunk):
                w = weights[b0 + k]
                acc[s : s + n] += out[k] * w[:, None]
                wsum[s : s + n] += w
            progress("network", min(1.0, (b0 + len(chunk)) / len(starts)))
        return (acc / wsum[:, None]).astype(np.float32)


def check_conditions(conditions: dict[str, np.ndarray], T: int) -> None:
    """Raise ValueError unless every condition is (T, *per-frame shape) and finite."""
    for n in CONDITION_NAMES:
        if n not in conditions:
            raise ValueError(f"missing condition '{n}'")
        want = (T,) + CONDITIONS[n][0]
        if np.shape(conditions[n]) != want:
            raise ValueError(f"condition '{n}' has shape {np.shape(conditions[n])}, expected {want}")
        if not np.all(np.isfinite(conditions[n])):
            raise ValueError(f"condition '{n}' has non-finite values")
