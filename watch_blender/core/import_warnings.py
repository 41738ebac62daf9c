"""Warnings about an import's quality: things the user should know although the import worked.

Two sources. The pipeline records what only the video showed: fewer frames
decoded than the container states (a cut or damaged file), several people in view (and which one
was taken), keypoints that fell outside the picture and were dropped. :func:`warnings_of` adds what
the Result itself shows: the person found on fewer than half of the frames, keypoints outside the
image. The pipeline's are stored in the Result's ``warnings`` key (one a line), so a Result read
back from its .npz has them too; :func:`attach` adds more for the session only. The CLI prints
them, the operator reports them and the import's summary (addon.import_summary) keeps them.
"""

from __future__ import annotations

import numpy as np

_ATTR = "_watch_warnings"
MIN_PERSON_RATIO = 0.5


def attach(result, warnings: list[str]) -> None:
    """Keep the pipeline's warnings with ``result`` (for this session)."""
    setattr(result, _ATTR, list(getattr(result, _ATTR, [])) + [w for w in warnings if w])


def result_warnings(result) -> list[str]:
    """The warnings the Result's arrays themselves give."""
    out = []
    valid = np.asarray(result.valid, bool)
    T = len(valid)
    if T and valid.mean() < MIN_PERSON_RATIO:
        out.append(
            f"The person was found on only {int(valid.sum())} of {T} frames ({100 * valid.mean():.0f} %); "
            "the motion between those frames is a guess. Trim the frame range to where the person is seen."
        )
    kp = np.asarray(result.kp2d, np.float64)
    w, h = (float(x) for x in result.image_size)
    seen = kp[..., 2] > 0
    outside = seen & ((kp[..., 0] < 0) | (kp[..., 0] >= w) | (kp[..., 1] < 0) | (kp[..., 1] >= h))
    n = int(outside.any(axis=-1).sum())
    if n:
        out.append(
            f"Keypoints lie outside the {int(w)} x {int(h)} picture on {n} of {T} frames (the person is cut "
            "off by the frame edge, or the keypoints do not belong to this video)."
        )
    return out


def stored_warnings(result) -> list[str]:
    """The warnings kept in the Result's ``warnings`` key (one a line; none for a version 1 or 2 file)."""
    return [w for w in str(getattr(result, "warnings", "") or "").splitlines() if w.strip()]


def warnings_of(result) -> list[str]:
    """Every warning of ``result``: the stored ones, those attached this session and the Result's
    own, no repeats (compared with their white space collapsed, as the Result stores them)."""
    out: list[str] = []
    seen: set[str] = set()
    for w in stored_warnings(result) + list(getattr(result, _ATTR, [])) + result_warnings(result):
        key = " ".join(str(w).split())
        if key and key not in seen:
            seen.add(key)
            out.append(w)
    return out
