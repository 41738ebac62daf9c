"""Retargeting onto the SMPL-X body skeleton: exact on its own skeleton, close on CMU/Daz/CC excerpts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from training.mocap.amass_npz import load_amass_npz
from training.mocap.asf_amc import load_asf_amc
from training.mocap.bvh import load_bvh
from training.mocap.retarget import FOOT_JOINTS, GROUPS, retarget, two_bone_middle
from training.mocap.source import SourceMotion
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.frames import W_TO_B
from watch_blender.core.geometry import axis_angle_to_matrix, rot_x, rotation_angle
from watch_blender.core.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS, forward_kinematics

DATA = Path(__file__).parent / "data" / "mocap"
REST = default_rest_joints()


def _random_pose(T: int, rng: np.random.Generator, scale: float = 0.35) -> np.ndarray:
    """Plausible-ish local rotations (T,55,3,3): smooth random axis-angles, knees/elbows bent."""
    t = np.linspace(0, 1, T)[:, None, None]
    aa = rng.normal(0, scale, (1, 55, 3)) * np.sin(2 * np.pi * t + rng.uniform(0, 6, (1, 55, 3)))  # (T,55,3)
    # knees and elbows are hinges, bent so that the hinge plane is visible; fingers at rest
    aa = np.broadcast_to(aa, (T, 55, 3)).copy()
    for name, axis, sign in (
        ("left_knee", 0, 1),
        ("right_knee", 0, 1),
        ("left_elbow", 1, -1),
        ("right_elbow", 1, 1),
    ):
        j = JOINT_INDEX[name]
        bend = 0.9 + 0.3 * np.sin(2 * np.pi * t[:, 0, 0] + j)
        aa[:, j] = 0.0
        aa[:, j, axis] = sign * bend
    aa[:, 25:] = 0.0
    return axis_angle_to_matrix(aa)


def _smplx_source(scale: float, T: int = 20, seed: int = 0) -> tuple[SourceMotion, np.ndarray]:
    rng = np.random.default_rng(seed)
    local = _random_pose(T, rng)
    local[:, 0] = rot_x(np.pi)[None] @ local[:, 0]  # upright in W (R_hw ~ R_x(180))
    root = np.tile([0.3, -0.9 * scale, 2.0], (T, 1)) + np.linspace(0, 1, T)[:, None] * [0.0, 0.0, 1.0]
    _, pos_w = forward_kinematics(local, REST * scale, root)
    pos_y_up = pos_w @ np.diag([1.0, -1.0, -1.0])  # W -> a Y-up file world
    src = SourceMotion(pos_y_up, JOINT_NAMES, PARENTS.copy(), fps=30.0, up="y", meta={"path": "synthetic"})
    return src, local


@pytest.mark.parametrize("scale", [1.0, 1.15])
def test_own_skeleton_is_recovered_exactly(scale):
    src, local = _smplx_source(scale)
    res = retarget(src, REST)
    assert res.clip.body_scale == pytest.approx(scale, rel=1e-3)
    # collars have no marker: the shoulders (and elbows) carry the random collar motion, a few mm
    assert np.nanmax(res.joint_error) < 8e-3 and np.nanmean(res.joint_error) < 3e-3
    assert np.all(np.isnan(res.joint_error[[13, 14]]))  # collars have no source partner
    # bent knees and elbows: the hinge fixes the limb twist, so the limbs' world rotations come back
    # too (world, not local: the collars' own rotation is not observable and the shoulders absorb it)
    g_true = forward_kinematics(local[:, :22], REST[:22] * scale, np.zeros((len(local), 3)))[0]
    g_got = forward_kinematics(res.clip.local_rot, res.clip.rest_joints, np.zeros((res.clip.num_frames, 3)))[
        0
    ]
    for name in ("left_hip", "right_knee", "left_shoulder", "right_elbow", "left_wrist"):
        j = JOINT_INDEX[name]
        err = np.degrees(rotation_angle(g_got[:, j] @ np.swapaxes(g_true[:, j], -1, -2)))
        assert err.max() < 5.0, name  # the foot-direction twist hint pulls the hip a few degrees


def test_output_is_in_w_on_the_floor_at_30_fps():
    src, _ = _smplx_source(1.0, T=61)
    src.fps = 120.0
    clip = retarget(src, REST).clip
    assert clip.fps == 30 and clip.num_frames == 16  # 60 source intervals at 120 fps -> 0.5 s
    assert clip.meta["fps_source"] == 120
    joints = clip.joints_w()
    assert np.all(joints[:, JOINT_INDEX["head"], 1] < joints[:, 0, 1]) and np.all(clip.pelvis_w[:, 1] < -0.5)
    up = clip.local_rot[:, 0, :, 1]  # S's up axis in W points against gravity (-y)
    assert np.all(up[:, 1] < -0.5)
    feet = -joints[:, list(FOOT_JOINTS), 1] - clip.rest_joints[list(FOOT_JOINTS), 1]
    assert np.percentile(feet.min(axis=1), 5) == pytest.approx(0.0, abs=0.03)
    np.testing.assert_allclose(clip.pelvis_w[0, [0, 2]], 0.0, atol=1e-9)


def test_two_bone_ik_reaches_and_bends_toward_the_pole():
    rng = np.random.default_rng(1)
    root = rng.normal(size=(50, 3))
    target = root + rng.normal(size=(50, 3)) * 0.3
    pole = rng.normal(size=(50, 3))
    mid = two_bone_middle(root, target, pole, 0.4, 0.35, np.tile([0.0, 0.0, 1.0], (50, 1)))
    d = np.linalg.norm(target - root, axis=1)
    ok = (d < 0.75) & (d > 0.05)
    np.testing.assert_allclose(np.linalg.norm(mid - root, axis=1), 0.4, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(target - mid, axis=1)[ok], 0.35, atol=1e-6)
    u = (target - root) / d[:, None]
    side_mid = (mid - root) - np.sum((mid - root) * u, axis=1)[:, None] * u
    side_pole = (pole - root) - np.sum((pole - root) * u, axis=1)[:, None] * u
    assert np.all(np.sum(side_mid * side_pole, axis=1)[ok] > 0)


def _contact_ok(res, tol=0.03) -> float:
    h = res.contact_height[res.foot_still]
    return float(np.mean(np.abs(h) <= tol))


def test_cmu_walk_excerpt_follows_the_source_and_stays_on_the_floor():
    src = load_asf_amc(DATA / "16.asf.gz", DATA / "16_15_first120.amc.gz")
    res = retarget(src, REST)
    assert 0.85 < res.clip.body_scale < 1.2
    assert np.nanmean(res.joint_error) < 0.03  # mean over joints and frames, after the scale
    assert res.joint_error[[JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]].max() < 0.01  # leg IK
    assert res.foot_still.mean() > 0.3 and _contact_ok(res) > 0.98


def test_tilted_capture_floor_is_followed():
    src = load_asf_amc(DATA / "16.asf.gz", DATA / "16_15_first120.amc.gz")
    tilt = rot_x(np.radians(1.5))  # walking along z: the floor rises 2.6 cm per metre
    src.positions = src.positions @ tilt.T
    res = retarget(src, REST)
    assert res.clip.meta["floor_tilt_m"] > 0.005
    assert _contact_ok(res) > 0.95


@pytest.mark.parametrize(
    "name, kw, style, max_err",
    [
        # fixed characters whose proportions differ from the default's (see docs/MOTION_DATA.md)
        ("07_07_first90.bvh.gz", {"drop_first": "auto+1"}, "daz", 0.04),
        ("06_06_first60.bvh.gz", {}, "cc_base", 0.04),
        ("16_02_first120.bvh.gz", {"fps": 120}, "cmu_asf", 0.05),
    ],
)
def test_bvh_styles_retarget(name, kw, style, max_err):
    src = load_bvh(DATA / name, **kw)
    res = retarget(src, REST)
    assert res.clip.meta["style"] == style
    assert np.nanmean(res.joint_error) < max_err
    assert res.joint_error[list(FOOT_JOINTS[:2])].max() < 0.01
    groups = {g for g in GROUPS}
    assert "knees" in groups and np.all(np.isfinite(res.clip.local_rot))


def test_amass_npz_rotations_pass_through(tmp_path):
    rng = np.random.default_rng(3)
    T = 12
    local = _random_pose(T, rng)
    poses = np.zeros((T, 165))
    from watch_blender.core.geometry import matrix_to_axis_angle

    root_w = rot_x(np.pi)[None] @ local[:, 0]
    local_b = local.copy()
    local_b[:, 0] = W_TO_B @ root_w
    poses[:, :66] = matrix_to_axis_angle(local_b[:, :22]).reshape(T, 66)
    trans = np.column_stack([np.linspace(0, 1, T), np.zeros(T), np.full(T, 0.1)])
    np.savez(
        tmp_path / "a.npz", poses=poses, trans=trans, mocap_framerate=np.float64(30.0), betas=np.zeros(16)
    )
    src = load_amass_npz(tmp_path / "a.npz", REST)
    res = retarget(src, REST)
    c = res.clip
    assert c.body_scale == 1.0 and c.meta["style"] == "smplx" and c.num_frames == T
    ang = np.degrees(rotation_angle(c.local_rot[:, 1:22] @ np.swapaxes(local[:, 1:22], -1, -2)))
    assert ang.max() < 1e-4
    np.testing.assert_allclose(c.local_rot[:, 0], root_w, atol=1e-9)
    # AMASS's trans moves the pelvis along B's x and y = W's x and z
    np.testing.assert_allclose(
        np.diff(c.pelvis_w[:, [0, 2]], axis=0), np.diff(trans[:, :2], axis=0) * [1, -1], atol=1e-9
    )
