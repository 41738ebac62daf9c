"""Bad and unusual input through the whole import: video -> pipeline -> Result -> Blender scene.

Each case ends in a named project error or a correct result, and a failed or cancelled import
leaves no objects, actions, clips, meshes or collections behind (nor changed scene settings).
Videos are tiny synthetic mp4v files; where a person must be detected, a walking body is rendered
once per module (Workbench) and reused. Cases that only need *a* person use a user keypoint file
(a walking body projected by a static camera) so that the detector does not run.

The model is the bundled one when present, else an untrained tiny export (accuracy is not tested
here: shapes, masks, frame counts, rates and clean failure are).
"""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from known_motion import known_result, write_video
from mp4_edit import media_timescale, set_frame_durations, set_rotation

from watch_blender.core import errors
from watch_blender.core.frames import intrinsics_matrix, project_points
from watch_blender.core.perception.video import iter_frames
from watch_blender.core.result import FORMAT_VERSION, KEYS

bpy = pytest.importorskip("bpy")
from blender_helpers import data_snapshot, fresh_file, scene_settings  # noqa: E402

from watch_blender.addon import api  # noqa: E402

pytestmark = pytest.mark.blender
ROOT = Path(__file__).resolve().parents[1]
W, H, F = 320, 180, 260.0
T_SEEN, T_GONE = 14, 6


@pytest.fixture(scope="session")
def model():
    """None for the bundled model, else the path of a tiny untrained export."""
    from watch_blender.core.model.model_file import DEFAULT_MODEL

    if DEFAULT_MODEL.is_file():
        return None
    pytest.importorskip("torch")
    from model_helpers import tiny_model_path

    return str(tiny_model_path())


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file()


def body_keypoints(T: int, size: tuple[int, int], depth: float = 6.0, cycles: float = 1.0) -> np.ndarray:
    """(T, 21, 3) pixels + conf of a walking body seen by a static camera that fits it in ``size``."""
    from training.render.bodies import walking_body

    w, h = size
    body = walking_body(T, position=(0.0, 0.9, depth), cycles=cycles)
    f = 0.8 * min(w, h) * depth / 1.9  # the body (~1.7 m) fills most of the shorter side
    kp = project_points(
        body.keypoints, np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3)), intrinsics_matrix(f, w, h)
    )
    inside = (kp[..., 0] >= 0) & (kp[..., 0] < w) & (kp[..., 1] >= 0) & (kp[..., 1] < h)
    return np.concatenate([kp[..., :2], inside[..., None].astype(float)], -1)


def keypoint_video(folder: Path, name: str, T: int, size=(64, 48), fps: float = 30.0):
    """(video, keypoint .npz, keypoints (T,21,3)) for the size the video really has."""
    video = write_video(folder / f"{name}.mp4", T, size, fps)
    cap = cv2.VideoCapture(video)
    real = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    cap.release()
    kp = body_keypoints(T, real)
    path = folder / f"{name}_kp.npz"
    np.savez(path, keypoints=kp[:, :17])
    return video, str(path), kp


def run_import(video, model, **options):
    options.setdefault("threads", 1)
    options.setdefault("model_path", model)
    return api.import_video(video, **options)


def fails_cleanly(exc, match, fn, *a, **k):
    """fn raises exc (message matching) and the file is as it was."""
    before, settings = data_snapshot(), scene_settings()
    with pytest.raises(exc, match=match) as info:
        fn(*a, **k)
    assert data_snapshot() == before and scene_settings() == settings
    return info.value


# --- rendered person (BlazePose runs) -----------------------------------------------------------


@pytest.fixture(scope="module")
def person(tmp_path_factory):
    """A walking body filmed by a static camera: in view for T_SEEN frames, then gone."""
    from training.render.bodies import walking_body
    from training.render.room import BodySpec, render_room_clip

    out = tmp_path_factory.mktemp("person")
    T = T_SEEN + T_GONE
    body = walking_body(T, position=(0.2, 1.5, 4.5), swing_rad=0.4)
    verts = body.vertices.copy()
    verts[T_SEEN:] += np.array([0.0, 0.0, -60.0])  # behind the camera
    R, c = np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3))
    clip = render_room_clip(
        str(out / "walk.avi"), R, c, F, W, H, body=BodySpec(verts, body.faces, body.strip_v)
    )
    gt = project_points(body.keypoints, R, c, intrinsics_matrix(F, W, H))
    frames = np.stack([f for _, f in iter_frames(clip.path)])
    fresh_file()
    return {"frames": frames, "gt": gt, "dir": out}


def write_frames(path, frames, fps=30.0) -> str:
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert out.isOpened()
    for f in frames:
        out.write(f)
    out.release()
    return str(path)


def _median_px(kp2d, gt, valid) -> float:
    return float(np.median(np.linalg.norm(kp2d[valid][:, :, :2] - gt[valid][:, :, :2], axis=-1)))


def test_person_in_some_frames_gets_the_right_mask(person, model):
    video = write_frames(person["dir"] / "walk.mp4", person["frames"])
    info = run_import(
        video, model, camera_motion="STATIC", focal_px=F, save_result=str(person["dir"] / "walk.npz")
    )
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert res.num_frames == T_SEEN + T_GONE and tuple(res.image_size) == (W, H)
    assert res.valid[:T_SEEN].all()
    assert not res.valid[T_SEEN + 2 :].any()  # BlazePose's tracker may hold on a frame or two
    assert np.all(res.kp2d[~res.valid] == 0)
    assert _median_px(res.kp2d, person["gt"], res.valid[:T_SEEN].nonzero()[0]) < 5.0
    # the scene carries the mask as the per-frame confidence
    arm = bpy.data.objects[info["armature"]]
    conf = []
    for f in (2, T_SEEN + 4):
        bpy.context.scene.frame_set(f)
        conf.append(arm.evaluated_get(bpy.context.evaluated_depsgraph_get())["watch_confidence"])
    assert conf[0] > 0.5 and conf[1] == 0.0
    coll = bpy.data.collections[info["collection"]]
    assert coll["watch_person_ratio"] == pytest.approx(res.valid.mean())


def test_no_person_is_named(tmp_path, model):
    video = write_video(tmp_path / "empty_room.mp4", 12, (160, 120))
    fails_cleanly(errors.NoPersonError, "No person was found", run_import, video, model)


def test_4k_frames(person, model, tmp_path):
    big = [cv2.resize(f, (3840, 2160), interpolation=cv2.INTER_LINEAR) for f in person["frames"][:3]]
    video = write_frames(tmp_path / "uhd.mp4", big)
    info = run_import(video, model, camera_motion="STATIC", save_result=str(tmp_path / "uhd.npz"))
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert tuple(res.image_size) == (3840, 2160) and res.valid.all()
    assert _median_px(res.kp2d / [12, 12, 1], person["gt"][:3], np.arange(3)) < 5.0


def test_portrait_video(person, model, tmp_path):
    x0 = W // 2 - 50 + int(0.2 * F / 4.5)  # a 100 x 180 crop around the body
    video = write_frames(tmp_path / "portrait.mp4", [f[:, x0 : x0 + 100] for f in person["frames"][:T_SEEN]])
    info = run_import(video, model, camera_motion="ESTIMATE", save_result=str(tmp_path / "p.npz"))
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert tuple(res.image_size) == (100, 180) and res.valid.all()
    gt = person["gt"][:T_SEEN] - [x0, 0, 0]
    assert _median_px(res.kp2d, gt, np.arange(T_SEEN)) < 5.0
    assert (bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y) == (100, 180)


def test_rotated_phone_video(person, model, tmp_path):
    """Frames stored sideways with a 90 degree display matrix in 'tkhd', as phones write them."""
    stored = [cv2.rotate(f, cv2.ROTATE_90_COUNTERCLOCKWISE) for f in person["frames"][:T_SEEN]]
    video = write_frames(tmp_path / "phone.mp4", stored)
    set_rotation(video, 90)
    info = run_import(
        video, model, camera_motion="STATIC", focal_px=F, save_result=str(tmp_path / "phone.npz")
    )
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert tuple(res.image_size) == (W, H) and res.valid.all()  # the picture as a player shows it
    assert _median_px(res.kp2d, person["gt"][:T_SEEN], np.arange(T_SEEN)) < 5.0


@pytest.mark.parametrize("degrees, corner", [(90, "top-right"), (180, "bottom-right"), (270, "bottom-left")])
def test_rotation_metadata_turns_the_picture_clockwise(tmp_path, degrees, corner):
    from watch_blender.core.perception.video import iter_frames, probe_video

    img = np.zeros((48, 64, 3), np.uint8)
    img[:12, :16] = 255  # a mark in the stored picture's top-left corner
    video = write_frames(tmp_path / "mark.mp4", [img] * 3)
    set_rotation(video, degrees)
    info = probe_video(video)
    assert info.rotation == degrees and (info.width, info.height) == ((48, 64) if degrees % 180 else (64, 48))
    frame = next(iter_frames(video, info=info))[1]
    h, w = frame.shape[:2]
    quads = {"top-left": frame[: h // 2, : w // 2], "top-right": frame[: h // 2, w // 2 :],
             "bottom-left": frame[h // 2 :, : w // 2], "bottom-right": frame[h // 2 :, w // 2 :]}  # fmt: skip
    assert max(quads, key=lambda k: quads[k].mean()) == corner


# --- unreadable files ------------------------------------------------------------------------


def _file(name: str, data: bytes):
    def make(folder: Path) -> str:
        (folder / name).write_bytes(data)
        return str(folder / name)

    return make


def _still(folder: Path) -> str:
    cv2.imwrite(str(folder / "still.png"), np.zeros((8, 8, 3), np.uint8))
    return str(folder / "still.png")


def _truncated(tmp_path):
    full = write_video(tmp_path / "full.mp4", 60, (64, 48))
    data = open(full, "rb").read()
    (tmp_path / "half.mp4").write_bytes(data[: len(data) // 2])
    return str(tmp_path / "half.mp4")


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda d: str(d / "missing.mp4"), "not found"),
        (_file("empty.mp4", b""), "could not be opened"),
        (_file("notes.mp4", b"not a video\n" * 50), "could not be opened"),
        (_truncated, "could not be opened"),  # mp4v files end with their index (moov): half has none
        (_still, "still image"),
        (lambda d: write_video(d / "one.mp4", 1, (64, 48)), "single picture"),
    ],
    ids=["missing", "empty", "text", "truncated", "image", "one-frame"],
)
def test_unreadable_videos_are_named(tmp_path, model, make, match):
    fails_cleanly(errors.VideoError, match, run_import, make(tmp_path), model)


def test_bad_side_inputs_are_named(tmp_path, model):
    video, kp, _ = keypoint_video(tmp_path, "v", 6)
    (tmp_path / "kp.json").write_text("{not json")
    fails_cleanly(errors.InputFormatError, "not readable JSON", run_import, video, model,
                  keypoints_file=str(tmp_path / "kp.json"))  # fmt: skip
    np.savez(tmp_path / "nobody.npz", keypoints=np.zeros((6, 17, 3)))
    fails_cleanly(errors.NoPersonError, "keypoint file", run_import, video, model,
                  keypoints_file=str(tmp_path / "nobody.npz"))  # fmt: skip
    (tmp_path / "net.onnx").write_bytes(b"\x00" * 100)
    fails_cleanly(errors.ModelFileError, "not a readable ONNX", api.import_video, video, keypoints_file=kp,
                  model_path=str(tmp_path / "net.onnx"))  # fmt: skip
    fails_cleanly(errors.InputFormatError, "keypoint file .* was not found", run_import, video, model,
                  keypoints_file=str(tmp_path / "absent.json"))  # fmt: skip
    fails_cleanly(errors.ModelFileError, "model file .* was not found", api.import_video, video,
                  keypoints_file=kp, model_path=str(tmp_path / "absent.onnx"))  # fmt: skip
    fails_cleanly(errors.InputFormatError, "threads", run_import, video, model, keypoints_file=kp, threads=-2)
    fails_cleanly(errors.InputFormatError, "frame range", run_import, video, model, keypoints_file=kp,
                  frame_start=4, frame_end=4)  # fmt: skip


# --- lengths, sizes and rates ----------------------------------------------------------------


@pytest.mark.parametrize("T, camera", [(2, "ESTIMATE"), (3, "STATIC"), (5, "ESTIMATE"), (10, "ESTIMATE")])
def test_very_short_videos(tmp_path, model, T, camera):
    video, kp, truth = keypoint_video(tmp_path, f"short{T}", T)
    info = run_import(
        video, model, keypoints_file=kp, camera_motion=camera, save_result=str(tmp_path / "r.npz")
    )
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert res.num_frames == T and res.valid.all() and res.frame_index.tolist() == list(range(T))
    np.testing.assert_allclose(res.kp2d[:, :17, :2], truth[:, :17, :2], atol=1e-3)
    assert (info["frame_start"], info["frame_end"]) == (1, T) and bpy.context.scene.frame_end == T


def test_a_longer_video_at_60_fps(tmp_path, model):
    T = 900
    video, kp, _ = keypoint_video(tmp_path, "long", T, (48, 48), fps=60.0)
    info = run_import(video, model, keypoints_file=kp, save_result=str(tmp_path / "long.npz"))
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    assert res.num_frames == T and res.fps == 60.0 and res.valid.all()
    assert np.all(np.isfinite(res.pelvis_w)) and bpy.context.scene.render.fps == 60
    assert bpy.context.scene.frame_end == T


@pytest.mark.parametrize("size", [(17, 33), (90, 160), (160, 90)], ids=["17x33", "portrait", "landscape"])
def test_odd_sizes(tmp_path, model, size):
    video, kp, _ = keypoint_video(tmp_path, "odd", 8, size)
    info = run_import(video, model, keypoints_file=kp, save_result=str(tmp_path / "odd.npz"))
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    # OpenCV's writer (every codec here) rounds odd sizes down to even: 17x33 is stored as 16x32
    assert tuple(res.image_size) == tuple(s - s % 2 for s in size) and res.num_frames == 8
    scene = bpy.context.scene
    assert (scene.render.resolution_x, scene.render.resolution_y) == tuple(res.image_size)


def test_variable_frame_rate(tmp_path, model):
    """30 frames: 10 at 1/30 s, 10 at 1/15 s, 10 at 1/30 s (an edited 'stts' table)."""
    video, kp, _ = keypoint_video(tmp_path, "vfr", 30)
    ts = media_timescale(video)
    set_frame_durations(video, [ts // 30] * 10 + [ts // 15] * 10 + [ts // 30] * 10)
    info = run_import(video, model, keypoints_file=kp, save_result=str(tmp_path / "vfr.npz"))
    from watch_blender.core.result import load_result

    res = load_result(info["result_path"])
    # every frame gets its row; the scene's rate is the average (frames / duration) ...
    assert res.num_frames == 30 and res.fps == pytest.approx(30 / (4 / 3), rel=1e-3)
    # ... while the model reads each frame at its own time (core.model.conditions)
    from watch_blender.core.perception.frontend import run_frontend

    obs = run_frontend(video, keypoints_file=kp, camera_source="static")
    expected = np.array([1 / 30] * 10 + [1 / 15] * 10 + [1 / 30] * 9)
    assert obs.times is not None and np.allclose(np.diff(obs.times), expected, atol=1e-3)
    const, _, _ = keypoint_video(tmp_path, "cfr", 12)
    assert run_frontend(const, keypoints_file=kp, frame_range=(0, 12), camera_source="static").times is None
    scene = bpy.context.scene
    assert scene.render.fps / scene.render.fps_base == pytest.approx(res.fps, rel=1e-4)


# --- Results and model files -----------------------------------------------------------------


def _arrays(**changes):
    res = known_result(T=6, source="r.mp4")
    d = {k: np.asarray(getattr(res, k)) for k in KEYS}
    d.update(changes)
    return d


@pytest.mark.parametrize(
    "arrays, match",
    [
        (_arrays(version=np.int64(FORMAT_VERSION + 1)), "newer than this add-on reads"),
        (_arrays(version=np.int64(0)), "not valid"),
        ({k: v for k, v in _arrays().items() if k != "cam_R"}, "missing key.*cam_R"),
        (_arrays(poses=np.zeros((6, 66))), "'poses' has shape"),
        (_arrays(trans=np.full((6, 3), np.nan)), "'trans' contains NaN"),
        (_arrays(cam_R=np.ones((6, 3, 3))), "not rotations"),
        (_arrays(frame_index=np.arange(6)[::-1].copy()), "strictly increasing"),
        (_arrays(source=np.array([{"a": 1}], dtype=object)), "not a readable Result"),
    ],
    ids=["newer", "version0", "missing", "shape", "nan", "rotation", "frames", "pickle"],
)
def test_malformed_results_are_named(tmp_path, arrays, match):
    path = tmp_path / "r.npz"
    np.savez(path, **arrays)
    fails_cleanly(errors.ResultFormatError, match, api.import_result, str(path))


def test_a_result_that_is_not_an_npz(tmp_path):
    (tmp_path / "r.npz").write_text("hello")
    fails_cleanly(errors.ResultFormatError, "not a Result .npz|not a readable", api.import_result,
                  str(tmp_path / "r.npz"))  # fmt: skip


def test_wrong_smplx_files_are_named(tmp_path, model):
    from test_body_model import synthetic_arrays

    res = known_result(T=6, source="r.mp4")
    (tmp_path / "smplx.npz").write_text("not an archive")
    fails_cleanly(errors.ModelFileError, "not a usable SMPL-X", api.import_result, res, mesh="SMPLX",
                  smplx_model_path=str(tmp_path / "smplx.npz"))  # fmt: skip
    smpl = synthetic_arrays()
    smpl["kintree_table"] = smpl["kintree_table"][:, :24]
    np.savez(tmp_path / "smpl.npz", **smpl)
    fails_cleanly(errors.ModelFileError, "24 joints", api.import_result, res, mesh="SMPLX",
                  smplx_model_path=str(tmp_path / "smpl.npz"))  # fmt: skip
    video, kp, _ = keypoint_video(tmp_path, "v", 4)
    # checked before the (long) analysis starts
    fails_cleanly(errors.InputFormatError, "SMPL-X model file", run_import, video, model, keypoints_file=kp,
                  mesh="SMPLX", smplx_model_path=str(tmp_path / "absent.npz"))  # fmt: skip


# --- cancelling ------------------------------------------------------------------------------


def test_cancel_at_every_stage_leaves_the_scene_untouched(person, model, tmp_path):
    from watch_blender.core.progress import CancelToken

    video = write_frames(tmp_path / "walk.mp4", person["frames"][:10])
    stages: list[str] = []

    def record(stage, fraction):
        if stage not in stages:
            stages.append(stage)

    run_import(video, model, progress_fn=record)  # BlazePose, camera tracking, network, scene
    assert {"Reading video", "Camera motion", "model", "network", "done", "scene"} <= set(stages), stages
    for stage in stages:
        fresh_file()
        token = CancelToken()

        def cancel_at(s, fraction, stage=stage, token=token):
            if s == stage:
                token.cancel()

        fails_cleanly(
            errors.Cancelled, "cancelled", run_import, video, model, progress_fn=cancel_at, cancel=token
        )


# --- memory --------------------------------------------------------------------------------


@pytest.mark.slow
def test_peak_memory_grows_by_less_than_a_frame_per_frame(tmp_path, model):
    """2k vs 20k frames of 128x128 video: a pipeline that kept decoded frames (48 kB each) would
    add at least that much per frame; the outputs alone (Result, keys) cost far less."""
    out = tmp_path / "mem.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_memory.py"), "--frames", "2000", "20000",
           "--size", "128", "--cache", str(tmp_path), "--json", str(out)] + (["--model", model] if model else [])  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    lo, hi = json.loads(out.read_text())
    assert hi["result_frames"] == 20000
    per_frame = {
        k: (hi[k] - lo[k]) * 2**20 / (hi["frames"] - lo["frames"])
        for k in ("pipeline_added_mb", "scene_added_mb")
    }
    frame_bytes = 128 * 128 * 3
    assert per_frame["pipeline_added_mb"] < 0.5 * frame_bytes, per_frame
    assert per_frame["scene_added_mb"] < 0.75 * frame_bytes, per_frame
