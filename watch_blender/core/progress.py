"""Progress reporting and cancellation shared by every long stage.

A stage receives ``progress(stage_name, fraction)`` and a :class:`CancelToken`; it calls
``token.check()`` often enough that a cancel takes effect within a fraction of a second.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

from .errors import Cancelled


class ProgressFn(Protocol):
    def __call__(self, stage: str, fraction: float) -> None: ...


def no_progress(stage: str, fraction: float) -> None:
    """A progress callback that ignores everything."""


class CancelToken:
    """A thread-safe cancel flag; ``check()`` raises :class:`Cancelled` once it is set."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def check(self) -> None:
        if self._event.is_set():
            raise Cancelled("The import was cancelled; nothing was changed.")


def scaled(progress: ProgressFn, start: float, end: float) -> Callable[[str, float], None]:
    """A callback that maps a sub-stage's 0..1 onto ``start..end`` of the caller's range."""

    def inner(stage: str, fraction: float) -> None:
        progress(stage, start + (end - start) * min(max(fraction, 0.0), 1.0))

    return inner
