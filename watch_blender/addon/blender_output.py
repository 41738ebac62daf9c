"""Blender's own harmless console lines, kept out of a background run's output (the 'watch' command).

In background mode Blender prints, from C, to the process's stdout and stderr:

- ``EGL Error (0x3009): EGL_BAD_MATCH ...`` (stderr), a few times when the first render sets up the
  GPU context: Blender tries OpenGL versions from the newest down, and each one the driver refuses
  prints this line before one is accepted. A render that really fails raises an error of its own.
- ``Saved: '<temporary>.png'``, ``Time: ...`` and a blank line (stdout) after a render, and
  ``Info: Saved copy as "<temporary>.blend"`` after a save: the names are the temporaries that
  addon.outputs moves into place, not the files the user asked for (the command prints those).

:func:`filtered` points the file descriptors at temporary files (and ``sys.stdout`` / ``sys.stderr``,
where an operator's reports go, at buffers) while a call runs, and writes every other line back
afterwards, in order; only lines that match these patterns exactly are dropped.
It does nothing in the UI (where the console belongs to the user) or off POSIX.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
import tempfile

EGL_PROBING = re.compile(rb"EGL Error \(0x3009\): EGL_BAD_MATCH: .*\r?\n?")
RENDER_SAVED = (re.compile(rb"Saved: '.*'\r?\n?"), re.compile(rb"Time: [0-9:.]+ \(Saving: [0-9:.]+\)\r?\n?"),
                re.compile(rb"\r?\n"))  # fmt: skip
FILE_SAVED = (re.compile(rb'Info: Saved copy as ".*"\r?\n?'), re.compile(rb'Info: Saved ".*"\r?\n?'))


def _flush_all() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.flush()
    with contextlib.suppress(Exception):  # C stdio's buffers (Blender's printf), where reachable
        import ctypes

        ctypes.CDLL(None).fflush(None)


def _active() -> bool:
    if os.name != "posix":
        return False
    try:
        import bpy
    except ImportError:
        return False
    return bool(bpy.app.background)


def _kept(text: bytes, patterns) -> bytes:
    lines = text.splitlines(keepends=True)
    return b"".join(line for line in lines if not any(p.fullmatch(line) for p in patterns))


@contextlib.contextmanager
def filtered(stdout=(), stderr=()):
    """Drop the lines that fully match one of the ``stdout`` / ``stderr`` patterns (bytes regexes)
    from what the process writes to fd 1 / fd 2 (C code) and to sys.stdout / sys.stderr (Python,
    an operator's reports) during the block; everything else is kept."""
    if not _active():
        yield
        return
    held, streams = [], []
    _flush_all()
    try:
        for fd, name, patterns in ((1, "stdout", tuple(stdout)), (2, "stderr", tuple(stderr))):
            if not patterns:
                continue
            streams.append((name, getattr(sys, name), patterns))
            setattr(sys, name, io.StringIO())
            try:
                saved = os.dup(fd)
            except OSError:  # no such descriptor: nothing to filter there
                continue
            tmp = tempfile.TemporaryFile()
            os.dup2(tmp.fileno(), fd)
            held.append((fd, saved, tmp, patterns))
        yield
    finally:
        _flush_all()
        for fd, saved, tmp, patterns in reversed(held):
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read()
            tmp.close()
            view = memoryview(_kept(text, patterns))
            while view:
                view = view[os.write(fd, view) :]
        for name, stream, patterns in reversed(streams):
            text = getattr(sys, name).getvalue()
            setattr(sys, name, stream)
            if stream is not None and text:
                stream.write(_kept(text.encode("utf-8", "replace"), patterns).decode("utf-8", "replace"))
                stream.flush()
