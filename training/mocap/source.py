"""What every mocap loader returns: source joint world positions per frame, in metres.

The loaders (:mod:`.bvh`, :mod:`.asf_amc`, :mod:`.amass_npz`) differ in file format and skeleton;
they all end in a :class:`SourceMotion` so that retargeting (:mod:`.retarget`) sees one thing.
Positions stay in the file's own world axes (``up`` says which axis is up); only the unit is
converted, because the floor and the heading are the retargeter's business.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from watch_blender.core.errors import InputFormatError

# CMU/Acclaim "length 0.45": lengths are in (1/0.45) inch; CMU's FAQ conversion to metres.
CMU_UNIT_M = (1.0 / 0.45) * 2.54 / 100.0

UNIT_TO_M: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": CMU_UNIT_M}


@dataclass
class SourceMotion:
    """Joint world positions of one clip in the source's own skeleton.

    positions (T, N, 3) float64 metres in the file's world axes; names (N,) joint names (end
    sites are named ``<parent>_end``); parents (N,) int64 with -1 for the root (parents precede
    children); fps: the true capture rate of ``positions``; up: "y" or "z", the file's up axis.
    native_local_rot (T, 22, 3, 3), only for SMPL-X sources (AMASS): rotations that need no solve.
    meta: free-form facts about the file (path, header fps, dropped frames, units...).
    """

    positions: np.ndarray
    names: tuple[str, ...]
    parents: np.ndarray
    fps: float
    up: str = "y"
    native_local_rot: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise InputFormatError(
                f"The motion has no joint named {name!r} (it has {', '.join(self.names[:12])}, ...); "
                "pass a joint map that fits this skeleton."
            ) from None


def read_text(path: str | Path) -> str:
    """The text of a plain or gzip-compressed (``.gz``) file; any line endings; latin-1 tolerant."""
    path = Path(path)
    if not path.is_file():
        raise InputFormatError(f"Motion file {path} does not exist; check the path.")
    try:
        raw = gzip.open(path, "rb").read() if path.suffix == ".gz" else path.read_bytes()
    except (OSError, EOFError) as exc:
        raise InputFormatError(f"Could not read {path} ({exc}); is it a complete (gzip) file?") from exc
    return raw.decode("utf-8", errors="replace")


def base_name(path: str | Path) -> str:
    """File name without ``.gz`` and the format suffix: ``.../16_02.bvh.gz`` -> ``16_02``."""
    name = Path(path).name
    if name.endswith(".gz"):
        name = name[:-3]
    return name.rsplit(".", 1)[0]
