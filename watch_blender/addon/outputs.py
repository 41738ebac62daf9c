"""The files one job writes: checked before the work starts, written to temporaries, moved into place
only when every one of them succeeded.

    plan = Outputs()
    blend = plan.add("scene.blend", (".blend",), "--out")   # checked now: a bad path fails at once
    ...                                                    # the long analysis
    save_to(plan.temp(blend))                              # each writer writes its temporary
    plan.commit(cancel)                                    # all renamed into place, or none
    # on any error, a cancel or Ctrl-C: plan.discard() removes every temporary

A path is refused (core.errors.InputFormatError, naming it and the fix) when it is a network path
or URL, a folder, an existing file that is not a regular file (``/dev/...``, ``/proc/...``) or is
read-only, has another extension than its kind's, repeats another output, or lies in a folder
where a file cannot be created (tried with a probe file that is removed at once). A missing
extension is added. Folders created for the outputs are removed again when nothing was written.

Temporaries are hidden files beside their targets (``.scene.watch-1a2b3c.blend``), so the final
rename is atomic on every file system, and they are removed on every exit path that Python sees
(errors, cancel, SIGINT/SIGTERM through the CLI's cancel token); only a SIGKILL can leave one.
"""

from __future__ import annotations

import os
import stat
import uuid

from ..core import errors, progress


def _safe():
    from ..core import safe_paths

    return safe_paths


def check_output_path(path: str | os.PathLike, exts: tuple[str, ...], what: str) -> str:
    """The absolute path an output will be written to (see the module docstring); no file is made."""
    raw = os.fspath(path)
    if not raw or not raw.strip():
        raise errors.InputFormatError(f"{what}: the output path is empty.")
    if _safe().is_remote_path(raw):
        raise errors.InputFormatError(
            f"{what} '{raw}' is a network path or URL; WATCH writes local files only. Give a local path."
        )
    try:
        import bpy

        raw = bpy.path.abspath(raw)  # Blender's '//' relative paths
    except ImportError:  # pragma: no cover - core-only use
        pass
    p = os.path.abspath(raw)
    if os.path.isdir(p) or raw.endswith(("/", os.sep)):
        raise errors.InputFormatError(
            f"{what} '{raw}' is a folder; give a file name ending in {' or '.join(exts)}."
        )
    ext = os.path.splitext(p)[1].lower()
    if not ext:
        p += exts[0]
    elif ext not in exts:
        raise errors.InputFormatError(
            f"{what} '{raw}' has the extension '{ext}'; it must end in {' or '.join(exts)}."
        )
    if os.path.lexists(p):
        st = os.stat(p) if os.path.exists(p) else None
        if st is None or not stat.S_ISREG(st.st_mode):
            raise errors.InputFormatError(
                f"{what} '{p}' exists and is not a regular file; choose another path."
            )
        if not os.access(p, os.W_OK):
            raise errors.InputFormatError(
                f"{what} '{p}' is read-only; choose another path or make it writable."
            )
    return p


class Outputs:
    """The outputs of one job (module docstring). Usable as a context manager: leaving it with an
    exception discards every temporary."""

    def __init__(self) -> None:
        self._temps: dict[str, str] = {}  # final path -> temporary path
        self._what: dict[str, str] = {}
        self._made_dirs: list[str] = []
        self.committed = False

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None or not self.committed:
            self.discard()

    def __contains__(self, final: str) -> bool:
        return final in self._temps

    def add(self, path: str | os.PathLike | None, exts: tuple[str, ...], what: str) -> str | None:
        """Check ``path`` now (None: no output) and reserve its temporary; returns the final path."""
        if path is None:
            return None
        final = check_output_path(path, exts, what)
        if final in self._temps:
            raise errors.InputFormatError(
                f"{what} '{final}' is also {self._what[final]}; give each output its own file."
            )
        folder = os.path.dirname(final)
        self._make_folder(folder, what)
        stem, ext = os.path.splitext(os.path.basename(final))
        temp = os.path.join(folder, f".{stem}.watch-{uuid.uuid4().hex[:8]}{ext}")
        try:  # can a file be made there? (read-only folders, /proc, a full disk's quota ...)
            fd = os.open(temp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            os.close(fd)
            os.remove(temp)
        except OSError as e:
            self.discard()
            raise errors.InputFormatError(
                f"{what}: cannot write in '{folder}' ({e.strerror or e}); choose a folder you can write to."
            ) from None
        self._temps[final] = temp
        self._what[final] = what
        return final

    def _make_folder(self, folder: str, what: str) -> None:
        missing = []
        d = folder
        while d and not os.path.exists(d):
            missing.append(d)
            parent = os.path.dirname(d)
            if parent == d:
                break
            d = parent
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as e:
            raise errors.InputFormatError(
                f"Cannot create the folder '{folder}' for {what} ({e.strerror or e}); choose another path."
            ) from None
        self._made_dirs.extend(missing)  # deepest first

    def temp(self, final: str) -> str:
        """Where the writer of ``final`` writes."""
        return self._temps[final]

    def commit(self, cancel: progress.CancelToken | None = None) -> list[str]:
        """Move every written temporary into place (a cancel before this point writes nothing)."""
        if cancel is not None:
            cancel.check()
        absent = [f for f, t in self._temps.items() if not os.path.isfile(t)]
        if absent:
            raise errors.InputFormatError(
                f"{', '.join(self._what[f] for f in absent)} was not written ({', '.join(absent)})."
            )
        done = []
        for final, temp in self._temps.items():
            os.replace(temp, final)
            done.append(final)
        self.committed = True
        self._made_dirs.clear()
        return done

    def discard(self) -> None:
        """Remove every temporary (and Blender's side files of them), and the folders made for them."""
        for temp in self._temps.values():
            for p in (temp, temp + "@", temp + "1"):
                try:
                    os.remove(p)
                except OSError:
                    pass
        if not self.committed:
            for d in self._made_dirs:
                try:
                    os.rmdir(d)
                except OSError:
                    pass
            self._made_dirs.clear()
