"""One video, one answer: the same video and options give a bit-identical Result whatever the
threads' timing or the machine's load, and agree to 1e-6 with another thread count.

The front end runs BlazePose and the camera's feature tracking in two threads
(core.perception.frontend); the camera motion and the focal length measured from it must not
depend on which of them is ahead. Each clip is imported once as is, then again with the CPU cores
loaded by other processes and one of the two workers slowed down (so the other runs ahead of it),
and once with another thread count.

The clips: a panning camera made from a frame of samples/sample.mp4 (the homography of a camera
turning about its centre, so the rotating frame pairs measure the focal length,
core.perception.focal_estimate), and 2.5 s of the sample itself (a moving person, a camera that
translates: the essential-matrix pairs).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np
import pytest

from watch_blender.core.import_options import ImportOptions
from watch_blender.core.perception import blazepose_onnx, camera_motion
from watch_blender.core.pipeline import run_pipeline
from watch_blender.core.result import Result

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "sample.mp4"
PAN_FOCAL_PX = 400.0


def _rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(b), -np.sin(b)], [0.0, np.sin(b), np.cos(b)]])
    return ry @ rx


def write_pan_video(path: str, frames: int = 60, size=(480, 270), focal_px: float = PAN_FOCAL_PX) -> str:
    """A camera with focal length ``focal_px`` turning about its centre (yaw +-5 deg, pitch +-2.5 deg)
    in front of frame 100 of the sample: each frame is that picture through ``K R K^-1``."""
    cap = cv2.VideoCapture(str(SAMPLE))
    cap.set(cv2.CAP_PROP_POS_FRAMES, 100)
    ok, src = cap.read()
    cap.release()
    assert ok, f"could not read {SAMPLE}"
    (h0, w0), (w, h) = src.shape[:2], size
    k_src = np.array([[focal_px, 0, w0 / 2], [0, focal_px, h0 / 2], [0, 0, 1.0]])
    k_out = np.array([[focal_px, 0, w / 2], [0, focal_px, h / 2], [0, 0, 1.0]])
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
    assert out.isOpened(), "OpenCV could not open an mp4v writer"
    for t in range(frames):
        R = _rotation(5.0 * np.sin(2 * np.pi * t / frames), 2.5 * np.sin(4 * np.pi * t / frames))
        out.write(cv2.warpPerspective(src, k_out @ R @ np.linalg.inv(k_src), size, flags=cv2.INTER_LINEAR))
    out.release()
    return path


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, tuple[str, ImportOptions]]:
    pan = write_pan_video(str(tmp_path_factory.mktemp("determinism") / "pan.mp4"))
    return {
        "panning": (pan, ImportOptions()),
        "sample": (str(SAMPLE), ImportOptions(frame_start=30, frame_end=105)),
    }


@pytest.fixture(scope="module")
def baseline(clips) -> dict[str, Result]:
    return {name: run_pipeline(video, options) for name, (video, options) in clips.items()}


def _differences(a: Result, b: Result, atol: float = 0.0) -> list[str]:
    """The Result fields in which a and b differ (by more than ``atol`` for float arrays)."""
    out = []
    for f in fields(Result):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape or x.dtype != y.dtype:
                out.append(f"{f.name}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
            elif x.dtype.kind == "f" and atol > 0:
                if not np.allclose(x, y, rtol=0.0, atol=atol):
                    out.append(f"{f.name}: max difference {np.max(np.abs(x - y)):.3g}")
            elif not np.array_equal(x, y):
                diff = np.max(np.abs(x - y)) if x.dtype.kind == "f" else "not equal"
                out.append(f"{f.name}: {diff}")
        elif isinstance(x, float) and atol > 0:
            if abs(x - y) > atol:
                out.append(f"{f.name}: {x!r} vs {y!r}")
        elif x != y:
            out.append(f"{f.name}: {x!r} vs {y!r}")
    return out


class _CpuLoad:
    """One spinning process per core while the block runs (the machine is busy with other work)."""

    def __enter__(self):
        n = max(1, os.cpu_count() or 1)
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()


def _slowed(monkeypatch, worker: str) -> None:
    """Slow one front-end worker down: 'camera' (the tracker falls behind the detector) or
    'keypoints' (the tracker would run ahead of it)."""
    if worker == "camera":
        push = camera_motion.FeatureTracker.push

        def slow_push(self, frame, mask_box=None):
            time.sleep(0.04)
            return push(self, frame, mask_box)

        monkeypatch.setattr(camera_motion.FeatureTracker, "push", slow_push)
    else:
        call = blazepose_onnx.BlazePoseOnnxDetector.__call__

        def slow_call(self, frame):
            time.sleep(0.04)
            return call(self, frame)

        monkeypatch.setattr(blazepose_onnx.BlazePoseOnnxDetector, "__call__", slow_call)


def test_the_panning_clip_measures_the_focal_length(baseline) -> None:
    """The panning clip does exercise the focal stage: the focal length is measured, not guessed."""
    assert abs(baseline["panning"].focal_px - PAN_FOCAL_PX) < 0.1 * PAN_FOCAL_PX, baseline["panning"].focal_px


@pytest.mark.parametrize("slow_worker", ["camera", "keypoints"])
@pytest.mark.parametrize("clip", ["panning", "sample"])
def test_the_same_import_gives_the_same_result_under_load(
    clips, baseline, clip, slow_worker, monkeypatch
) -> None:
    video, options = clips[clip]
    _slowed(monkeypatch, slow_worker)
    with _CpuLoad():
        again = run_pipeline(video, options)
    assert _differences(baseline[clip], again) == []


@pytest.mark.parametrize("clip", ["panning", "sample"])
def test_another_thread_count_agrees_to_1e6(clips, baseline, clip) -> None:
    """threads=1: OpenCV and the network's onnxruntime session on one thread (default: all cores)."""
    video, options = clips[clip]
    again = run_pipeline(video, options.with_changes(threads=1))
    assert _differences(baseline[clip], again, atol=1e-6) == []
