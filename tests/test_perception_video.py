"""Streaming video reading: metadata, frame ranges, progress, cancel, and clear errors."""

from __future__ import annotations

import types

import cv2
import numpy as np
import pytest

from watch_blender.core.errors import Cancelled, VideoError
from watch_blender.core.perception.video import iter_frames, probe_video, resolve_frame_range, rotate_frame
from watch_blender.core.progress import CancelToken


def _write_clip(path, n=30, fps=25.0, size=(96, 64)):
    """Frame i is a uniform grey of level 8 * i, so each decoded frame says which one it is."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for i in range(n):
        w.write(np.full((size[1], size[0], 3), 8 * i, np.uint8))
    w.release()
    return path


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return _write_clip(tmp_path_factory.mktemp("video") / "grey.avi")


def test_probe_reports_native_metadata(clip):
    info = probe_video(clip)
    assert info.frame_count == 30
    assert info.fps == pytest.approx(25.0)
    assert (info.width, info.height) == (96, 64)
    assert info.rotation == 0
    assert info.duration_s == pytest.approx(30 / 25.0)


def test_iter_frames_streams_the_requested_range(clip):
    it = iter_frames(clip, (5, 12))
    assert isinstance(it, types.GeneratorType)  # frames are produced one at a time
    got = [(i, float(f.mean())) for i, f in it]
    assert [i for i, _ in got] == list(range(5, 12))
    for i, level in got:
        assert level == pytest.approx(8 * i, abs=2.0)


def test_progress_and_cancel(clip):
    calls = []
    frames = list(iter_frames(clip, progress=lambda s, f: calls.append(f)))
    assert len(frames) == 30
    assert calls[-1] == 1.0 and all(0 < a <= b for a, b in zip(calls, calls[1:]))

    token = CancelToken()
    with pytest.raises(Cancelled):
        for i, _ in iter_frames(clip, cancel=token):
            if i == 3:
                token.cancel()


def test_frame_range_rules():
    assert resolve_frame_range(100, None) == (0, 100)
    assert resolve_frame_range(100, (10, None)) == (10, 100)
    assert resolve_frame_range(100, (10, 500)) == (10, 100)
    for bad in [(50, 50), (120, 130), (-1, 10)]:
        with pytest.raises(VideoError, match="empty"):
            resolve_frame_range(100, bad)


def test_rotate_frame():
    img = np.arange(6).reshape(2, 3)
    assert rotate_frame(img, 0) is img
    assert rotate_frame(img, 90).shape == (3, 2)
    assert rotate_frame(img, 90)[0, 0] == img[1, 0]  # bottom-left comes to the top-left
    np.testing.assert_array_equal(rotate_frame(img, 180), img[::-1, ::-1])
    with pytest.raises(ValueError):
        rotate_frame(img, 45)


def test_clear_errors(tmp_path):
    with pytest.raises(VideoError, match="not found"):
        probe_video(tmp_path / "missing.mp4")
    with pytest.raises(VideoError, match="folder"):
        probe_video(tmp_path)
    text = tmp_path / "notes.mp4"
    text.write_text("this is not a video")
    with pytest.raises(VideoError, match="could not be opened"):
        probe_video(text)
    png = tmp_path / "still.png"
    cv2.imwrite(str(png), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(VideoError, match="still image"):
        probe_video(png)
    one = _write_clip(tmp_path / "one.avi", n=1)
    with pytest.raises(VideoError, match="single picture"):
        probe_video(one)
    empty = tmp_path / "empty.avi"
    empty.write_bytes(b"")
    with pytest.raises(VideoError):
        probe_video(empty)
