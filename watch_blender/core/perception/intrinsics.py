"""Focal length when the user gives none.

Default: the focal length equals the image diagonal in pixels, i.e. a **diagonal field of view of
53.13 degrees** (2 atan(1/2)); for 16:9 that is 47.1 degrees horizontal, 27.7 vertical -- a
typical phone main camera in video mode, and the convention CLIFF/WHAM-style models use.
"""

from __future__ import annotations

import math

from ..errors import InputFormatError

DEFAULT_DIAGONAL_FOV_DEG = math.degrees(2.0 * math.atan(0.5))


def default_focal_px(width: int, height: int) -> float:
    """Focal length in pixels for the default diagonal field of view."""
    return float(math.hypot(width, height))


def resolve_focal_px(focal_px: float | None, width: int, height: int) -> tuple[float, bool]:
    """(focal in pixels, whether it was guessed). Raises InputFormatError for a non-positive value."""
    if focal_px is None:
        return default_focal_px(width, height), True
    f = float(focal_px)
    if not (f > 0 and math.isfinite(f)):
        raise InputFormatError(f"Focal length must be a positive number of pixels, got {focal_px!r}.")
    return f, False
