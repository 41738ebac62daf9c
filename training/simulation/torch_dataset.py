"""torch wrappers of the window simulation: an endless IterableDataset with per-worker seeds, a
map-style Dataset whose item i is always the same window, and a collate function.

Windows are made in numpy (training.simulation.windows); this module only turns them into
tensors. Masks stay bool, everything else float32 (SimConfig.dtype).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from watch_blender.core import window_spec as spec

from .config import SimConfig
from .motion import MotionClip
from .windows import ClipPool, collate_windows, sample_window


def to_tensors(window: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """numpy window or batch -> torch tensors (no copy where the array allows)."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in window.items()}


def collate_to_tensors(windows: Sequence[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    """DataLoader ``collate_fn``: numpy windows -> batched tensors (B, L, ...)."""
    return to_tensors(collate_windows(windows))


class SimulatedWindows(IterableDataset):
    """Endless stream of simulated windows (numpy dicts; batch with ``collate_to_tensors``).

    Worker w of a DataLoader draws from ``SeedSequence([seed, epoch, w])``, so workers never
    repeat each other and a run is reproducible for a given (seed, epoch, num_workers). Call
    :meth:`set_epoch` between epochs for fresh windows. ``limit`` ends each worker's stream
    after that many windows (None: endless).
    """

    def __init__(
        self,
        clips: Sequence[MotionClip] | ClipPool,
        length: int = spec.WINDOW,
        config: SimConfig | None = None,
        seed: int = 0,
        limit: int | None = None,
    ):
        super().__init__()
        self.config = config or SimConfig()
        self.pool = clips if isinstance(clips, ClipPool) else ClipPool(clips, self.config.kind_weights,
                                                                       self.config.min_clip_frames)  # fmt: skip
        self.length = int(length)
        self.seed = int(seed)
        self.epoch = 0
        self.limit = limit

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        info = get_worker_info()
        worker = 0 if info is None else info.id
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, self.epoch, worker]))
        count = 0
        while self.limit is None or count < self.limit:
            yield sample_window(self.pool, rng, self.length, self.config)
            count += 1


class FixedWindows(Dataset):
    """``size`` windows where item i is always the window of ``SeedSequence([seed, i])``:
    a validation set that needs no storage and does not depend on workers or order."""

    def __init__(
        self,
        clips: Sequence[MotionClip] | ClipPool,
        size: int,
        length: int = spec.WINDOW,
        config: SimConfig | None = None,
        seed: int = 0,
    ):
        self.config = config or SimConfig()
        self.pool = clips if isinstance(clips, ClipPool) else ClipPool(clips, self.config.kind_weights,
                                                                       self.config.min_clip_frames)  # fmt: skip
        self.size = int(size)
        self.length = int(length)
        self.seed = int(seed)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        if not 0 <= i < self.size:
            raise IndexError(i)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(i)]))
        return sample_window(self.pool, rng, self.length, self.config)
