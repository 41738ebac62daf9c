"""The operators (File > Import) and the job runner. The installed extension: test_extension_package."""

import os
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from known_motion import expected_joints_b, known_result, write_video

from watch_blender.core import errors, frames
from watch_blender.core.progress import CancelToken
from watch_blender.core.result import save_result

bpy = pytest.importorskip("bpy")
from blender_helpers import data_snapshot, evaluated_joints, fresh_file, registered_addon  # noqa: E402

from watch_blender.addon import job_runner  # noqa: E402
from watch_blender.operators import import_video as op_mod  # noqa: E402

pytestmark = pytest.mark.blender
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def registered():
    with registered_addon("optest"):
        yield


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file()


def _fake_pipeline(T=24, seed=3):
    calls = []

    def run(video_path, options, progress_fn, cancel, info=None):
        calls.append((video_path, options))
        for k in range(4):
            progress_fn("model", k / 3)
        return known_result(
            T=T, seed=seed, source=os.path.basename(video_path), first_frame=options.frame_start
        )

    run.calls = calls
    return run


def test_menu_entries_and_operators_exist():
    assert hasattr(bpy.ops.import_scene, "watch_video") and hasattr(bpy.ops.import_scene, "watch_result")
    draw_funcs = bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert op_mod.menu_import in draw_funcs


def test_import_result_operator_builds_the_scene(tmp_path):
    res = known_result(T=30, seed=1, source="walk.mp4")
    write_video(tmp_path / "walk.mp4", 30)
    path = save_result(tmp_path / "walk_result.npz", res)
    assert bpy.ops.import_scene.watch_result(filepath=path, mesh="DEFAULT") == {"FINISHED"}
    arm = bpy.data.objects["walk SMPL-X"]
    cam = bpy.data.objects["walk Camera"]
    assert cam.data.background_images[0].clip is not None  # the video beside the .npz was found
    assert bpy.data.objects["walk Body"].parent == arm
    assert np.abs(evaluated_joints(arm, 12) - expected_joints_b(res)[11]).max() < 1e-3


def test_import_result_operator_reports_a_malformed_result_and_changes_nothing(tmp_path):
    d = {k: np.asarray(getattr(known_result(T=5), k)) for k in ("poses", "trans", "betas")}
    np.savez(tmp_path / "broken.npz", **d)
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="missing key"):
        bpy.ops.import_scene.watch_result(filepath=str(tmp_path / "broken.npz"))
    assert data_snapshot() == before


def test_video_operator_reports_a_pipeline_error_and_changes_nothing(tmp_path, monkeypatch):
    video = write_video(tmp_path / "v.mp4", 10)

    def no_person(*a, **k):
        raise errors.NoPersonError("No person was found in v.mp4")

    monkeypatch.setattr(job_runner, "run_pipeline", no_person)
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="No person was found"):
        bpy.ops.import_scene.watch_video(filepath=video)
    assert data_snapshot() == before


def test_video_operator_runs_synchronously_in_background_mode(tmp_path, monkeypatch):
    video = write_video(tmp_path / "dance.mp4", 40)
    fake = _fake_pipeline(T=24)
    monkeypatch.setattr(job_runner, "run_pipeline", fake)
    out = bpy.ops.import_scene.watch_video(
        filepath=video, frame_start=5, frame_end=29, focal_mode="FOV", fov_deg=55.0, camera_motion="STATIC",
        foot_lock=False, pin_feet=True, camera_fusion=False, mesh="NONE", collection="Takes",
    )  # fmt: skip
    assert out == {"FINISHED"}
    (path, opts), = fake.calls  # fmt: skip
    assert path == video and (opts.frame_start, opts.frame_end, opts.fov_deg, opts.focal_px) == (
        5,
        29,
        55.0,
        None,
    )
    assert opts.camera_motion == "STATIC" and opts.foot_lock is False and opts.collection_name == "Takes"
    assert opts.pin_feet is False  # pinning is part of foot locking: off with it
    assert opts.camera_fusion is False
    assert "dance" in bpy.data.collections["Takes"].children
    assert bpy.data.objects["dance Camera"].data.background_images[0].clip.frame_start == 1 - 5


def test_video_operator_passes_the_person_choice(tmp_path, monkeypatch):
    video = write_video(tmp_path / "two.mp4", 12)
    fake = _fake_pipeline(T=12)
    monkeypatch.setattr(job_runner, "run_pipeline", fake)
    for kwargs in ({}, {"person_mode": "CENTRAL"}, {"person_mode": "INDEX", "person_index": 2}):
        assert bpy.ops.import_scene.watch_video(filepath=video, **kwargs) == {"FINISHED"}
    assert [opts.person for _, opts in fake.calls] == ["largest", "central", 2]
    assert op_mod.person_menu(op_mod.person_option("INDEX", 3)) == ("INDEX", 3)


def test_scene_camera_option_samples_the_camera_in_w(tmp_path, monkeypatch):
    video = write_video(tmp_path / "pan.mp4", 12)
    cam = bpy.data.objects["Camera"]
    cam.rotation_mode = "XYZ"
    for f in (1, 12):
        bpy.context.scene.frame_set(f)
        cam.location = (f * 0.1, -5.0, 1.6)
        cam.rotation_euler = (1.5, 0.0, f * 0.05)
        cam.keyframe_insert("location")
        cam.keyframe_insert("rotation_euler")
    fake = _fake_pipeline(T=12)
    monkeypatch.setattr(job_runner, "run_pipeline", fake)
    assert bpy.ops.import_scene.watch_video(
        filepath=video, camera_motion="SCENE_CAMERA", camera_object="Camera"
    ) == {"FINISHED"}
    opts = fake.calls[0][1]
    assert opts.camera_rotations_w.shape == (12, 3, 3) and opts.focal_px == pytest.approx(
        frames.lens_to_focal(cam.data.lens, 320, cam.data.sensor_width)
    )
    bpy.context.scene.frame_set(7)
    m = np.array(cam.matrix_world)
    R_w, c_w = frames.camera_blender_to_w(m[:3, :3], m[:3, 3])
    assert np.allclose(opts.camera_rotations_w[6], R_w, atol=1e-5) and np.allclose(
        opts.camera_positions_w[6], c_w, atol=1e-5
    )


def test_cancel_operator_cancels_running_jobs():
    started = threading.Event()

    def slow(progress_fn, cancel):
        started.set()
        while True:
            progress_fn("model", 0.5)
            time.sleep(0.01)

    job = job_runner.Job(slow).start()
    job_runner.ACTIVE_JOBS.append(job)
    try:
        assert started.wait(5)
        assert bpy.ops.watch.cancel_import() == {"FINISHED"}
        assert job.wait(5) == job_runner.CANCELLED
    finally:
        job_runner.ACTIVE_JOBS.remove(job)


# --- the job runner and the modal loop (no window here, so the modal method is driven by hand) ---


def test_job_reports_progress_value_and_errors():
    gate = threading.Event()

    def work(progress_fn, cancel):
        progress_fn("keypoints", 0.25)
        gate.wait(5)
        return 42

    job = job_runner.Job(work).start()
    for _ in range(100):
        if job.poll()[1] == "keypoints":
            break
        time.sleep(0.01)
    assert job.poll() == (job_runner.RUNNING, "keypoints", 0.25)
    gate.set()
    assert job.wait(5) == job_runner.DONE and job.value == 42

    def bad(progress_fn, cancel):
        raise errors.NoPersonError("No person was found")

    failed = job_runner.Job(bad).start()
    assert failed.wait(5) == job_runner.FAILED and isinstance(failed.error, errors.NoPersonError)


class _FakeWM:
    def __init__(self):
        self.updates, self.ended = [], False

    def progress_update(self, v):
        self.updates.append(v)

    def progress_end(self):
        self.ended = True

    def event_timer_remove(self, t):
        pass


def _modal_self(job):
    s = SimpleNamespace(_job=job, _timer=None, reports=[], built=[])
    s.report = lambda kind, msg: s.reports.append((kind, msg))
    s._build = lambda ctx, value: s.built.append(value)
    s._cleanup = lambda ctx: op_mod.WATCH_OT_import_video._cleanup(s, ctx)
    return s


def _ctx():
    status = []
    ws = SimpleNamespace(status_text_set=status.append)
    return SimpleNamespace(window_manager=_FakeWM(), workspace=ws), status


def test_modal_loop_shows_progress_then_builds_on_the_main_thread():
    gate = threading.Event()

    def work(progress_fn, cancel):
        progress_fn("camera", 0.5)
        gate.wait(5)
        return "RESULT"

    job = job_runner.Job(work).start()
    s, (ctx, status) = _modal_self(job), _ctx()
    modal = op_mod.WATCH_OT_import_video.modal
    for _ in range(100):
        if job.poll()[1] == "camera":
            break
        time.sleep(0.01)
    assert modal(s, ctx, SimpleNamespace(type="TIMER", value="NOTHING")) == {"PASS_THROUGH"}
    assert ctx.window_manager.updates[-1] == 50 and "camera 50%" in status[-1]
    assert modal(s, ctx, SimpleNamespace(type="MOUSEMOVE", value="NOTHING")) == {"PASS_THROUGH"}
    gate.set()
    job.wait(5)
    assert modal(s, ctx, SimpleNamespace(type="TIMER", value="NOTHING")) == {"FINISHED"}
    assert s.built == ["RESULT"] and ctx.window_manager.ended and status[-1] is None


def test_modal_escape_cancels_and_builds_nothing():
    def work(progress_fn, cancel):
        while True:
            progress_fn("keypoints", 0.1)
            time.sleep(0.01)

    job = job_runner.Job(work).start()
    s, (ctx, _) = _modal_self(job), _ctx()
    assert op_mod.WATCH_OT_import_video.modal(s, ctx, SimpleNamespace(type="ESC", value="PRESS")) == {
        "CANCELLED"
    }
    assert job.wait(5) == job_runner.CANCELLED and s.built == []


def test_modal_reports_a_failed_job():
    def work(progress_fn, cancel):
        raise errors.VideoError("not a video")

    job = job_runner.Job(work).start()
    job.wait(5)
    s, (ctx, _) = _modal_self(job), _ctx()
    assert op_mod.WATCH_OT_import_video.modal(s, ctx, SimpleNamespace(type="TIMER", value="NOTHING")) == {
        "CANCELLED"
    }
    assert s.reports == [({"ERROR"}, "not a video")] and s.built == []


def test_run_sync_passes_a_token():
    token = CancelToken()
    assert job_runner.run_sync(lambda p, c: c is token, cancel=token)
