"""Streaming video reading: metadata, a frame range, progress and cancel.

Frames are decoded one at a time and handed out as BGR uint8 arrays (OpenCV's order); nothing
holds the whole video. The native fps is reported as is (the network side resamples to 30 Hz).
Rotation metadata (phones) is applied here, explicitly, so every later stage sees the picture
the way a player shows it and ``width``/``height`` are the displayed size.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import VideoError, WatchError
from ..progress import CancelToken, ProgressFn, no_progress
from ..safe_paths import check_local_file, is_remote_path

_IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".exr", ".gif"}
_ROTATE_CODES = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


@dataclass(frozen=True)
class VideoInfo:
    """What a video file says about itself. ``width``/``height`` are after rotation."""

    path: str
    frame_count: int
    fps: float
    width: int
    height: int
    rotation: int  # degrees clockwise that a player applies (0, 90, 180, 270)
    codec: str

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps if self.fps > 0 else 0.0

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.width, self.height)


def _fourcc_name(code: float) -> str:
    c = int(code)
    return "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00 ") or "unknown"


def _open(path: str) -> cv2.VideoCapture:
    if is_remote_path(path):  # before any file-system call (a UNC path would contact its host)
        raise VideoError(
            f"'{path}' is a network path or URL; WATCH reads local video files only. Copy the video to "
            "this computer and give its local path."
        )
    if not os.path.exists(path):
        raise VideoError(f"Video file not found: '{path}'. Check the path and that the drive is mounted.")
    if os.path.isdir(path):
        raise VideoError(f"'{path}' is a folder, not a video file. Pick a video file (.mp4, .mov, .mkv ...).")
    if not os.path.isfile(path):
        raise VideoError(f"'{path}' is not a regular file (a device or a pipe). Pick a video file.")
    if os.path.splitext(path)[1].lower() in _IMAGE_EXTENSIONS:
        raise VideoError(f"'{path}' is a still image, not a video. Pick a video file (.mp4, .mov, .mkv ...).")
    cap = cv2.VideoCapture(path, cv2.CAP_FFMPEG)
    if not cap.isOpened():
        raise VideoError(
            f"'{path}' could not be opened as a video (unknown format or damaged file). "
            "Convert it to H.264 .mp4 (e.g. with ffmpeg or Blender's video editor) and try again."
        )
    # Rotation is applied by rotate_frame so that it is explicit and testable.
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
    return cap


def _rotation_of(cap: cv2.VideoCapture) -> int:
    rot = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META))) % 360
    return rot if rot in _ROTATE_CODES else 0


def rotate_frame(frame: np.ndarray, rotation: int) -> np.ndarray:
    """Apply a clockwise display rotation of 0/90/180/270 degrees to an (H, W, ...) image."""
    rotation %= 360
    if rotation == 0:
        return frame
    if rotation not in _ROTATE_CODES:
        raise ValueError(f"rotation must be a multiple of 90 degrees, got {rotation}")
    return cv2.rotate(frame, _ROTATE_CODES[rotation])


def probe_video(path: str | os.PathLike) -> VideoInfo:
    """Read a video's metadata and check that its first frame decodes.

    Raises VideoError for a missing file, a file that is not a video, or no decodable frame.
    When the container does not state its frame count, frames are counted by decoding (streaming).
    """
    path = os.fspath(path)
    cap = _open(path)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise VideoError(
                f"'{path}' has no decodable video frames (audio-only, empty or damaged). "
                "Check that the file plays, or re-encode it to H.264 .mp4."
            )
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        codec = _fourcc_name(cap.get(cv2.CAP_PROP_FOURCC))
        rotation = _rotation_of(cap)
        h, w = frame.shape[:2]
        if not (0 < count < 1e9):
            n = 1
            while cap.grab():
                n += 1
            count = n
        count = int(count)
    finally:
        cap.release()
    if count <= 1:
        raise VideoError(f"'{path}' holds a single picture, not a video. Pick a video file with motion.")
    if not (fps > 0 and np.isfinite(fps)):
        raise VideoError(f"'{path}' does not state its frame rate. Re-encode it (e.g. to H.264 .mp4).")
    if rotation in (90, 270):
        w, h = h, w
    return VideoInfo(
        path=path, frame_count=count, fps=fps, width=int(w), height=int(h), rotation=rotation, codec=codec
    )


def resolve_frame_range(frame_count: int, frame_range: tuple[int, int] | None) -> tuple[int, int]:
    """(start, stop) with stop exclusive, clipped to the video; None means the whole video.

    ``stop`` may be None or -1 for "to the end". Raises VideoError for an empty range. The one
    decision about a user's range (core.pipeline.frame_range_from_options calls it); the readers
    below take its answer as given (check_frame_range).
    """
    if frame_range is None:
        return 0, frame_count
    start, stop = frame_range
    start = 0 if start is None else int(start)
    stop = frame_count if stop is None or stop < 0 else min(int(stop), frame_count)
    if start < 0 or start >= stop:
        raise VideoError(
            f"Frame range {frame_range} is empty for a video of {frame_count} frames. "
            f"Choose start < stop within 0..{frame_count}."
        )
    return start, stop


def check_frame_range(frame_count: int, frame_range: tuple[int, int] | None) -> tuple[int, int]:
    """A resolved ``(start, stop)`` (resolve_frame_range's answer) checked to lie in the video:
    0 <= start < stop <= frame_count, else VideoError. None is the whole video. Nothing is clipped
    or defaulted here: a range is decided once, by resolve_frame_range, and passed down."""
    if frame_range is None:
        return 0, frame_count
    start, stop = (int(v) for v in frame_range)
    if not 0 <= start < stop <= frame_count:
        raise VideoError(
            f"Frame range {tuple(frame_range)} is not within the video's {frame_count} frames. "
            f"Choose start < stop within 0..{frame_count}."
        )
    return start, stop


def iter_frames(
    path: str | os.PathLike,
    frame_range: tuple[int, int] | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    stage: str = "Reading video",
    info: VideoInfo | None = None,
    times_ms: list[float] | None = None,
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_index, frame_bgr (H, W, 3) uint8)`` over ``frame_range``, one at a time.

    ``frame_range``: a resolved (start, stop), stop exclusive (resolve_frame_range), or None for the
    whole video. ``info``: the video's probe_video, when the caller has it (no second probe).

    ``times_ms``: a list that receives each yielded frame's presentation time (ms, the container's
    timestamps: a variable-rate video's frames are not evenly spaced).

    Stops early (without error) if the file ends before the stated frame count; raises
    VideoError if no frame at all decodes, Cancelled when ``cancel`` is set.
    """
    info = info if info is not None else probe_video(path)
    start, stop = check_frame_range(info.frame_count, frame_range)
    cap = _open(info.path)
    try:
        if start > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            if int(round(cap.get(cv2.CAP_PROP_POS_FRAMES))) != start:
                # Some containers cannot seek exactly: decode from the start instead.
                cap.release()
                cap = _open(info.path)
                for _ in range(start):
                    if not cap.grab():
                        break
        total = stop - start
        step = max(1, total // 200)
        yielded = 0
        for index in range(start, stop):
            if cancel is not None:
                cancel.check()
            ok, frame = cap.read()
            if not ok or frame is None:
                break
            if times_ms is not None:
                times_ms.append(float(cap.get(cv2.CAP_PROP_POS_MSEC)))
            yield index, rotate_frame(frame, info.rotation)
            yielded += 1
            if yielded % step == 0:
                progress(stage, yielded / total)
        if yielded == 0:
            raise VideoError(
                f"No frame of '{info.path}' decoded in the range {start}..{stop}. "
                "Check the frame range, or re-encode the video to H.264 .mp4."
            )
        progress(stage, 1.0)
    finally:
        cap.release()


def probe_local_video(path: str | os.PathLike, what: str = "video") -> VideoInfo:
    """check_local_file, then the file's probe_video (it must decode as a video: its first frame is
    read); ``.path`` is absolute. An import calls this once and passes the VideoInfo down."""
    return probe_video(check_local_file(path, what, VideoError))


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
