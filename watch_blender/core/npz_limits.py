"""Bounded reads of .npz files: every member's declared shape, dtype and size, checked before any
member is decompressed.

An .npz is a zip archive of .npy members. ``np.load`` trusts each member's npy header, so a 2 MB
file can declare a (10^12, 165) array (1.2 PiB) or carry a 2 GiB extra member, and a read then
ends in a raw MemoryError or gigabytes of memory. :func:`check_npz` reads only the zip directory
and the short npy header of each member (``numpy.lib.format``), compares them with what the file
kind allows (:class:`MemberSpec`: rank, fixed sides, dtype kinds, bytes) and raises the caller's
error class with the limit that was exceeded. Members a format does not name are refused when
they are larger than ``unknown_bytes`` (they would be decompressed for nothing, or at all).
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass

import numpy as np
from numpy.lib import format as npy_format

from .errors import WatchError

MiB = 2**20
GiB = 2**30
MAX_FRAMES = 1_000_000  # 9 h of 30 fps video: any longer Result or keypoint file is refused
MAX_MEMBERS = 64


@dataclass(frozen=True)
class MemberSpec:
    """What one .npz member may be: ``shape`` with ints (fixed sides), 'T' (the frame count, shared
    by every member that uses it), None (any side up to ``max_side``) or a tuple of allowed sides;
    ``ranks`` optional set of allowed ranks when ``shape`` is None; ``kinds`` numpy dtype kinds;
    ``max_bytes`` the uncompressed size."""

    shape: tuple | None
    kinds: str
    max_bytes: int
    ranks: tuple[int, ...] = ()
    max_side: int = MAX_FRAMES


@dataclass(frozen=True)
class MemberHeader:
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    file_size: int  # uncompressed bytes of the .npy member
    data_offset: int = 0  # where the array data starts in the member (after the npy header)

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def read_headers(path: str, error: type[WatchError] = WatchError) -> list[MemberHeader]:
    """The npy header of every member of the .npz at ``path`` (nothing is decompressed beyond it)."""
    out = []
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_MEMBERS:
                raise error(f"'{path}' holds {len(infos)} arrays; at most {MAX_MEMBERS} are read.")
            for info in infos:
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                with zf.open(info) as fh:
                    version = npy_format.read_magic(fh)
                    if version == (1, 0):
                        shape, _, dtype = npy_format.read_array_header_1_0(fh)
                    elif version == (2, 0):
                        shape, _, dtype = npy_format.read_array_header_2_0(fh)
                    else:
                        raise error(
                            f"'{path}': member '{name}' uses npy format {version}, which is not read."
                        )
                    offset = fh.tell()
                shape = tuple(int(s) for s in shape)
                out.append(MemberHeader(name, shape, np.dtype(dtype), info.file_size, offset))
    except WatchError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as exc:
        raise error(f"'{path}' is not a readable .npz archive ({exc}).") from exc
    return out


def _fmt_bytes(n: int) -> str:
    return f"{n / GiB:.3g} GiB" if n >= GiB else f"{n / MiB:.3g} MiB"


def check_npz(
    path: str,
    specs: dict[str, MemberSpec],
    error: type[WatchError] = WatchError,
    *,
    unknown_bytes: int = MiB,
    what: str = "file",
    only: set[str] | None = None,
) -> dict[str, MemberHeader]:
    """Check every member of ``path`` against ``specs`` before anything is decompressed.

    only: check just these members (the ones the reader will decompress); others are ignored.
    Returns the headers by member name. Raises ``error`` naming the member, what it declares and
    the limit.
    """
    headers = {h.name: h for h in read_headers(path, error)}
    T: int | None = None
    fix = f"Check that this is the right {what}, or re-create it."
    for name, h in headers.items():
        if only is not None and name not in only:
            continue
        if h.dtype.hasobject:
            raise error(
                f"'{path}' is not a readable {what} .npz: member '{name}' holds Python objects "
                f"(pickles are never loaded). {fix}"
            )
        spec = specs.get(name)
        if spec is None:
            if max(h.nbytes, h.file_size) > unknown_bytes:
                raise error(
                    f"'{path}': unknown member '{name}' of {_fmt_bytes(max(h.nbytes, h.file_size))} is larger "
                    f"than the {_fmt_bytes(unknown_bytes)} allowed for arrays a {what} does not use. "
                    f"Remove it (known members: {', '.join(sorted(specs))})."
                )
            continue
        if h.dtype.kind not in spec.kinds:
            raise error(
                f"'{path}': member '{name}' has dtype {h.dtype}; expected kind(s) '{spec.kinds}'. {fix}"
            )
        if spec.shape is None:
            if spec.ranks and len(h.shape) not in spec.ranks:
                raise error(
                    f"'{path}': member '{name}' has {len(h.shape)} dimensions {h.shape}; expected "
                    f"{' or '.join(map(str, spec.ranks))}. {fix}"
                )
            big = [s for s in h.shape if s > spec.max_side]
            if big:
                raise error(
                    f"'{path}': member '{name}' declares shape {h.shape}, a side above the limit of "
                    f"{spec.max_side}. {fix}"
                )
        else:
            if len(h.shape) != len(spec.shape):
                raise error(
                    f"'{path}': member '{name}' has shape {h.shape}; expected rank {len(spec.shape)}. {fix}"
                )
            for side, want in zip(h.shape, spec.shape):
                if want == "T":
                    if side > MAX_FRAMES:
                        raise error(
                            f"'{path}': member '{name}' declares {side} frames; at most {MAX_FRAMES} frames "
                            f"are read (split the video). {fix}"
                        )
                    if T is not None and side != T:
                        raise error(
                            f"'{path}': member '{name}' has shape {h.shape}, {side} frames, but another member has "
                            f"{T}. {fix}"
                        )
                    T = side
                elif want is None:
                    if side > spec.max_side:
                        raise error(
                            f"'{path}': member '{name}' declares shape {h.shape}, a side above the limit of "
                            f"{spec.max_side}. {fix}"
                        )
                elif isinstance(want, tuple):
                    if side not in want:
                        raise error(
                            f"'{path}': member '{name}' has shape {h.shape}; a side must be one of {want}. {fix}"
                        )
                elif side != want:
                    raise error(
                        f"'{path}': member '{name}' has shape {h.shape}; expected {spec.shape}. {fix}"
                    )
        if h.nbytes > spec.max_bytes:
            raise error(
                f"'{path}': member '{name}' declares {h.shape} {h.dtype} = {_fmt_bytes(h.nbytes)}, above the "
                f"limit of {_fmt_bytes(spec.max_bytes)} for a {what}. {fix}"
            )
        if h.file_size != h.data_offset + h.nbytes:  # an npy member is its header plus exactly its data
            raise error(
                f"'{path}': member '{name}' declares {h.shape} {h.dtype} ({_fmt_bytes(h.nbytes)}) but holds "
                f"{_fmt_bytes(h.file_size)}: the file is damaged. {fix}"
            )
    return headers


def result_specs(spec: dict[str, tuple[tuple, str, type]]) -> dict[str, MemberSpec]:
    """MemberSpecs of a Result from core.result's key table (shape with 'T', dtype kinds)."""
    out = {}
    for key, (shape, kinds, _) in spec.items():
        if kinds == "U":
            out[key] = MemberSpec(shape, "U", 64 * 1024)  # a name or a path: 16 k characters at most
            continue
        per_frame = math.prod(s for s in shape if s != "T") * 8
        n = MAX_FRAMES if "T" in shape else 1
        out[key] = MemberSpec(shape, kinds, per_frame * n)
    return out


KEYPOINT_SPECS = {
    # (T, K, 3) or (T, P, K, 3): checked for rank and sides in keypoint_files; bytes bounded here
    "keypoints": MemberSpec(None, "fiu", GiB, ranks=(3, 4)),
    "frame_index": MemberSpec(("T",), "iu", MAX_FRAMES * 8),
}
