"""The Result format (core.result): construction from W quantities, AMASS meaning, .npz I/O and checks."""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from known_motion import known_motion, known_result

from watch_blender.core import frames, geometry, result, skeleton
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import ResultFormatError


def test_from_world_fills_amass_keys_in_b():
    m = known_motion(T=40, seed=1)
    rest = default_rest_joints()
    r = result.result_from_world(rest_joints=rest, source="walk.mp4", **m)
    assert r.poses.shape == (40, 165) and r.trans.shape == (40, 3) and r.num_frames == 40
    root_b = geometry.axis_angle_to_matrix(r.poses[:, :3])
    assert np.allclose(root_b, frames.W_TO_B @ m["local_rot"][:, 0], atol=1e-9)
    assert np.allclose(
        geometry.axis_angle_to_matrix(r.poses[:, 3:66].reshape(40, 21, 3)), m["local_rot"][:, 1:], atol=1e-9
    )
    assert np.allclose(r.poses[:, 66:], 0.0)  # jaw, eyes, fingers at rest
    assert np.allclose(r.trans, frames.points_w_to_b(m["pelvis_w"]) - rest[0])
    assert r.gender == "neutral" and r.mocap_framerate == 30.0 and r.version == result.FORMAT_VERSION
    assert np.array_equal(r.betas, np.zeros(10))


def test_camera_space_defaults_follow_the_world_poses():
    m = known_motion(T=20, seed=2)
    r = result.result_from_world(rest_joints=default_rest_joints(), source="a.mp4", **m)
    assert np.allclose(m["cam_R"] @ r.R_hc, r.R_hw, atol=1e-9)  # R_hw = R_cam R_hc
    assert np.allclose(np.einsum("tij,tj->ti", m["cam_R"], r.transl_c) + m["cam_t"], m["pelvis_w"], atol=1e-9)


def test_smpl_meaning_of_trans_rebuilds_the_body_in_b():
    """An AMASS reader uses only poses, trans and J0: its joints must be ours, mapped to B."""
    r = known_result(T=30, seed=3, body_scale=1.1)
    rest = default_rest_joints() * 1.1
    ours_b = frames.points_w_to_b(result.result_joints_world(r, rest))
    local_b = geometry.axis_angle_to_matrix(r.poses.reshape(30, 55, 3))  # joint 0 already in B
    _, amass_b = skeleton.forward_kinematics(local_b, rest, r.trans + rest[0])
    assert np.abs(amass_b - ours_b).max() < 1e-9


def test_standing_rest_body_is_on_blenders_floor_facing_minus_y():
    rest = default_rest_joints()
    T = 2
    local = np.broadcast_to(np.eye(3), (T, 22, 3, 3)).copy()
    local[:, 0] = geometry.rot_x(np.pi)  # upright in W, facing the frame-0 camera
    pelvis_w = np.array([[0.0, -rest[0, 1], 3.0]] * T)  # W's Y is down: pelvis above the floor y = 0
    m = known_motion(T=T)
    m.update(local_rot=local, pelvis_w=pelvis_w)
    r = result.result_from_world(rest_joints=rest, source="s.mp4", **m)
    joints_b = frames.points_w_to_b(result.result_joints_world(r, rest))
    assert np.allclose(geometry.axis_angle_to_matrix(r.poses[0, :3]), geometry.rot_x(np.pi / 2))
    assert (
        abs(joints_b[0, skeleton.JOINT_INDEX["left_foot"], 2] - rest[skeleton.JOINT_INDEX["left_foot"], 1])
        < 1e-9
    )
    assert joints_b[0, skeleton.JOINT_INDEX["left_hip"], 0] > 0  # S's X (body's left) is B's +X
    # SMPL's trans = pelvis - J0 with J0 in S: for the default skeleton (soles at y = 0) trans's
    # z is the pelvis height and its y carries -J0_y.
    assert np.allclose(r.trans[0], [0.0, 3.0 - rest[0, 1], rest[0, 1]])


def test_save_load_round_trip_keeps_values_and_dtypes(tmp_path):
    r = known_result(T=25, seed=4, first_frame=7)
    path = result.save_result(tmp_path / "r.npz", r)
    back = result.load_result(path)
    for key in result.KEYS:
        a, b = getattr(r, key), getattr(back, key)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), key
        else:
            assert a == b and type(a) is type(b), key
    with np.load(path, allow_pickle=False) as z:  # plain arrays, no pickles: AMASS readers open it as is
        assert set(z.files) == set(result.KEYS)
        assert (
            z["poses"].shape == (25, 165)
            and float(z["mocap_framerate"]) == 30.0
            and str(z["gender"]) == "neutral"
        )


def test_warnings_are_stored_one_a_line_and_round_trip(tmp_path):
    from watch_blender.core import import_warnings

    m = known_motion(T=8, seed=3)
    ws = [
        "Only 5 of the 8 frames could be decoded.",
        "",
        "Several  people\nare in view.",
        "Only 5 of the 8 frames could be decoded.",
    ]
    r = result.result_from_world(rest_joints=default_rest_joints(), source="a.mp4", warnings=ws, **m)
    assert r.warnings == "Only 5 of the 8 frames could be decoded.\nSeveral people are in view."
    assert r.version == result.FORMAT_VERSION == 3
    back = result.load_result(result.save_result(tmp_path / "w.npz", r))
    assert back.warnings == r.warnings and type(back.warnings) is str
    assert import_warnings.warnings_of(back)[:2] == result.split_warnings(r.warnings)
    import_warnings.attach(back, ["Several people are in view."])  # the same warning again: shown once
    assert import_warnings.warnings_of(back).count("Several people are in view.") == 1
    assert known_result(T=4).warnings == ""
    many = result.join_warnings([f"warning {i} " + "x" * 1000 for i in range(40)])
    assert len(many) <= result.MAX_WARNINGS_TEXT and many.endswith("more warnings left off)")


@pytest.mark.parametrize("version, dropped", [(2, ("warnings",)), (1, ("warnings", "floor"))])
def test_older_format_versions_load_without_the_keys_they_lacked(tmp_path, version, dropped):
    d = _arrays(known_result(T=6, seed=2))
    for key in dropped:
        d.pop(key)
    d["version"] = np.int64(version)
    back = result.load_result(_write(tmp_path, d, f"v{version}.npz"))
    assert back.version == version and back.warnings == "" and back.floor == ""
    d["version"] = np.int64(result.FORMAT_VERSION)  # a version 3 file must have them
    with pytest.raises(ResultFormatError, match="missing key"):
        result.load_result(_write(tmp_path, d, "v3.npz"))
    d = _arrays(known_result(T=6, seed=2))
    d["warnings"] = np.str_("x" * (result.MAX_WARNINGS_TEXT + 1))
    with pytest.raises(ResultFormatError, match="'warnings' is longer than"):
        result.load_result(_write(tmp_path, d, "long.npz"))


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "r.npz"
    result.save_result(path, known_result(T=10, seed=5))
    before = path.read_bytes()

    def broken(f, **arrays):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError):
        result.save_result(path, known_result(T=12, seed=6))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["r.npz"]  # no temp file left behind


@pytest.mark.skipif(os.name != "posix", reason="file modes are POSIX")
@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_a_saved_result_has_the_mode_the_umask_gives(tmp_path, umask):
    """Not the temp file's 0600: others may read a Result the way they read any file the user writes."""
    old = os.umask(umask)
    try:
        path = result.save_result(tmp_path / f"r{umask:o}.npz", known_result(T=4, seed=1))
    finally:
        os.umask(old)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask


def _write(tmp_path, data, name="bad.npz"):
    p = tmp_path / name
    np.savez(p, **data)
    return p


def _arrays(r):
    return {k: np.asarray(getattr(r, k)) for k in result.KEYS}


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda d: d.pop("cam_R"), "missing key(s): cam_R"),
        (lambda d: d.update(trans=d["trans"][:, :2]), "'trans' has shape"),
        (lambda d: d.update(contact=d["contact"][:-1]), "'contact' has shape"),
        (lambda d: d.update(frame_index=d["frame_index"].astype(np.float32)), "'frame_index' has dtype"),
        (lambda d: d.update(version=np.int64(99)), "format version 99"),
        (lambda d: d.update(pelvis_w=np.full_like(d["pelvis_w"], np.nan)), "'pelvis_w' contains NaN"),
        (lambda d: d.update(R_hw=d["R_hw"] * 2.0), "'R_hw' holds matrices that are not rotations"),
        (lambda d: d.update(poses=np.zeros_like(d["poses"])), "'poses' joint 0 and 'R_hw' disagree"),
        (lambda d: d.update(frame_index=d["frame_index"][::-1].copy()), "strictly increasing"),
        (lambda d: d.update(gender=np.float64(1.0)), "'gender' has dtype"),
    ],
)
def test_load_names_what_is_wrong(tmp_path, change, words):
    d = _arrays(known_result(T=8, seed=7))
    change(d)
    with pytest.raises(ResultFormatError, match="bad.npz") as e:
        result.load_result(_write(tmp_path, d))
    assert words in str(e.value)


def test_load_rejects_missing_files_and_non_npz(tmp_path):
    with pytest.raises(ResultFormatError, match="not found"):
        result.load_result(tmp_path / "none.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ResultFormatError, match="not a"):
        result.load_result(tmp_path / "text.npz")
    d = _arrays(known_result(T=4))
    d["source"] = np.array([{"a": 1}], dtype=object)
    np.savez(tmp_path / "pickled.npz", **d)
    with pytest.raises(ResultFormatError):
        result.load_result(tmp_path / "pickled.npz")


def test_save_refuses_an_invalid_result(tmp_path):
    r = known_result(T=6)
    r.cam_t = r.cam_t[:3]
    with pytest.raises(ResultFormatError, match="'cam_t' has shape"):
        result.save_result(tmp_path / "x.npz", r)
    assert not (tmp_path / "x.npz").exists()


def test_all_55_joints_and_confidence():
    m = known_motion(T=12, seed=8, joints=55)
    m["valid"][:3] = False
    r = result.result_from_world(rest_joints=default_rest_joints(), source="h.mp4", **m)
    assert np.allclose(
        geometry.axis_angle_to_matrix(r.poses[:, 66:].reshape(12, 33, 3)), m["local_rot"][:, 22:], atol=1e-9
    )
    conf = r.confidence()
    want = np.where(m["valid"], m["kp2d"][:, :, 2].mean(-1), 0.0)
    assert np.all(conf[:3] == 0) and np.allclose(conf, want, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_root_orientation_round_trips_for_any_rotation(seed):
    rng = np.random.default_rng(seed)
    m = known_motion(T=3, seed=seed % 50)
    m["local_rot"][:, 0] = geometry.random_rotations(3, rng)
    r = result.result_from_world(rest_joints=default_rest_joints(), source="x.mp4", **m)
    assert np.allclose(r.local_rotations()[:, 0], m["local_rot"][:, 0])
    back_w = frames.rotation_b_to_w(geometry.axis_angle_to_matrix(r.poses[:, :3]))
    assert geometry.rotation_angle(np.swapaxes(back_w, -1, -2) @ r.R_hw).max() < 1e-6
