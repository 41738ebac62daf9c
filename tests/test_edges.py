"""Robust at the edges (issue 20): every case of docs/HARDENING.md ends in a named error, a warning
or a correct result, and a failed or interrupted job writes nothing.

The first half is core only (crafted .npz headers, JSON, CSV, tiny mp4v videos); the second half
drives the Blender side (the 'watch' command handler called with argv, as test_blender_cli does).
"""

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from known_motion import known_result, write_video
from mp4_edit import _find

from watch_blender.core import errors, import_warnings
from watch_blender.core.import_options import ImportOptions, check_focal_for_width
from watch_blender.core.perception import keypoint_files
from watch_blender.core.perception.camera_sources import read_gyro_csv
from watch_blender.core.perception.frontend import run_frontend
from watch_blender.core.perception.video import check_local_video
from watch_blender.core.result import KEYS, check_arrays, load_result, save_result
from watch_blender.core.safe_paths import is_remote_path

ROOT = Path(__file__).resolve().parents[1]


# --- helpers -----------------------------------------------------------------------------------


def _npy_header(shape, descr="<f8") -> bytes:
    fp = io.BytesIO()
    np.lib.format.write_array_header_1_0(fp, {"descr": descr, "fortran_order": False, "shape": shape})
    return fp.getvalue()


def add_fake_member(path, name, shape, data=b"\0" * 64, descr="<f8"):
    """Append a member whose npy header declares ``shape`` but holds only ``data``."""
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(name + ".npy", _npy_header(shape, descr) + data)


def result_file(tmp_path, name="r.npz", skip=(), **changes):
    res = known_result(T=6, source="r.mp4")
    d = {k: np.asarray(getattr(res, k)) for k in KEYS if k not in skip}
    d.update(changes)
    path = tmp_path / name
    np.savez(path, **d)
    return path


def faststart(path) -> None:
    """Move an mp4v file's index (moov) before its data (as web/phone files are), fixing chunk offsets."""
    data = bytearray(Path(path).read_bytes())
    moov, moov_size = _find(bytes(data), [b"moov"])
    box = bytearray(data[moov : moov + moov_size])
    stco, _ = _find(bytes(box), [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stco"])
    n = int.from_bytes(box[stco + 12 : stco + 16], "big")
    for i in range(n):
        at = stco + 16 + 4 * i
        box[at : at + 4] = (int.from_bytes(box[at : at + 4], "big") + moov_size).to_bytes(4, "big")
    mdat, _ = _find(bytes(data), [b"mdat"])
    rest = data[:moov] + data[moov + moov_size :]
    Path(path).write_bytes(bytes(rest[:mdat]) + bytes(box) + bytes(rest[mdat:]))


def person_keypoints(T, size=(64, 48), x0=32.0):
    """(T, 17, 3) a stick figure standing in the picture at x0."""
    w, h = size
    kp = np.zeros((T, 17, 3))
    ys = np.linspace(0.15 * h, 0.9 * h, 17)
    kp[..., 0] = x0 + np.linspace(-4, 4, 17)
    kp[..., 1] = ys
    kp[..., 2] = 0.9
    return kp


# --- bounded .npz reads ----------------------------------------------------------------------


def test_a_result_with_a_large_unknown_member_is_refused(tmp_path):
    path = result_file(tmp_path)
    add_fake_member(path, "junk", (2**28,))  # declares 2 GiB
    with pytest.raises(errors.ResultFormatError, match="unknown member 'junk' of 2 GiB.*1 MiB"):
        load_result(path)


def test_a_result_header_claiming_a_huge_array_is_refused_before_reading(tmp_path):
    path = result_file(tmp_path, skip=("poses",))
    add_fake_member(path, "poses", (10**12, 165))
    with pytest.raises(errors.ResultFormatError, match="declares 1000000000000 frames; at most 1000000"):
        load_result(path)
    path = result_file(tmp_path, "b.npz", skip=("poses",))
    add_fake_member(path, "poses", (6, 165), data=b"\0" * 10)  # a header larger than its data
    with pytest.raises(errors.ResultFormatError, match="damaged"):
        load_result(path)
    path = result_file(tmp_path, "c.npz", skip=("contact",))
    add_fake_member(path, "contact", (6, 6), descr="|O")
    with pytest.raises(errors.ResultFormatError, match="Python objects"):
        load_result(path)


def test_keypoint_and_smplx_files_are_bounded_too(tmp_path):
    path = tmp_path / "kp.npz"
    np.savez(path, frame_index=np.arange(3))
    add_fake_member(path, "keypoints", (10**9, 17, 3))
    with pytest.raises(errors.InputFormatError, match="above the limit"):
        keypoint_files.load_keypoints(path)
    np.savez(path, keypoints=np.zeros((3, 17, 3)))
    add_fake_member(path, "extra", (2**27,))
    with pytest.raises(errors.InputFormatError, match="unknown member 'extra'"):
        keypoint_files.load_keypoints(path)
    from test_body_model import synthetic_arrays

    from watch_blender.core.body_model import load_smplx_model

    a = synthetic_arrays()
    del a["posedirs"]
    np.savez(tmp_path / "smplx.npz", **a)
    add_fake_member(tmp_path / "smplx.npz", "posedirs", (10**6, 3, 486))
    with pytest.raises(errors.ModelFileError, match="limit"):
        load_smplx_model(tmp_path / "smplx.npz")


# --- value ranges of a Result ----------------------------------------------------------------


def _data(**changes):
    res = known_result(T=6, source="r.mp4")
    d = {k: np.asarray(getattr(res, k)) for k in KEYS}
    d.update(changes)
    return d


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"cam_t": np.full((6, 3), 1e300)}, "'cam_t' has positions .* at most 10000 m"),
        ({"focal_px": np.float64(1e-300)}, "'focal_px' .* field of view outside 5..170"),
        ({"focal_px": np.float64(1e9)}, "'focal_px'"),
        ({"mocap_framerate": np.float64(1e9)}, "'mocap_framerate' .* 1..1000 fps"),
        ({"image_size": np.array([10**9, 10**9])}, "'image_size' .* 16..16384"),
        ({"frame_index": np.arange(6) + 2**62}, "'frame_index' must be video frame numbers"),
        ({"body_scale": np.float64(1e6)}, "'body_scale'"),
        ({"contact": np.full((6, 6), 7.0, np.float32)}, "'contact'"),
    ],
    ids=["positions", "focal-tiny", "focal-huge", "fps", "image", "frame-index", "scale", "contact"],
)
def test_absurd_but_finite_result_values_are_named(changes, match):
    with pytest.raises(errors.ResultFormatError, match=match):
        check_arrays(_data(**changes))


# --- keypoint JSON and gyro CSV --------------------------------------------------------------


def _kp_json(tmp_path, keypoints, frame=0, raw=None):
    p = tmp_path / "kp.json"
    p.write_text(raw if raw is not None else json.dumps([{"frame": frame, "keypoints": keypoints}]))
    return str(p)


TRIPLES = [[10.0, 20.0, 0.9]] * 17


@pytest.mark.parametrize(
    "keypoints, raw, match",
    [
        ([[10, 20, 0.9]] * 16 + [[1, 2]], None, "keypoint 16 has 2 values"),
        (["a"] * 51, None, "must be numbers, got str"),
        ({"x": 1}, None, "must be a list"),
        (None, None, "must be a list"),
        ([[10, 20, None]] + TRIPLES[1:], None, "must be numbers, got NoneType"),
        (None, '[{"frame": 0, "keypoints": [' + ", ".join(["Infinity"] * 51) + "]}]", "not readable JSON"),
        ([1e300] * 51, None, "coordinates"),
        (TRIPLES, '[{"frame": "x", "keypoints": []}]', "'frame'"),
        (TRIPLES, '{"frames": 3}', "expected a COCO results list"),
    ],
    ids=["ragged", "strings", "dict", "null", "null-value", "infinity", "huge", "frame", "frames-not-list"],
)
def test_bad_keypoint_json_is_named(tmp_path, keypoints, raw, match):
    with pytest.raises(errors.InputFormatError, match=match):
        keypoint_files.load_keypoints(_kp_json(tmp_path, keypoints, raw=raw))


@pytest.mark.parametrize(
    "rows, match",
    [
        ("frame,wx,wy,wz\ninf,0,0,0\n", "frame 'inf' is not a whole video frame number"),
        ("frame,wx,wy,wz\n0,1e300,0,0\n", "beyond any gyroscope"),
        ("frame,wx,wy,wz\n0,nan,0,0\n", "NaN or infinite"),
        ("frame,wx,wy,wz\n1.5,0,0,0\n", "not a whole video frame number"),
        ("frame,rx,ry,rz\n0,40,0,0\n", "rotation vectors are radians"),
    ],
    ids=["frame-inf", "rate-1e300", "nan", "fraction", "rotvec"],
)
def test_bad_gyro_csv_is_named_before_any_work(tmp_path, rows, match):
    p = tmp_path / "gyro.csv"
    p.write_text(rows)
    with pytest.raises(errors.InputFormatError, match=match):
        read_gyro_csv(p)
    t = time.monotonic()
    with pytest.raises(errors.InputFormatError, match=match):  # ImportOptions.validate, before the video
        ImportOptions(camera_motion="GYRO", gyro_csv=str(p)).validate()
    assert time.monotonic() - t < 1.0


# --- focal length options --------------------------------------------------------------------


@pytest.mark.parametrize(
    "opts", [{"focal_px": 1e-9}, {"focal_px": 1e12}, {"fov_deg": 179.0}, {"fov_deg": 2.0}, {"focal_px": True}]
)
def test_focal_and_fov_outside_what_blender_can_match_are_refused(opts):
    with pytest.raises(errors.InputFormatError, match="focal_px|fov_deg"):
        ImportOptions(**opts).validate()


def test_focal_is_checked_against_the_video_width():
    assert check_focal_for_width(500.0, 640) == 500.0
    with pytest.raises(errors.InputFormatError, match="field of view"):
        check_focal_for_width(100_000.0, 640)  # 0.37 degrees
    with pytest.raises(errors.InputFormatError, match="field of view"):
        check_focal_for_width(1.0, 640)


# --- untrusted paths -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    ["\\\\host\\share\\clip.mp4", "//host/share/clip.mp4", "http://example.com/clip.mp4",
     "file:///tmp/clip.mp4", "smb://host/clip.mp4", "\\\\?\\UNC\\host\\share\\x.mp4"],
)  # fmt: skip
def test_network_paths_are_refused(path):
    assert is_remote_path(path)
    with pytest.raises(errors.VideoError, match="network path or URL"):
        check_local_video(path)


def test_local_paths_must_be_regular_video_files(tmp_path):
    assert not is_remote_path("C:\\videos\\clip.mp4") and not is_remote_path("/tmp/clip.mp4")
    (tmp_path / "notes.mp4").write_text("not a video")
    with pytest.raises(errors.VideoError, match="could not be opened"):
        check_local_video(tmp_path / "notes.mp4")
    with pytest.raises(errors.VideoError, match="folder"):
        check_local_video(tmp_path)
    with pytest.raises(errors.VideoError, match="not a regular file|not found"):
        check_local_video("/dev/zero")
    video = write_video(tmp_path / "v.mp4", 4, (64, 48))
    assert check_local_video(video) == os.path.abspath(video)


# --- perception warnings ---------------------------------------------------------------------


def test_a_cut_faststart_mp4_says_how_many_frames_it_decoded(tmp_path):
    T = 240
    video = write_video(tmp_path / "full.mp4", T, (64, 48))
    faststart(video)
    data = Path(video).read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(0.3 * len(data))])
    np.savez(tmp_path / "kp.npz", keypoints=person_keypoints(T))
    obs = run_frontend(str(cut), keypoints_file=str(tmp_path / "kp.npz"), camera_source="static")
    assert 0 < len(obs) < T
    assert any(f"Only {len(obs)} of the {T} frames" in w for w in obs.warnings), obs.warnings
    # the whole import stores the warning in the Result: a Result read back from its .npz has it
    from watch_blender.core.pipeline import run_pipeline

    res = run_pipeline(
        str(cut), ImportOptions(camera_motion="STATIC"), keypoints_file=str(tmp_path / "kp.npz")
    )
    assert res.num_frames == len(obs) and f"Only {len(obs)} of the {T} frames" in res.warnings
    back = load_result(save_result(tmp_path / "cut.npz", res))
    assert back.warnings == res.warnings
    assert any(f"Only {len(obs)} of the {T} frames" in w for w in import_warnings.warnings_of(back))


def test_two_people_in_view_say_which_was_taken(tmp_path):
    T = 8
    video = write_video(tmp_path / "v.mp4", T, (96, 48))
    big = person_keypoints(T, (96, 48), x0=70.0)
    small = person_keypoints(T, (96, 48), x0=20.0)
    small[..., 1] = 24 + (small[..., 1] - 24) * 0.5  # smaller: the right-hand, larger person wins
    np.savez(tmp_path / "kp.npz", keypoints=np.stack([big, small], 1))
    obs = run_frontend(video, keypoints_file=str(tmp_path / "kp.npz"), camera_source="static")
    (w,) = [w for w in obs.warnings if "Several people" in w]
    assert "on 8 of 8 frames" in w and "the one on the right" in w


def test_several_people_seen_by_the_detector_say_which_was_taken():
    from watch_blender.core.perception.frontend import detector_crowd_warning

    assert detector_crowd_warning([]) == "" and detector_crowd_warning([(1, 0.5), (0, 0.5)]) == ""
    w = detector_crowd_warning([(2, 0.0), (1, 0.5), (3, 0.0), (0, 0.5)])
    assert w.startswith("Several people are in view on 2 of the 4 frames where the person detector ran")
    assert "up to 3" in w and "the one on the left" in w and "was tracked" in w


def _two_people_file(tmp_path, T, size=(96, 48), absent=0):
    """A keypoint file with a large person at the right edge (x 80) stored first and a small one
    near the centre (x 44, the picture's centre is 48) stored second; nobody on the first ``absent`` frames."""
    big = person_keypoints(T, size, x0=80.0)
    small = person_keypoints(T, size, x0=44.0)
    small[..., 1] = 24 + (small[..., 1] - 24) * 0.5
    kp = np.stack([big, small], 1)
    kp[:absent] = 0.0
    np.savez(tmp_path / "kp.npz", keypoints=kp)
    return str(tmp_path / "kp.npz")


@pytest.mark.parametrize(
    "person, x, rule",
    [
        ("largest", 80.0, "the largest, most clearly seen"),
        ("central", 44.0, "nearest the picture's centre"),
        (0, 44.0, "person 0 from the left"),
        ("1", 80.0, "person 1 from the left"),  # a digit string, as the CLI passes it
    ],
)
def test_the_person_option_picks_who_is_tracked(tmp_path, person, x, rule):
    T = 6
    video = write_video(tmp_path / "v.mp4", T, (96, 48))
    kp = _two_people_file(tmp_path, T)
    obs = run_frontend(video, keypoints_file=kp, camera_source="static", person=person)
    assert obs.person_valid.all()
    np.testing.assert_allclose(np.median(obs.kp2d[:, :17, 0], axis=1), x)
    (w,) = [w for w in obs.warnings if "Several people" in w]
    assert rule in w and "--person largest, central or N" in w, w


def test_the_person_option_reaches_the_pipeline(tmp_path):
    from watch_blender.core.pipeline import observe

    T = 6
    video = write_video(tmp_path / "v.mp4", T, (96, 48))
    kp = _two_people_file(tmp_path, T)
    for person, x in (("largest", 80.0), (0, 44.0), ("central", 44.0)):
        obs = observe(video, ImportOptions(camera_motion="STATIC", person=person), keypoints_file=kp)
        np.testing.assert_allclose(np.median(obs.kp2d[:, :17, 0], axis=1), x)


def test_a_person_index_beyond_the_people_found_is_named(tmp_path):
    T = 8
    video = write_video(tmp_path / "v.mp4", T, (96, 48))
    kp = _two_people_file(tmp_path, T, absent=3)  # the first frame with anyone is video frame 3
    with pytest.raises(errors.PersonIndexError, match="2 people were found on video frame 3") as e:
        run_frontend(video, frame_range=(1, T), keypoints_file=kp, camera_source="static", person=2)
    assert (e.value.index, e.value.found) == (2, 2) and "Give 0..1" in str(e.value)
    assert isinstance(e.value, errors.InputFormatError)  # shown like any other bad option


@pytest.mark.parametrize("person", ["left", "", "-1", -1, 1.0, True, None, "1.5", "\u0663"])
def test_a_bad_person_option_names_the_allowed_values(tmp_path, person):
    with pytest.raises(errors.InputFormatError, match="'largest', 'central' or a whole number >= 0"):
        ImportOptions(person=person).validate()
    with pytest.raises(errors.InputFormatError, match="--person"):
        run_frontend(str(tmp_path / "not_read.mp4"), person=person)  # refused before the video is opened


def test_good_person_options_are_read_as_rule_or_index():
    from watch_blender.core.perception.person_track import parse_person

    assert [parse_person(v) for v in ("largest", " Central ", 0, "3", np.int64(2))] == [
        "largest",
        "central",
        0,
        3,
        2,
    ]
    assert ImportOptions().person == "largest" and ImportOptions(person="2").validate()


def test_keypoints_far_off_the_image_are_not_a_person(tmp_path):
    T = 6
    video = write_video(tmp_path / "v.mp4", T, (64, 48))
    kp = person_keypoints(T)
    kp[..., :2] *= 1e4  # within the file's limits, far outside this picture
    np.savez(tmp_path / "kp.npz", keypoints=kp)
    with pytest.raises(errors.NoPersonError):
        run_frontend(video, keypoints_file=str(tmp_path / "kp.npz"), camera_source="static")
    kp = person_keypoints(T)
    kp[:2, 0, 0] = -2.0  # a nose just outside the left edge on 2 frames
    np.savez(tmp_path / "kp.npz", keypoints=kp)
    obs = run_frontend(video, keypoints_file=str(tmp_path / "kp.npz"), camera_source="static")
    assert obs.person_valid.all()
    assert any("outside the 64 x 48 picture on 2 of 6 frames" in w for w in obs.warnings), obs.warnings


def test_a_person_seen_on_few_frames_is_a_warning():
    res = known_result(T=10, source="r.mp4")
    res.valid[:] = False
    res.valid[:3] = True
    res.kp2d[~res.valid] = 0
    ws = import_warnings.warnings_of(res)
    assert any("found on only 3 of 10 frames" in w for w in ws), ws
    import_warnings.attach(res, ["from the video"])
    assert import_warnings.warnings_of(res)[0] == "from the video"


def test_onnxruntime_leaves_no_session_file(tmp_path):
    code = (
        "from watch_blender.core.ort_quiet import import_onnxruntime; ort = import_onnxruntime();"
        "from watch_blender.core.model.model_file import load_model; load_model(None)"
    )
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert os.listdir(tmp_path) == []


# --- the Blender side -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def bpy_mod():
    return pytest.importorskip("bpy")


@pytest.fixture(scope="module")
def watch_command(bpy_mod):
    from blender_helpers import registered_addon

    captured: dict = {}
    with registered_addon("edgetest", commands=captured):
        yield captured["watch"]


@pytest.fixture
def take(tmp_path, bpy_mod):
    from blender_helpers import fresh_file

    fresh_file()
    video = write_video(tmp_path / "take.mp4", 12, (64, 48))
    res = known_result(T=12, seed=3, source="take.mp4")
    return res, save_result(tmp_path / "take.npz", res), video


def _listing(folder) -> dict:
    return {p.name: p.read_bytes() for p in Path(folder).iterdir() if p.is_file()}


def _slow_pipeline(video_path, options, progress_fn, cancel, info=None):
    for _ in range(2000):  # 20 s unless cancelled
        progress_fn("Reading video", 0.1)
        time.sleep(0.01)
    raise AssertionError("not cancelled")


def _interrupt_soon(times=3, after=0.3) -> threading.Thread:
    def fire():
        time.sleep(after)
        for _ in range(times):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)

    thread = threading.Thread(target=fire, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def stray_sigint():
    """SIGINTs that arrive after the command returned are counted here, not turned into KeyboardInterrupt."""
    seen = []
    previous = signal.signal(signal.SIGINT, lambda *a: seen.append(a))
    yield seen
    signal.signal(signal.SIGINT, previous)


@pytest.mark.blender
def test_ctrl_c_three_times_during_the_analysis_exits_130_and_writes_nothing(
    watch_command, take, tmp_path, monkeypatch, capsys, stray_sigint
):
    from watch_blender.addon import job_runner

    _, npz, video = take
    monkeypatch.setattr(job_runner, "run_pipeline", _slow_pipeline)
    (tmp_path / "out.blend").write_bytes(b"the user's file")
    before = _listing(tmp_path)
    handler = signal.getsignal(signal.SIGINT)
    thread = _interrupt_soon()
    t = time.monotonic()
    rc = watch_command(["import", video, "--out", str(tmp_path / "out.blend"), "--save-result",
                        str(tmp_path / "take.npz"), "--export-bvh", str(tmp_path / "m.bvh")])  # fmt: skip
    elapsed = time.monotonic() - t
    thread.join()
    assert rc == 130 and elapsed < 0.3 + 1.0
    assert signal.getsignal(signal.SIGINT) is handler  # the previous handler is back
    assert "cancelled" in capsys.readouterr().err
    assert _listing(tmp_path) == before  # the old .blend and Result untouched, nothing new


@pytest.mark.blender
@pytest.mark.parametrize(
    "stage", ["load_result", "build_scene", "export_motion", "render_preview", "save_blend"]
)
def test_ctrl_c_at_each_later_stage_writes_nothing(
    watch_command, take, tmp_path, monkeypatch, stage, stray_sigint
):
    from watch_blender.addon import api, export, scene_build

    _, npz, video = take
    owner = {"load_result": api.result_io, "build_scene": scene_build, "export_motion": export,
             "render_preview": api, "save_blend": api}[stage]  # fmt: skip
    real = getattr(owner, stage)

    def interrupted(*a, **k):
        os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(owner, stage, interrupted)
    (tmp_path / "out.blend").write_bytes(b"the user's file")
    before = _listing(tmp_path)
    rc = watch_command(["import-result", npz, "--out", str(tmp_path / "out.blend"), "--render",
                        str(tmp_path / "p.png"), "--export-fbx", str(tmp_path / "m.fbx")])  # fmt: skip
    assert rc == 130
    assert _listing(tmp_path) == before


@pytest.mark.blender
def test_python_dash_m_stops_on_ctrl_c(take, tmp_path):
    _, npz, video = take
    code = (
        "import sys, time; from watch_blender.addon import cli, job_runner\n"
        "def slow(v, o, p, c, info=None):\n"
        "    while True:\n"
        "        p('Reading video', 0.1); time.sleep(0.01)\n"
        "job_runner.run_pipeline = slow\n"
        f"sys.argv = ['watch', 'import', {video!r}, '--out', {str(tmp_path / 'o.blend')!r}]\n"
        "cli.main()\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)  # fmt: skip
    try:
        line = p.stdout.readline()  # the first progress line: the job is running
        assert "[watch]" in line, line + p.stderr.read()
        t = time.monotonic()
        for _ in range(3):
            p.send_signal(signal.SIGINT)
            time.sleep(0.05)
        rc = p.wait(timeout=30)
        assert rc == 130 and time.monotonic() - t < 1.5
    finally:
        p.kill()
    assert not (tmp_path / "o.blend").exists()


@pytest.mark.blender
@pytest.mark.parametrize(
    "args, match",
    [
        (["--out", "x.txt"], "must end in .blend or .npz"),
        (["--out", "{tmp}"], "is a folder"),
        (["--out", "/proc/watch_test.blend"], "cannot write in '/proc'"),
        (["--out", "{tmp}/s.blend", "--render", "/proc/p.png"], "cannot write in '/proc'"),
        (["--out", "{tmp}/s.blend", "--export-fbx", "{tmp}/m.obj"], "must end in .fbx"),
    ],
    ids=["txt", "folder", "proc", "render-proc", "extension"],
)
def test_bad_output_paths_fail_before_the_analysis(
    watch_command, take, tmp_path, monkeypatch, capsys, args, match
):
    from watch_blender.addon import job_runner

    _, _, video = take
    calls = []
    monkeypatch.setattr(job_runner, "run_pipeline", lambda *a, **k: calls.append(a))
    before = _listing(tmp_path)
    argv = ["import", video, "--save-result", str(tmp_path / "kept.npz")] * ("--save-result" not in args)
    argv = (argv or ["import", video]) + [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert watch_command(argv) == 1
    assert match in capsys.readouterr().err
    assert calls == [] and _listing(tmp_path) == before


@pytest.mark.blender
def test_overwriting_leaves_no_backup_or_temporaries(watch_command, take, tmp_path):
    _, npz, video = take
    out = tmp_path / "out"
    for _ in range(2):
        assert watch_command(["import-result", npz, "--out", str(out / "s.blend"), "--export-bvh",
                              str(out / "m.bvh")]) == 0  # fmt: skip
    assert sorted(os.listdir(out)) == ["m.bvh", "s.blend"]  # no s.blend1, no .s.watch-*.blend


@pytest.mark.blender
def test_a_result_source_that_is_not_a_local_video_is_not_opened(take, tmp_path, bpy_mod):
    from watch_blender.addon import api

    res, _, video = take
    (tmp_path / "secret.txt").write_text("private")
    for source in (str(tmp_path / "secret.txt"), "\\\\host\\share\\take.mp4", "//host/share/take.mp4"):
        res.source = source
        info = api.import_result(res)
        cam = bpy_mod.data.objects[info["camera"]]
        assert all(b.clip is None for b in cam.data.background_images), source
        assert not any(m.filepath.endswith("secret.txt") for m in bpy_mod.data.movieclips)
    with pytest.raises(errors.VideoError, match="network path"):
        api.import_result(res, video_path="//host/share/take.mp4")


@pytest.mark.blender
def test_fbx_reimports_on_frames_1_to_n_with_the_camera(take, tmp_path, bpy_mod):
    from blender_helpers import evaluated_joints

    from watch_blender.addon import api, export

    res, _, video = take
    info = api.import_result(res, video_path=video)
    arm, cam = bpy_mod.data.objects[info["armature"]], bpy_mod.data.objects[info["camera"]]
    path = export.export_fbx(arm, tmp_path / "m.fbx")
    assert bpy_mod.context.scene.frame_start == 1  # the scene and its keys are as they were
    before = {o.name for o in bpy_mod.data.objects}
    bpy_mod.ops.import_scene.fbx(filepath=path)  # Blender's defaults
    new = [o for o in bpy_mod.data.objects if o.name not in before]
    back = next(o for o in new if o.type == "ARMATURE")
    back_cam = next(o for o in new if o.type == "CAMERA")
    assert tuple(back.animation_data.action.frame_range) == (1.0, 12.0)
    assert tuple(back_cam.animation_data.action.frame_range) == (1.0, 12.0)
    for f in (1, 7, 12):
        assert np.abs(evaluated_joints(back, f) - evaluated_joints(arm, f)).max() < 0.01
        bpy_mod.context.scene.frame_set(f)
        a, b = np.array(cam.matrix_world), np.array(back_cam.matrix_world)
        assert np.abs(a[:3, 3] - b[:3, 3]).max() < 1e-3
        assert (
            np.abs(
                a[:3, :3] / np.linalg.norm(a[:3, :3], axis=0) - b[:3, :3] / np.linalg.norm(b[:3, :3], axis=0)
            ).max()
            < 1e-3
        )


@pytest.mark.blender
def test_bvh_y_up_reimports_with_blenders_defaults(take, tmp_path, bpy_mod):
    from blender_helpers import evaluated_joints

    from watch_blender.addon import api, export

    res, _, video = take
    info = api.import_result(res, video_path=video)
    arm = bpy_mod.data.objects[info["armature"]]
    path = export.export_bvh(arm, tmp_path / "y.bvh", up="Y")
    before = {o.name for o in bpy_mod.data.objects}
    bpy_mod.ops.import_anim.bvh(filepath=path, update_scene_fps=False, update_scene_duration=False)
    (back,) = [o for o in bpy_mod.data.objects if o.name not in before]
    for f in (1, 6, 12):
        assert np.abs(evaluated_joints(back, f) - evaluated_joints(arm, f)).max() < 0.01
