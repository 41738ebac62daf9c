"""The installable extension: scripts/build_extension.py builds the linux-x64 zip, Blender's own
tool validates it, and a fresh process installs it into an empty user folder, enables it and runs
the installed copy (with OpenCV, onnxruntime and scipy only from the bundled wheels, no mediapipe):
keypoints on a photograph, a Result import, and the video import operator on 20 frames (the
bundled sample and model when they exist, else a rendered clip and an untrained tiny model).

The build downloads the run-time wheels once into cache/wheels/ (about 180 MB); without network
and without that cache the build fails, and so do these tests.
"""

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from known_motion import known_result

from scripts import build_extension as be
from watch_blender.core.result import save_result

bpy = pytest.importorskip("bpy")

pytestmark = [pytest.mark.blender, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
PLATFORM = "linux-x64"
SAMPLE_VIDEO = ROOT / "samples" / "sample.mp4"
WATCH_MODEL = ROOT / "watch_blender" / "core" / "assets" / "watch_small.onnx"
VIDEO_FRAMES = 20


# --- the script's pieces (fast) --------------------------------------------------------------


def test_manifest_round_trips_through_toml():
    source = be.read_manifest()
    wheels = ["a-1.0-cp311-cp311-win_amd64.whl", "b-2.0-cp37-abi3-win_amd64.whl"]
    data = be.platform_manifest(source, be.PLATFORMS["windows-x64"], wheels)
    back = tomllib.loads(be.toml_dumps(data))
    assert back == data
    assert back["platforms"] == ["windows-x64"]
    assert back["wheels"] == [f"./wheels/{w}" for w in wheels]
    assert back["version"] == source["version"] and back["permissions"] == source["permissions"]


def test_cached_wheel_matches_name_and_version(tmp_path):
    (tmp_path / "opencv_python_headless-4.11.0.86-cp37-abi3-win_amd64.whl").write_bytes(b"")
    (tmp_path / "scipy-1.15.2-cp311-cp311-win_amd64.whl").write_bytes(b"")
    assert be.cached_wheel(tmp_path, "opencv-python-headless", "4.11.0.86") is not None
    assert be.cached_wheel(tmp_path, "scipy", "1.15.3") is None
    assert be.cached_wheel(tmp_path, "onnxruntime", "1.32.0") is None


def test_abi3_and_pure_wheels_serve_later_pythons():
    assert be.serves_later_pythons("opencv_python_headless-4.11.0.86-cp37-abi3-manylinux2014_x86_64.whl")
    assert be.serves_later_pythons("pkg-1.0-py3-none-any.whl")
    assert not be.serves_later_pythons("scipy-1.15.3-cp311-cp311-win_amd64.whl")


def test_blazepose_models_are_regenerated_when_missing(tmp_path):
    pytest.importorskip("mediapipe")  # the converter reads the .tflite files from the mediapipe wheel
    paths = be.ensure_blazepose_models(tmp_path / "blazepose")
    assert [p.name for p in paths] == list(be.BLAZEPOSE_FILES)
    assert all(p.stat().st_size > 1_000_000 for p in paths)


# --- the built zip --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    cmd = [sys.executable, str(ROOT / "scripts" / "build_extension.py"), "--platform", PLATFORM,
           "--out", str(out), "--staging", str(out / "staging"), "--wheel-cache", str(ROOT / "cache" / "wheels")]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert p.returncode == 0, (
        f"build failed (network or cache/wheels needed):\n{p.stdout[-3000:]}{p.stderr[-3000:]}"
    )
    (zip_path,) = out.glob("*.zip")
    return zip_path


def test_zip_is_named_and_validated(built):
    version = be.read_manifest()["version"]
    assert built.name == f"watch_blender-{version}-{PLATFORM}.zip"
    p = subprocess.run([sys.executable, str(be.blender_ext_tool()), "validate", str(built)],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr


def test_zip_holds_the_runtime_files_and_only_the_needed_wheels(built):
    with zipfile.ZipFile(built) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["platforms"] == [PLATFORM]
    wheels = [w.removeprefix("./") for w in manifest["wheels"]]
    assert set(wheels) == {n for n in names if n.startswith("wheels/")}
    dists = {}
    for w in wheels:
        dist, version, py, abi = Path(w).name.split("-")[:4]
        dists.setdefault(dist.lower(), set()).add((version, py if abi != "abi3" else "abi3"))
        assert "manylinux" in w and w.endswith("x86_64.whl")
    expected = {}
    for name, version in be.PLATFORMS[PLATFORM].pins().items():
        tags = {"abi3"} if name == "opencv-python-headless" else {"cp311", "cp313"}  # abi3: one file for both
        expected[name.replace("-", "_")] = {(version, t) for t in tags}
    assert dists == expected
    assert not {"numpy", "mediapipe", "torch"} & set(dists)
    for f in ("__init__.py", "__main__.py", "operators/registration.py", "operators/import_video.py",
              "addon/cli.py", "core/pipeline.py",
              "core/perception/blazepose_onnx.py", "core/assets/default_body.npz",
              "core/assets/blazepose/pose_detection.onnx", "core/assets/blazepose/pose_landmark_full.onnx"):  # fmt: skip
        assert f in names, f
    assert ("core/assets/watch_small.onnx" in names) == WATCH_MODEL.is_file()
    not_shipped = ("training/", "evaluation/", "core/training/", "core/evaluation/", "tests/", "scripts/",
                   "benchmarks/", "docs/", "cache/")  # fmt: skip
    assert not [n for n in names if n.startswith(not_shipped)]
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc") or Path(n).name.startswith(".")]


def _astronaut_bgr(path: Path) -> Path:
    from skimage import data  # a real photograph of a person (test-only dependency)

    np.save(path, np.ascontiguousarray(data.astronaut()[:, :, ::-1]))
    return path


def _render_walk(path: Path, T: int = VIDEO_FRAMES, W: int = 640, H: int = 360) -> Path:
    """An mp4 of the CC0 body walking in a textured room before a panning camera (Workbench)."""
    from training.render.bodies import walking_body
    from training.render.camera_paths import smooth_path
    from training.render.room import BodySpec, RoomSpec, render_room_clip

    body = walking_body(T, position=(0.3, 1.5, 4.0), swing_rad=0.5)
    R, c = smooth_path(T, pan_deg_s=6, start_deg=(0, -8, 0), shake_deg=0.3, seed=1)
    try:
        render_room_clip(str(path), R, c, 520.0, W, H, 30.0, RoomSpec(texture_px=256),
                         BodySpec(body.vertices, body.faces, body.strip_v), antialias="OFF")  # fmt: skip
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    return path


@pytest.fixture(scope="module")
def video_and_model(tmp_path_factory):
    """(video, model or None): the bundled sample and model when both exist; else a rendered
    clip and an untrained tiny model that the probe puts into the installed copy's assets, so
    the whole run-time chain is exercised from the package either way."""
    if SAMPLE_VIDEO.is_file() and WATCH_MODEL.is_file():
        return SAMPLE_VIDEO, None
    from model_helpers import tiny_model_path  # torch: build/test only

    tmp = tmp_path_factory.mktemp("clip")
    video = SAMPLE_VIDEO if SAMPLE_VIDEO.is_file() else _render_walk(tmp / "walk.mp4")
    return video, None if WATCH_MODEL.is_file() else tiny_model_path()


def test_installs_into_a_clean_user_folder_and_runs_from_there(built, video_and_model, tmp_path):
    user = tmp_path / "user"
    report_path = tmp_path / "report.json"
    npz = save_result(tmp_path / "ext.npz", known_result(T=6, source="ext.mp4"))
    video, test_model = video_and_model
    cmd = [sys.executable, str(ROOT / "tests" / "extension_probe.py"), str(built), str(report_path),
           "--result", str(npz), "--image", str(_astronaut_bgr(tmp_path / "astronaut.npy")),
           "--video", str(video), "--frames", str(VIDEO_FRAMES),
           "--modules", ",".join(be.IMPORT_NAMES[n] for n in be.RUNTIME_WHEELS)]  # fmt: skip
    if test_model is not None:
        cmd += ["--test-model", str(test_model)]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "WATCH_BLAZEPOSE_ONNX_DIR")}
    env["BLENDER_USER_RESOURCES"] = str(user)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    log = p.stdout[-3000:] + p.stderr[-3000:]
    assert report_path.is_file(), log
    report = json.loads(report_path.read_text())
    steps = report["steps"]
    failed = {k: v["error"] for k, v in steps.items() if not v["ok"]}
    assert not failed, json.dumps(failed, indent=1) + log
    assert p.returncode == 0 and report.get("done"), log

    ext_dir = Path(report["extensions_dir"]).resolve()
    assert ext_dir.is_relative_to(user.resolve())
    installed = ext_dir / "user_default" / "watch_blender"
    assert steps["install"]["value"] == {"result": ["FINISHED"], "enabled": True}
    for what, f in steps["files"]["value"].items():  # the add-on, both operators, core: all installed
        assert Path(f).resolve().is_relative_to(installed), (what, f)
    assert steps["operators"]["value"] == [True, True]
    site = ext_dir / ".local"
    for name, pin in be.RUNTIME_WHEELS.items():
        mod = steps["wheels"]["value"][be.IMPORT_NAMES[name]]
        assert Path(mod["file"]).resolve().is_relative_to(site), (name, mod)
        assert pin.startswith(mod["version"]), (name, mod)  # cv2 says 4.11.0 for 4.11.0.86
    assert steps["mediapipe_absent"]["value"] is True

    pose = steps["blazepose"]["value"]
    assert Path(pose["module"]).resolve().is_relative_to(installed)
    assert pose["found"] and pose["seen"] >= 8, pose  # upper body of the astronaut

    objs = steps["result_import"]["value"]["objects"]
    assert steps["result_import"]["value"]["result"] == ["FINISHED"]
    assert sorted(objs.values()) == ["ARMATURE", "CAMERA", "MESH"], objs  # the CC0 body by default

    assert steps["model"]["value"] == ("test" if test_model is not None else "bundled")
    video = steps["video_import"]["value"]
    assert video["result"] == ["FINISHED"], video
    assert sorted(t for t in video["objects"].values() if t in ("ARMATURE", "CAMERA")) == [
        "ARMATURE",
        "CAMERA",
    ]
    assert video["action"] is not None, video
    assert video["frame_range"][1] - video["frame_range"][0] + 1 == VIDEO_FRAMES, video
