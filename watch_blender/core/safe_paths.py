"""Paths that come from outside (a Result's ``source``, ``--video``, keypoint and gyro files): only
existing regular files on this machine are opened.

A network path is refused *before* any file-system call, since on Windows merely asking whether
``\\\\host\\share\\clip.mp4`` exists makes the system contact ``host`` (and send the user's
credentials to it). Refused: UNC paths (``\\\\host\\share``, ``//host/share``, and the ``\\\\?\\UNC\\``
and ``\\\\.\\`` device forms), and anything with a URL scheme (``http://``, ``file://``, ``smb:``...).
"""

from __future__ import annotations

import os
import re
import stat
from typing import TYPE_CHECKING

from .errors import VideoError, WatchError

if TYPE_CHECKING:
    from .perception.video import VideoInfo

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


def probe_local_video(path: str | os.PathLike, what: str = "video") -> VideoInfo:
    """check_local_file, then the file's probe_video (it must decode as a video: its first frame is
    read); ``.path`` is absolute. An import calls this once and passes the VideoInfo down."""
    p = check_local_file(path, what, VideoError)
    from .perception.video import probe_video

    return probe_video(p)


def check_local_video(path: str | os.PathLike, what: str = "video") -> str:
    """probe_local_video's absolute path, for callers that need only to know the file is a video."""
    return probe_local_video(path, what).path


def local_video_or_none(path: str | os.PathLike | None) -> str | None:
    """check_local_video, or None instead of an error (for candidate paths such as a Result's source)."""
    if not path:
        return None
    try:
        return check_local_video(path)
    except WatchError:
        return None
