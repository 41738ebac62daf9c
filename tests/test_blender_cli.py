"""The 'watch' command: the handler registered with bpy.utils.register_cli_command, called with argv
(there is no Blender binary here), the same from ``python -m watch_blender``, and batch."""

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from known_motion import expected_joints_b, known_result, write_video

from watch_blender.core import frames, skeleton
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.result import load_result, result_joints_world, save_result

bpy = pytest.importorskip("bpy")
from blender_helpers import data_snapshot, evaluated_joints, fresh_file, registered_addon  # noqa: E402

from watch_blender.addon import api, job_runner  # noqa: E402

pytestmark = pytest.mark.blender
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def watch_command():
    """The handler that registration gives Blender for 'watch'."""
    captured: dict = {}
    with registered_addon("clitest", commands=captured):
        yield captured["watch"]


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file()


@pytest.fixture
def take(tmp_path):
    """A Result and its video, side by side, as the pipeline would leave them."""
    video = write_video(tmp_path / "take.mp4", 40)
    res = known_result(T=40, seed=21, source="take.mp4")
    return res, save_result(tmp_path / "take.npz", res), video


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects["take SMPL-X"], bpy.data.objects["take Camera"]


def test_import_result_end_to_end(watch_command, take, tmp_path, capsys):
    res, npz, video = take
    out = tmp_path / "scene.blend"
    assert watch_command(["import-result", npz, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "[watch] scene 100%" in printed and "[watch] done: 40 frames" in printed
    fresh_file(empty=True)
    arm, cam = _open(out)
    s = bpy.context.scene
    assert (s.frame_start, s.frame_end, s.render.fps) == (1, 40, 30) and s.camera == cam
    assert cam.data.background_images[0].clip is not None  # found beside the .npz
    want = expected_joints_b(res)
    for f in (1, 33):
        assert np.abs(evaluated_joints(arm, f) - want[f - 1]).max() < 1e-3


def test_import_with_result_frames_and_render(watch_command, take, tmp_path):
    res, npz, video = take
    out, png = tmp_path / "s.blend", tmp_path / "preview.png"
    argv = ["import", video, "--result", npz, "--out", str(out), "--render", str(png), "--fov", "60"]
    engine = bpy.context.scene.render.engine
    assert watch_command(argv) == 0
    assert out.is_file() and png.is_file()
    img = cv2.imread(str(png))
    assert img.shape[1] == 320  # low resolution preview
    assert bpy.context.scene.render.engine == engine  # the render settings were put back
    fresh_file(empty=True)
    _open(out)
    assert bpy.context.scene.render.engine == engine and bpy.context.scene.render.resolution_percentage == 100


def test_preview_shows_the_body_where_the_camera_sees_it(watch_command, take, tmp_path):
    """Render with and without the body: the difference is the body, and it lies where core's
    pinhole projection of the joints says (the camera, lens and plate line up)."""
    res, npz, video = take
    info = api.import_result(npz, render=str(tmp_path / "with.png"))
    body = bpy.data.objects[info["body"]]
    body.hide_render = True
    api.render_preview(str(tmp_path / "without.png"))
    a = cv2.imread(str(tmp_path / "with.png")).astype(int)
    b = cv2.imread(str(tmp_path / "without.png")).astype(int)
    mask = np.abs(a - b).max(axis=2) > 12
    assert mask.sum() > 200, "the body is not visible in the preview"
    f = (bpy.context.scene.frame_start + bpy.context.scene.frame_end) // 2 - 1  # the row rendered
    joints = result_joints_world(res, default_rest_joints())[f]
    K = frames.intrinsics_matrix(res.focal_px, *res.image_size)
    uv = frames.project_points(joints, res.cam_R[f], res.cam_t[f], K)[:, :2]
    ys, xs = np.nonzero(mask)
    for name in ("pelvis", "spine2", "neck", "left_knee", "right_knee"):
        u, v = uv[skeleton.JOINT_INDEX[name]]
        d = np.min(np.hypot(xs - u, ys - v))
        assert d < 3.0, f"{name} projects {d:.1f} px away from the rendered body"
    body_box = np.array([uv[:22, 0].min(), uv[:22, 1].min(), uv[:22, 0].max(), uv[:22, 1].max()])
    height = body_box[3] - body_box[1]
    assert xs.min() > body_box[0] - 0.4 * height and xs.max() < body_box[2] + 0.4 * height
    assert ys.min() > body_box[1] - 0.4 * height and ys.max() < body_box[3] + 0.4 * height
    # the plate is the video frame of that row (the test video's grey level rises 5 per frame)
    plate_late = b[~mask].mean()
    api.render_preview(str(tmp_path / "early.png"), frame=1)
    plate_early = cv2.imread(str(tmp_path / "early.png")).astype(int)[~mask].mean()
    assert plate_late > plate_early + 20


def test_import_result_npz_out_for_single_video(watch_command, take, tmp_path):
    res, npz, video = take
    out = tmp_path / "copy.npz"
    assert watch_command(["import", video, "--result", npz, "--out", str(out)]) == 0
    assert np.array_equal(load_result(out).poses, res.poses)


def test_errors_exit_nonzero_and_change_nothing(watch_command, take, tmp_path, capsys):
    res, npz, video = take
    before = data_snapshot()
    d = dict(np.load(npz))
    d["kp2d"] = d["kp2d"][:, :17]
    np.savez(tmp_path / "bad.npz", **d)
    assert (
        watch_command(["import-result", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "x.blend")]) == 1
    )
    err = capsys.readouterr().err
    assert "[watch] error:" in err and "'kp2d' has shape" in err
    assert not (tmp_path / "x.blend").exists() and data_snapshot() == before
    assert watch_command(["import", video, "--frames", "9:3", "--out", "x.blend"]) == 2
    assert "--frames" in capsys.readouterr().err
    assert watch_command(["frobnicate"]) == 2
    assert watch_command(["import-result", str(tmp_path / "none.npz")]) == 1
    assert "not found" in capsys.readouterr().err


def test_video_import_runs_the_pipeline_or_says_why_not(watch_command, tmp_path, capsys):
    video = write_video(tmp_path / "grey.mp4", 10)
    rc = watch_command(["import", video, "--out", str(tmp_path / "g.blend")])
    err = capsys.readouterr().err
    # a grey test video has no person: with or without the pipeline in this build, a clear error
    assert rc == 1 and "[watch] error:" in err


def _fake_pipeline(video_path, options, progress_fn, cancel, info=None):
    progress_fn("model", 1.0)
    n = int(cv2.VideoCapture(video_path).get(cv2.CAP_PROP_FRAME_COUNT))
    return known_result(T=n, seed=n, source=os.path.basename(video_path))


def test_batch_folder_to_blends_and_results(watch_command, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(job_runner, "run_pipeline", _fake_pipeline)
    folder = tmp_path / "videos"
    folder.mkdir()
    write_video(folder / "a.mp4", 12)
    write_video(folder / "b.mov", 15)
    (folder / "notes.txt").write_text("not a video")
    assert watch_command(["import", str(folder), "--out", str(tmp_path / "blends")]) == 0
    assert sorted(os.listdir(tmp_path / "blends")) == ["a.blend", "b.blend"]
    assert "batch: 2 of 2 videos done" in capsys.readouterr().out
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "blends" / "b.blend"))
    assert (
        bpy.context.scene.frame_end == 15
        and "b SMPL-X" in bpy.data.objects
        and "a SMPL-X" not in bpy.data.objects
    )
    assert watch_command(["import", str(folder), "--out", str(tmp_path / "npz"), "--output", "npz"]) == 0
    assert load_result(tmp_path / "npz" / "a.npz").num_frames == 12


def test_python_api_matches_the_cli(take, tmp_path):
    res, npz, video = take
    info = api.import_video(video, result=npz, out=str(tmp_path / "api.blend"), mesh="DEFAULT")
    assert info["frames"] == 40 and info["body"] == "take Body" and os.path.isfile(info["blend"])
    assert set(info["seconds"]) >= {"scene", "total"}
    with pytest.raises(Exception, match="Unknown import option"):
        api.import_video(video, result=npz, colour="red")


def test_python_dash_m_with_the_bpy_module(take, tmp_path):
    res, npz, video = take
    out = tmp_path / "m.blend"
    p = subprocess.run([sys.executable, "-m", "watch_blender", "import-result", npz, "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    assert "[watch] done: 40 frames" in p.stdout and out.is_file()


def test_a_new_blend_holds_the_import_only_unless_into_current(watch_command, take, tmp_path):
    _, npz, video = take
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object.name
    assert (
        watch_command(["import-result", str(npz), "--video", video, "--out", str(tmp_path / "a.blend")]) == 0
    )
    _open(tmp_path / "a.blend")
    assert cube not in bpy.data.objects and "take SMPL-X" in bpy.data.objects
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    argv = ["import-result", str(npz), "--video", video, "--out", str(tmp_path / "b.blend"), "--into-current"]
    assert watch_command(argv) == 0
    _open(tmp_path / "b.blend")
    assert cube in bpy.data.objects and "take SMPL-X" in bpy.data.objects


def test_foot_options_reach_the_pipeline(watch_command, tmp_path, monkeypatch):
    seen = []

    def fake(video_path, options, progress_fn, cancel, info=None):
        seen.append((options.foot_lock, options.pin_feet, options.camera_fusion))
        return _fake_pipeline(video_path, options, progress_fn, cancel)

    monkeypatch.setattr(job_runner, "run_pipeline", fake)
    video = write_video(tmp_path / "walk.mp4", 8)
    assert watch_command(["import", video, "--out", str(tmp_path / "a.blend")]) == 0
    assert watch_command(["import", video, "--pin-feet", "--out", str(tmp_path / "b.blend")]) == 0
    assert watch_command(["import", video, "--no-foot-lock", "--out", str(tmp_path / "c.blend")]) == 0
    assert watch_command(["import", video, "--no-camera-fusion", "--out", str(tmp_path / "d.blend")]) == 0
    assert seen == [(True, False, True), (True, True, True), (False, False, True), (True, False, False)]


def test_the_person_option_reaches_the_pipeline(watch_command, tmp_path, monkeypatch, capsys):
    seen = []

    def fake(video_path, options, progress_fn, cancel, info=None):
        seen.append(options.person)
        return _fake_pipeline(video_path, options, progress_fn, cancel)

    monkeypatch.setattr(job_runner, "run_pipeline", fake)
    video = write_video(tmp_path / "two.mp4", 8)
    for k, extra in enumerate(([], ["--person", "central"], ["--person", "1"])):
        assert watch_command(["import", video, *extra, "--out", str(tmp_path / f"{k}.blend")]) == 0
    assert seen == ["largest", "central", "1"]  # "1": read as index 1 by ImportOptions / the front end
    capsys.readouterr()
    assert watch_command(["import", video, "--person", "left", "--out", str(tmp_path / "x.blend")]) == 1
    err = capsys.readouterr().err
    assert "[watch] error:" in err and "'largest', 'central' or a whole number" in err
    assert len(seen) == 3 and not (tmp_path / "x.blend").exists()


def test_progress_is_one_live_line_on_a_terminal_and_a_few_lines_in_a_log():
    import io

    reports = [("Reading video", k / 100) for k in range(0, 82)] + [("Camera motion", 0.81)]
    reports += [
        ("model", 0.9),
        ("network", 0.95),
        ("model", 1.0),
        ("scene", 0.0),
        ("scene", 0.5),
        ("scene", 1.0),
    ]

    log = io.StringIO()  # not a TTY: a line per stage change and at 100 %
    printer = job_runner.ProgressPrinter(log)
    assert not printer.live
    for r in reports:
        printer(*r)
    printer.end()
    assert log.getvalue().splitlines() == [
        "[watch] Reading video 0%", "[watch] Camera motion 81%", "[watch] model 90%", "[watch] network 95%",
        "[watch] model 100%", "[watch] scene 0%", "[watch] scene 100%",
    ]  # fmt: skip

    tty = io.StringIO()
    printer = job_runner.ProgressPrinter(tty, live=True)
    for r in reports:
        printer(*r)
    assert "\n" not in tty.getvalue() and tty.getvalue().endswith("\r[watch] scene 100%")
    assert tty.getvalue().count("\r") == 82 + 7  # one rewrite per whole percent or stage
    assert "\r[watch] model 90%   " in tty.getvalue()  # a shorter line blanks out the longer one before
    printer.end()
    assert tty.getvalue().endswith("\n")
    printer.end()  # nothing to finish twice
    assert tty.getvalue().count("\n") == 1
    printer("save", 1.0)
    printer.end(clear=True)  # the done line then takes the progress line's place
    assert tty.getvalue().endswith("\r[watch] save 100%\r" + " " * 17 + "\r")

    log = io.StringIO()  # a long stage in a log still shows it is alive, every 30 s
    printer = job_runner.ProgressPrinter(log)
    printer("Reading video", 0.01)
    printer("Reading video", 0.02)
    printer._printed_at -= 31.0  # half a minute later
    printer("Reading video", 0.03)
    printer("Reading video", 0.04)
    assert log.getvalue().splitlines() == ["[watch] Reading video 1%", "[watch] Reading video 3%"]


def test_blender_s_own_render_and_save_lines_stay_out_of_the_output(watch_command, take, tmp_path, capfd):
    """Blender prints the temporaries' names ('Saved: ...', 'Info: Saved copy as ...') and, at the
    first render in background mode, EGL_BAD_MATCH lines while it finds a GPU context: dropped."""
    _, npz, video = take
    argv = ["import-result", npz, "--out", str(tmp_path / "s.blend"), "--render", str(tmp_path / "p.png")]
    capfd.readouterr()
    assert watch_command(argv) == 0
    out, err = capfd.readouterr()
    assert "[watch] done: 40 frames" in out and (tmp_path / "p.png").is_file()
    for chatter in ("Saved: '", "Info: Saved", "Time: ", ".watch-"):
        assert chatter not in out, out
    assert "EGL_BAD_MATCH" not in err, err


def test_blender_output_keeps_every_other_line(capfd):
    import os as os_

    from watch_blender.addon import blender_output

    with blender_output.filtered(stdout=blender_output.FILE_SAVED, stderr=(blender_output.EGL_PROBING,)):
        os_.write(1, b'Info: Saved copy as "x.blend"\nkept on stdout\n')
        os_.write(
            2, b"EGL Error (0x3009): EGL_BAD_MATCH: Arguments are inconsistent.\nEGL Error (0x3003): other\n"
        )
        print('Info: Saved copy as "y.blend"')  # an operator's report goes through sys.stdout
        print("kept from Python")
    out, err = capfd.readouterr()
    assert out == "kept on stdout\nkept from Python\n" and err == "EGL Error (0x3003): other\n"
