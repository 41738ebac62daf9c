"""Each import probes its video once (issue 21: options resolved once and passed down).

probe_video opens the file and decodes its first frame (and, for a container that does not state
its frame count, every frame): the VideoInfo it returns is passed down from the first probe, not
read again by the front end, the frame reader, the scene's video check or the operator.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from watch_blender.core.import_options import ImportOptions
from watch_blender.core.perception import video
from watch_blender.core.pipeline import run_pipeline

SAMPLE = str(Path(__file__).resolve().parents[1] / "samples" / "sample.mp4")
FRAMES = 20  # a short range: the chain runs whole, the count is what matters


@pytest.fixture
def probes(monkeypatch) -> list[str]:
    """The paths probe_video is called with, wherever a module holds it by name."""
    original = video.probe_video
    calls: list[str] = []

    def counted(path):
        calls.append(os.fspath(path))
        return original(path)

    for name, module in list(sys.modules.items()):
        if name.startswith("watch_blender") and getattr(module, "probe_video", None) is original:
            monkeypatch.setattr(module, "probe_video", counted)
    return calls


def test_the_pipeline_probes_the_video_once(probes):
    result = run_pipeline(SAMPLE, ImportOptions(frame_start=10, frame_end=10 + FRAMES, threads=2))
    assert result.num_frames == FRAMES
    assert len(probes) == 1, probes


def test_a_given_probe_is_not_repeated(probes):
    info = video.probe_video(SAMPLE)
    probes.clear()
    run_pipeline(SAMPLE, ImportOptions(frame_end=FRAMES, threads=2), info=info)
    assert probes == []


@pytest.fixture
def blender(tmp_path):
    """The add-on registered in a fresh factory file (cube, light, camera)."""
    pytest.importorskip("bpy")
    from blender_helpers import fresh_file, registered_addon

    with registered_addon("probe"):
        fresh_file()
        yield
    fresh_file()


@pytest.mark.blender
def test_an_api_import_probes_the_video_once(blender, probes, tmp_path):
    """Video -> Result -> scene (the CLI's `watch import v.mp4 --out v.blend`): the pipeline and the
    scene's check of the video take the one probe."""
    from watch_blender.addon import api

    info = api.import_video(SAMPLE, frame_end=FRAMES, out=str(tmp_path / "s.blend"))
    assert info["frames"] == FRAMES and info["clip"]
    assert len(probes) == 1, probes


@pytest.mark.blender
@pytest.mark.parametrize("camera_motion", ["ESTIMATE", "SCENE_CAMERA"])
def test_the_import_operator_probes_the_video_once(blender, probes, camera_motion):
    """File > Import (synchronous in background mode); with the scene camera the operator probes
    for the frame range it samples the camera over, and passes that probe down."""
    import bpy

    out = bpy.ops.import_scene.watch_video(
        filepath=SAMPLE, frame_end=FRAMES, camera_motion=camera_motion, camera_object="Camera"
    )
    assert out == {"FINISHED"}
    assert len(probes) == 1, probes
