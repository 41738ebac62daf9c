"""The clip renderer's ground truth against its own pixels, FK and projection; the benchmark plan.

A procedural walk (training.synthetic) on the CC0 body is rendered with bpy (Workbench) to a
tiny H.264 clip, and once more with the body hidden (the empty stage). Pixels that differ are the
body; the truth's projected pelvis and keypoints must land on them, and the same points moved
sideways by a few body widths must not (so the check can fail). The truth's joints must be the
clip's forward kinematics (up to the re-anchoring rigid map), its kp2d the pinhole projection.
"""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

from training.render import benchmark
from training.render.clip_truth import ClipMotion, anchored, at_fps, truth_result
from training.simulation.cameras import look_at
from training.simulation.targets import contact_labels
from training.synthetic import procedural_motion
from watch_blender.core.frames import fov_to_focal, intrinsics_matrix, project_points
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.perception.video import iter_frames
from watch_blender.core.result import load_result, result_joints_world
from watch_blender.core.skeleton import forward_kinematics

W, H, T = 160, 90, 8


def _walk(T: int, seed: int = 0, scale: float = 1.05) -> ClipMotion:
    m = procedural_motion(T, np.random.default_rng(seed), scale)
    return ClipMotion(m["local_rot"], m["pelvis_w"], scale, 30.0)


def _camera(motion: ClipMotion, distance: float = 3.2):
    """A camera trucking beside the walk at chest height, looking at the pelvis."""
    pel = motion.pelvis_w
    c = pel + np.array([distance, 0.0, 0.4])
    c[:, 1] = -1.3
    return look_at(c, pel), c


def _read(path: str) -> np.ndarray:
    return np.stack([f for _, f in iter_frames(path)])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from training.render.clip_render import RenderSettings, render_clip, render_result, truth_path

    out = tmp_path_factory.mktemp("render")
    motion = _walk(T)
    R, c = _camera(motion)
    f = fov_to_focal(np.deg2rad(60.0), W)
    settings = RenderSettings(crf="PERC_LOSSLESS", antialias="OFF", shadows=False)
    video = str(out / "clip.mp4")
    truth, stats = render_clip(motion, R, c, f, (W, H), video, settings=settings)
    plate = str(out / "plate.mp4")
    floor_y = anchored(motion, R, c)[0].floor_y
    render_result(truth, plate, floor_y, settings=settings, show_body=False)
    return {
        "motion": motion, "R": R, "c": c, "f": f, "truth": truth, "stats": stats, "video": video,
        "truth_file": truth_path(video), "frames": _read(video), "plate": _read(plate),
    }  # fmt: skip


def test_video_and_truth_files(rendered):
    frames = rendered["frames"]
    assert frames.shape == (T, H, W, 3)
    cap = cv2.VideoCapture(rendered["video"])
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode(errors="replace").lower()
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0)
    cap.release()
    assert fourcc in ("avc1", "h264")
    loaded = load_result(rendered["truth_file"])
    assert loaded.num_frames == T and tuple(loaded.image_size) == (W, H)
    assert loaded.source == "clip.mp4"
    np.testing.assert_allclose(loaded.pelvis_w, rendered["truth"].pelvis_w)
    assert rendered["stats"].frames == T and rendered["stats"].fps > 0
    assert not [n for n in os.listdir(os.path.dirname(rendered["video"])) if n.startswith(".partial")]


def test_truth_keypoints_land_on_the_body(rendered):
    truth = rendered["truth"]
    diff = np.abs(rendered["frames"].astype(np.int16) - rendered["plate"].astype(np.int16)).max(axis=-1)
    body = np.array([cv2.dilate((d > 30).astype(np.uint8), np.ones((3, 3), np.uint8)) for d in diff]) > 0
    share = body.mean(axis=(1, 2))
    assert np.all(share > 0.01) and np.all(share < 0.3), share  # a person, not the whole picture

    def hits(points: np.ndarray) -> np.ndarray:
        x = np.floor(points[..., 0]).astype(int)  # pixel i covers [i, i + 1)
        y = np.floor(points[..., 1]).astype(int)
        inside = (x >= 0) & (x < W) & (y >= 0) & (y < H)
        t = np.broadcast_to(np.arange(T)[:, None], x.shape)
        out = np.zeros(x.shape, bool)
        out[inside] = body[t[inside], y[inside], x[inside]]
        return out, inside

    assert truth.valid.all()
    pelvis = project_points(
        truth.pelvis_w[:, None], truth.cam_R, truth.cam_t, intrinsics_matrix(truth.focal_px, W, H)
    )
    on, inside = hits(pelvis)
    assert inside.all() and on.all()
    kp = truth.kp2d
    on, inside = hits(kp)
    seen = kp[..., 2] > 0
    np.testing.assert_array_equal(seen, inside)
    assert seen.mean() > 0.9
    assert on[seen].mean() > 0.9, on[seen].mean()
    width = kp[..., 0].max(axis=1, keepdims=True) - kp[..., 0].min(axis=1, keepdims=True)
    moved = kp.copy()
    moved[..., 0] += np.where(kp[..., 0] < W / 2, 1.0, -1.0) * (width + 8.0)  # beside the person
    on, inside = hits(moved)
    assert on[inside].mean() < 0.25


def test_truth_is_fk_and_projection_of_the_clip(rendered):
    truth, motion, R, c = rendered["truth"], rendered["motion"], rendered["R"], rendered["c"]
    g, joints = forward_kinematics(motion.local_rot, motion.rest_joints()[:22], motion.pelvis_w)
    got = result_joints_world(truth, motion.rest_joints())[:, :22]
    # the truth lives in the world re-anchored to the frame-0 camera: a rigid map of the clip's W
    A = truth.cam_R[0] @ R[0].T
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(got, (joints - c[0]) @ A.T, atol=1e-9)
    np.testing.assert_allclose(truth.cam_t, (c - c[0]) @ A.T, atol=1e-9)
    # camera-space joints do not depend on the anchor
    cam_joints = np.einsum("tji,tnj->tni", R, joints - c[:, None])
    cam_truth = np.einsum("tji,tnj->tni", truth.cam_R, got - truth.cam_t[:, None])
    np.testing.assert_allclose(cam_truth, cam_joints, atol=1e-9)
    np.testing.assert_allclose(truth.transl_c, cam_joints[:, 0], atol=1e-9)
    kp = project_points(
        keypoints_3d(g, joints, motion.body_scale), R, c, intrinsics_matrix(rendered["f"], W, H)
    )
    np.testing.assert_allclose(truth.kp2d[..., :2], kp[..., :2], atol=1e-3)
    np.testing.assert_array_equal(truth.contact, contact_labels(joints, 30.0, 0.15))
    assert truth.body_scale == motion.body_scale and truth.fps == 30.0


def test_sixty_fps_truth_resamples_motion_and_camera():
    motion = _walk(31, seed=1)
    R, c = _camera(motion)
    m60, R60, c60 = at_fps(motion, R, c, 60.0)
    assert m60.num_frames == 61 and len(R60) == 61
    np.testing.assert_allclose(m60.pelvis_w[::2], motion.pelvis_w, atol=1e-12)
    np.testing.assert_allclose(R60[::2], R, atol=1e-9)
    mid = 0.5 * (motion.pelvis_w[:-1] + motion.pelvis_w[1:])
    np.testing.assert_allclose(m60.pelvis_w[1::2], mid, atol=1e-12)
    truth = truth_result(m60, R60, c60, 300.0, (640, 360), "x.mp4")
    assert truth.num_frames == 61 and truth.fps == 60.0
    # contacts use the video rate: the same joint speeds at 60 fps give the same labels (resampled)
    _, j30 = forward_kinematics(motion.local_rot, motion.rest_joints()[:22], motion.pelvis_w)
    agree = (truth.contact[::2] == contact_labels(j30, 30.0, 0.15)).mean()
    assert agree > 0.9


class _FakeClip:
    def __init__(self, name: str, motion: ClipMotion):
        self.local_rot, self.pelvis_w, self.body_scale, self.fps = (
            motion.local_rot,
            motion.pelvis_w,
            1.0,
            30.0,
        )
        self.rest_joints = motion.rest_joints()[:22]
        self.meta = {"name": name, "split": "test"}

    @property
    def num_frames(self) -> int:
        return len(self.pelvis_w)


def test_benchmark_plan_mixes_protocols_formats_and_keeps_segments_short():
    clips = [_FakeClip("91_01", _walk(700)), _FakeClip("94_02", _walk(500)), _FakeClip("91_47", _walk(60))]
    plan = benchmark.plan_benchmark(clips, seconds=10.0, protocols_per_segment=3)
    names = [p.name for p in plan]
    assert len(set(names)) == len(names)
    assert all(p.stop - p.start <= 300 for p in plan)
    assert {p.source for p in plan} == {"91_01", "94_02"}  # 2 s is below the shortest segment
    segments = {(p.source, p.start) for p in plan}
    assert len(plan) == 3 * len(segments)
    assert [p.protocol for p in plan[:5]] == list(benchmark.PROTOCOLS)
    assert {(p.width, p.height, p.fps) for p in plan[:4]} == set(benchmark.FORMATS)
    covered = sorted(
        (p.start, p.stop) for p in plan if p.source == "91_01" and p.protocol == plan[0].protocol
    )
    assert covered[0][0] == 0
    assert benchmark.plan_benchmark(clips, 10.0, 3) == plan  # deterministic


@pytest.mark.parametrize("protocol", benchmark.PROTOCOLS)
def test_every_protocol_finds_a_shot_that_keeps_the_person_in_view(protocol):
    motion = _walk(150, seed=3)
    track, intr, q = benchmark.sample_shot(motion, protocol, 640, 360, np.random.default_rng(5))
    assert benchmark.good_shot(q), q
    assert track.R.shape == (150, 3, 3)
    assert (protocol == "handheld") == track.shaken
    if protocol in ("static", "panning"):
        assert np.ptp(track.c, axis=0).max() < 1e-9  # a fixed centre


def test_benchmark_builds_and_resumes(tmp_path, monkeypatch):
    from training import mocap
    from training.render.clip_render import RenderSettings

    clips = [_FakeClip("91_01", _walk(14, seed=4))]
    monkeypatch.setattr(mocap, "load_motion_cache", lambda cache, split: clips if split == "test" else [])
    logs: list[str] = []
    kw = dict(
        max_clips=2, seconds=1.0, settings=RenderSettings(shadows=False), log=logs.append,
        formats=((96, 64, 30), (96, 64, 60)), min_seconds=0.2,
    )  # fmt: skip
    index = benchmark.build_benchmark("unused", str(tmp_path), **kw)
    assert [e["protocol"] for e in index["clips"]] == ["static", "panning"]
    assert [e["fps"] for e in index["clips"]] == [30, 60]
    assert index["clips"][1]["frames"] == 27  # 14 frames at 30 Hz span 13/30 s -> 27 frames at 60 Hz
    for e in index["clips"]:
        truth = load_result(tmp_path / e["truth"])
        assert truth.num_frames == e["frames"] == len(_read(str(tmp_path / e["video"])))
    stamp = os.path.getmtime(tmp_path / index["clips"][0]["video"])
    logs.clear()
    again = benchmark.build_benchmark("unused", str(tmp_path), **kw)
    assert all("skipped" in line for line in logs)
    assert os.path.getmtime(tmp_path / index["clips"][0]["video"]) == stamp
    with open(tmp_path / benchmark.INDEX_NAME) as f:
        assert json.load(f)["clips"] == again["clips"] == index["clips"]
    # another format for the same clip name is a different clip: rendered again, not skipped
    logs.clear()
    other = benchmark.build_benchmark(
        "unused", str(tmp_path), **{**kw, "max_clips": 1, "formats": ((64, 48, 30),)}
    )
    assert "skipped" not in logs[0] and other["clips"][0]["width"] == 64
