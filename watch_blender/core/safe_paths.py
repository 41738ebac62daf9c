"""Paths that come from outside (a Result's ``source``, ``--video``, keypoint and gyro files): only
existing regular files on this machine are opened (a video is also probed:
core.perception.video.probe_local_video).

A network path is refused *before* any file-system call, since on Windows merely asking whether
``\\\\host\\share\\clip.mp4`` exists makes the system contact ``host`` (and send the user's
credentials to it). Refused: UNC paths (``\\\\host\\share``, ``//host/share``, and the ``\\\\?\\UNC\\``
and ``\\\\.\\`` device forms), and anything with a URL scheme (``http://``, ``file://``, ``smb:``...).
"""

from __future__ import annotations

import os
import re
import stat

from .errors import WatchError

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]+:")  # two letters at least: C:\ is a drive


def is_remote_path(path: str | os.PathLike) -> bool:
    """True for UNC / device paths and URLs (see the module docstring)."""
    p = os.fspath(path)
    if isinstance(p, bytes):
        p = p.decode("utf-8", "replace")
    if p.startswith(("\\\\", "//", "\\/", "/\\")):
        return True
    return bool(_SCHEME.match(p))


def check_local_file(path: str | os.PathLike, what: str, error: type[WatchError] = WatchError) -> str:
    """The absolute path of an existing regular local file; ``error`` naming the problem otherwise."""
    p = os.fspath(path)
    if is_remote_path(p):
        raise error(
            f"The {what} '{p}' is a network path or URL; WATCH opens local files only. Copy the file to "
            "this computer and give its local path."
        )
    try:
        st = os.stat(p)
    except (OSError, ValueError):
        raise error(f"The {what} '{p}' was not found. Check the path.") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise error(f"The {what} '{p}' is {kind}. Pick a file.")
    return os.path.abspath(p)
