"""Tests of the training-window simulation (training.simulation) on synthetic motion."""

from __future__ import annotations

import numpy as np
import pytest

from training.simulation import (
    CAMERA_KIND_NAMES,
    CONTACT_MIRROR,
    ClipPool,
    Motion,
    SimConfig,
    collate_windows,
    contact_labels,
    cut_window,
    mirror_motion,
    sample_window,
    simulate_window,
    window_for_seed,
    window_keys,
)
from training.simulation.augment import clip_quaternions
from training.synthetic import (
    synthetic_clips,
    synthetic_motion,
    upright_facing,
)
from watch_blender.core import window_spec as spec
from watch_blender.core.cliff import BOX_SCALE, weak_cam_to_translation
from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.geometry import (
    matrix_to_6d,
    random_rotations,
    resample_rotations,
    rot_x,
    sixd_to_matrix,
)
from watch_blender.core.heading import (
    body_angular_velocity,
    camera_orientation,
    decompose_heading,
    heading_of,
    integrate_velocity,
    world_orientation,
)
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.skeleton import MIRROR_INDEX, forward_kinematics

F = np.diag([-1.0, 1.0, 1.0])
# keypoints 5..16 (shoulders .. ankles) sit on these joints
KP_ON_JOINT = {5: 16, 6: 17, 7: 18, 8: 19, 9: 20, 10: 21, 11: 1, 12: 2, 13: 4, 14: 5, 15: 7, 16: 8}


@pytest.fixture(scope="module")
def walk() -> Motion:
    return synthetic_motion(200, np.random.default_rng(11), speed=1.4, turn_rate=0.3)


def _f64(w: dict[str, np.ndarray], k: str) -> np.ndarray:
    return np.asarray(w[k], dtype=np.float64)


def _pinhole(x_w: np.ndarray, R: np.ndarray, c: np.ndarray, f: float, W: float, H: float) -> np.ndarray:
    """Written out independently of core.frames: x_C = R^T (x - c), u = f x/z + W/2, v = f y/z + H/2."""
    out = np.empty(x_w.shape[:-1] + (2,))
    for t in range(len(R)):
        for k in range(x_w.shape[1]):
            xc = R[t].T @ (x_w[t, k] - c[t])
            out[t, k] = (f * xc[0] / xc[2] + W / 2.0, f * xc[1] / xc[2] + H / 2.0)
    return out


def test_window_has_exactly_the_spec_keys_shapes_and_dtypes(walk):
    w = sample_window([walk], np.random.default_rng(0), 120)
    assert set(w) == set(window_keys())
    for table in (spec.CONDITIONS, spec.OUTPUTS, spec.GROUND_TRUTH):
        for k, (shape, _) in table.items():
            assert w[k].shape == (120,) + shape, k
            assert w[k].dtype == np.float32, k
    for k, (shape, _) in spec.WINDOW_CONSTANTS.items():
        assert w[k].shape == shape and w[k].dtype == np.float32, k
    for k in spec.MASKS:
        assert w[k].shape == (120,) and w[k].dtype == bool, k
    assert all(np.isfinite(w[k]).all() for k in w if w[k].dtype != bool)
    # the flat output vector has the size the network expects
    assert sum(w[k][0].size for k in spec.OUTPUTS) == spec.output_size()


@pytest.mark.parametrize("kind", CAMERA_KIND_NAMES)
@pytest.mark.parametrize("dtype,tol", [("float64", 1e-6), ("float32", 1e-5)])
def test_ground_truth_decodes_back_to_the_world_trajectories(walk, kind, dtype, tol):
    """Decoding the outputs with core.heading reproduces W orientations and trajectories."""
    cfg = SimConfig.noise_free(dtype=dtype, camera_kinds={kind: 1.0}, p_shake=0.5)
    w = sample_window([walk], np.random.default_rng(5), 120, cfg)
    cam_R, cam_t = _f64(w, "cam_R"), _f64(w, "cam_t")
    # anchoring: frame-0 camera at the origin with identity heading
    assert np.abs(cam_t[0]).max() < 1e-12
    np.testing.assert_allclose(heading_of(cam_R[0]), np.eye(3), atol=1e-6)

    R_cam = camera_orientation(sixd_to_matrix(_f64(w, "cam_rp")), sixd_to_matrix(_f64(w, "cam_angvel")))
    np.testing.assert_allclose(R_cam, cam_R, atol=tol)
    R_yaw, R_rp = decompose_heading(R_cam)
    R_hw = world_orientation(R_yaw, R_rp, sixd_to_matrix(_f64(w, "R_hc")))
    np.testing.assert_allclose(R_hw, _f64(w, "R_hw"), atol=tol)
    np.testing.assert_allclose(integrate_velocity(_f64(w, "v_cam"), cam_R), cam_t, atol=tol)
    transl_c = _f64(w, "transl_c")
    p0 = cam_R[0] @ transl_c[0] + cam_t[0]
    np.testing.assert_allclose(
        integrate_velocity(_f64(w, "v_h"), _f64(w, "R_hw"), p0), _f64(w, "pelvis_w"), atol=tol
    )

    v = w["valid"]
    assert v.sum() > 60
    back = weak_cam_to_translation(
        _f64(w, "weak_cam"), _f64(w, "box"), float(w["focal_px"][0]), _f64(w, "image_size")
    )
    np.testing.assert_allclose(back[v], transl_c[v], atol=10 * tol)
    np.testing.assert_allclose(
        transl_c, np.einsum("tji,tj->ti", cam_R, _f64(w, "pelvis_w") - cam_t), atol=tol
    )

    # pose: FK of the decoded local rotations gives the world and camera joints
    local = np.concatenate([R_hw[:, None], sixd_to_matrix(_f64(w, "body_pose"))], axis=1)
    _, joints = forward_kinematics(local, _f64(w, "rest_joints"), _f64(w, "pelvis_w"))
    np.testing.assert_allclose(joints, _f64(w, "joints_w"), atol=10 * tol)
    joints_c = np.einsum("tji,tkj->tki", cam_R, joints - cam_t[:, None])
    np.testing.assert_allclose(joints_c, _f64(w, "joints_c"), atol=10 * tol)
    # roll-pitch targets are yaw-free and match the decomposition
    np.testing.assert_allclose(sixd_to_matrix(_f64(w, "aux_h_rp")), decompose_heading(R_hw)[1], atol=tol)


def test_projection_matches_a_direct_pinhole(walk):
    w = sample_window([walk], np.random.default_rng(2), 120, SimConfig.noise_free(dtype="float64"))
    f = float(w["focal_px"][0])
    W, H = w["image_size"]
    R, c, joints = w["cam_R"], w["cam_t"], w["joints_w"]
    kp_idx = list(KP_ON_JOINT)
    direct = _pinhole(joints[:, list(KP_ON_JOINT.values())], R, c, f, W, H)
    np.testing.assert_allclose(w["kp2d_px"][:, kp_idx], direct, atol=1e-6)
    # all 21 keypoints, rebuilt from the decoded pose
    local = np.concatenate([w["R_hw"][:, None], sixd_to_matrix(w["body_pose"])], axis=1)
    g, pos = forward_kinematics(local, w["rest_joints"], w["pelvis_w"])
    kp3d = keypoints_3d(g, pos, float(w["body_scale"][0, 0]))
    np.testing.assert_allclose(w["kp2d_px"], _pinhole(kp3d, R, c, f, W, H), atol=1e-6)
    # noise-free detections are the true pixels, normalised to the true (unjittered) box
    v = w["valid"]
    kp, box = w["kp2d"][v], w["box"][v]
    seen = kp[..., 2] > 0
    px = kp[..., :2] * box[:, None, 2:3] / 2 + box[:, None, :2]
    np.testing.assert_allclose(px[seen], w["kp2d_px"][v][seen], atol=1e-6)
    # box = CLIFF square on the keypoints in view
    uv = w["kp2d_px"][v]
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H)
    lo = np.where(inside[..., None], uv, np.inf).min(1)
    hi = np.where(inside[..., None], uv, -np.inf).max(1)
    np.testing.assert_allclose(box[:, 2], BOX_SCALE * (hi - lo).max(-1), atol=1e-6)
    np.testing.assert_allclose(box[:, :2], (lo + hi) / 2, atol=1e-6)
    # bbox feature from the same box
    np.testing.assert_allclose(
        w["bbox"][v], np.c_[(box[:, :2] - [W / 2, H / 2]) / f, box[:, 2:] / f], atol=1e-9
    )


def test_truncated_keypoints_have_no_confidence_and_unseen_frames_are_invalid():
    clips = synthetic_clips(np.random.default_rng(1), 6)
    pool = ClipPool(clips)
    cfg = SimConfig.noise_free(dtype="float64", distance_range=(1.0, 2.0), fov_deg=(40.0, 50.0))
    n_out = n_invalid = 0
    for seed in range(40):
        w = window_for_seed(pool, seed, 90, cfg)
        W, H = w["image_size"]
        uv = w["kp2d_px"]
        outside = (uv[..., 0] < 0) | (uv[..., 0] >= W) | (uv[..., 1] < 0) | (uv[..., 1] >= H)
        conf = w["kp2d"][..., 2]
        assert np.all(conf[outside] == 0)
        assert np.all(conf[w["valid"][:, None] & ~outside] > 0)
        bad = ~w["valid"]
        assert np.all(w["kp2d"][bad] == 0) and np.all(w["bbox"][bad] == 0)
        assert np.all(w["lm3d"][bad] == 0) and not w["weak_cam_mask"][bad].any()
        assert w["v_h_mask"].all()  # world targets stay supervised out of view
        n_out += int(outside.sum())
        n_invalid += int(bad.sum())
    assert n_out > 0 and n_invalid > 0  # close, narrow cameras do truncate


def test_noisy_window_degrades_the_conditions_but_not_the_targets(walk):
    rng_seed = 9
    clean = window_for_seed([walk], rng_seed, 120, SimConfig.noise_free(p_mirror=0.0))
    noisy_cfg = SimConfig(p_mirror=0.0, p_gyro_clean=0.0, p_lm3d_missing=0.0, p_vo_missing=0.0)
    noisy = window_for_seed([walk], rng_seed, 120, noisy_cfg)
    v = noisy["valid"]
    seen = noisy["kp2d"][..., 2] > 0
    px = noisy["kp2d"][..., :2] * noisy["box"][:, None, 2:3] / 2 + noisy["box"][:, None, :2]
    err = np.linalg.norm(px - noisy["kp2d_px"], axis=-1)[seen & v[:, None]]
    rel = err / np.repeat(noisy["box"][:, 2:3], 21, 1)[seen & v[:, None]]
    assert 0.001 < np.median(rel) < 0.05
    conf = noisy["kp2d"][..., 2][seen & v[:, None]]
    assert np.corrcoef(conf, rel)[0, 1] < -0.3  # confidence falls with the error
    # gyro noise is small but present
    dR_true = body_angular_velocity(noisy["cam_R"].astype(np.float64))
    dR = sixd_to_matrix(noisy["cam_angvel"].astype(np.float64))
    gap = np.linalg.norm(dR - dR_true, axis=(-1, -2))
    assert 1e-6 < np.median(gap) < 0.05
    assert clean["lm3d"][:, -1].any()


def test_same_seed_same_window_and_other_seeds_differ():
    pool = ClipPool(synthetic_clips(np.random.default_rng(4), 5))
    a = window_for_seed(pool, 123, 120)
    b = window_for_seed(pool, 123, 120)
    c = window_for_seed(pool, 124, 120)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not np.array_equal(a["kp2d"], c["kp2d"])
    # a list of clips and a pool give the same window
    d = window_for_seed(pool.clips, 123, 120)
    np.testing.assert_array_equal(a["joints_w"], d["joints_w"])


def test_mirrored_motion_is_the_reflection_with_sides_swapped(walk):
    m = mirror_motion(walk)
    _, j = forward_kinematics(walk.local_rot, walk.rest_joints, walk.pelvis_w)
    _, jm = forward_kinematics(m.local_rot, m.rest_joints, m.pelvis_w)
    np.testing.assert_allclose(jm, j[:, MIRROR_INDEX[:22]] @ F, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m.local_rot), 1.0, atol=1e-12)
    # in the body's own frame the mirror is across its sagittal plane (x -> -x)
    rel = np.einsum("tji,tkj->tki", walk.local_rot[:, 0], j - j[:, :1])
    rel_m = np.einsum("tji,tkj->tki", m.local_rot[:, 0], jm - jm[:, :1])
    np.testing.assert_allclose(rel_m, rel[:, MIRROR_INDEX[:22]] @ F, atol=1e-12)
    np.testing.assert_allclose(contact_labels(jm), contact_labels(j)[:, CONTACT_MIRROR])


def test_mirroring_inside_the_sampler_mirrors_the_window(walk):
    """Same draws, mirrored or not: body-frame joints reflect and contacts swap sides."""
    base = dict(p_speed=0.0, scale_range=(1.0, 1.0))
    w = window_for_seed([walk], 77, 120, SimConfig.noise_free(p_mirror=1e-12, **base))
    wm = window_for_seed([walk], 77, 120, SimConfig.noise_free(p_mirror=1.0, **base))

    def body_frame(x):
        j = x["joints_w"].astype(np.float64)
        return np.einsum("tji,tkj->tki", x["R_hw"].astype(np.float64), j - j[:, :1])

    np.testing.assert_allclose(body_frame(wm), body_frame(w)[:, MIRROR_INDEX[:22]] @ F, atol=1e-5)
    np.testing.assert_array_equal(wm["contact"], w["contact"][:, CONTACT_MIRROR])
    pose = sixd_to_matrix(w["body_pose"].astype(np.float64))
    pose_m = sixd_to_matrix(wm["body_pose"].astype(np.float64))
    swap = MIRROR_INDEX[1:22] - 1
    np.testing.assert_allclose(pose_m, F @ pose[:, swap] @ F, atol=1e-5)


def test_planted_foot_is_static_and_swinging_foot_is_not():
    n, fps = 90, 30.0
    rest = default_rest_joints(body_only=True)
    rot = np.repeat(np.eye(3)[None, None], n, 0).repeat(22, 1)
    rot[:, 0] = upright_facing(0.4)
    swing = 0.6 * np.sin(2 * np.pi * 1.0 * np.arange(n) / fps)
    rot[:, 2] = rot_x(swing)  # right hip swings the right leg; the left leg stays planted
    rot[:, 16] = rot_x(np.full(n, 0.0))
    pelvis = np.tile([0.5, -0.93, 3.0], (n, 1))
    clip = Motion(rot, pelvis, rest, 1.0, fps, {"kind": "test"})
    w = sample_window([clip], np.random.default_rng(0), n, SimConfig.noise_free(p_speed=0.0, p_mirror=0.0))
    c = w["contact"]
    assert np.all(c[:, 0] == 1) and np.all(c[:, 1] == 1)  # left ankle, left foot
    assert np.all(c[:, 4:] == 1)  # still wrists
    assert np.mean(c[:, 2] == 0) > 0.7 and np.mean(c[:, 3] == 0) > 0.7  # right ankle, right foot
    # labels are the 0.15 m/s threshold on the joints' world speed
    j = w["joints_w"].astype(np.float64)[:, [7, 10, 8, 11, 20, 21]]
    speed = np.linalg.norm(np.gradient(j, axis=0), axis=-1) * fps
    sure = np.abs(speed - 0.15) > 1e-3
    np.testing.assert_array_equal(c[sure], (speed < 0.15)[sure].astype(np.float32))
    # mirrored, the planted foot is the right one
    wm = sample_window([clip], np.random.default_rng(0), n, SimConfig.noise_free(p_speed=0.0, p_mirror=1.0))
    assert np.all(wm["contact"][:, 2:4] == 1) and np.mean(wm["contact"][:, 0] == 0) > 0.7


def test_speed_change_uses_slerp_and_scales_velocity(walk):
    q = clip_quaternions(walk)
    a = cut_window(walk, 10.3, 60, speed=1.2)
    b = cut_window(walk, 10.3, 60, speed=1.2, quats=q)
    t = 10.3 + 1.2 * np.arange(60)
    ref = resample_rotations(walk.local_rot, np.arange(walk.num_frames, dtype=float), t)
    np.testing.assert_allclose(a.local_rot, ref, atol=1e-12)
    np.testing.assert_allclose(b.local_rot, ref, atol=1e-9)
    step = np.linalg.norm(np.diff(b.pelvis_w[:, [0, 2]], axis=0), axis=-1)
    step0 = np.linalg.norm(np.diff(walk.pelvis_w[10:70, [0, 2]], axis=0), axis=-1)
    assert np.median(step) == pytest.approx(1.2 * np.median(step0), rel=1e-3)
    whole = cut_window(walk, 7, 50)
    np.testing.assert_array_equal(whole.local_rot, walk.local_rot[7:57])


def test_short_clip_is_padded_with_masks_off(walk):
    short = Motion(walk.local_rot[:40], walk.pelvis_w[:40], walk.rest_joints, 1.0, 30.0, {"kind": "walking"})
    w = sample_window([short], np.random.default_rng(1), 120, SimConfig(p_speed=0.0))
    for k in spec.MASKS:
        assert not w[k][40:].any(), k
    assert w["v_h_mask"][:40].all()
    np.testing.assert_array_equal(w["pelvis_w"][40:], np.repeat(w["pelvis_w"][39:40], 80, 0))
    assert np.all(w["kp2d"][40:] == 0) and np.all(w["cam_vel"][40:] == 0)
    np.testing.assert_allclose(w["cam_angvel"][40:], np.tile(matrix_to_6d(np.eye(3)), (80, 1)))


def test_camera_cues(walk):
    static = window_for_seed(
        [walk], 3, 120, SimConfig.noise_free(dtype="float64", camera_kinds={"static": 1.0})
    )
    assert np.all(static["cam_vel"] == 0)
    np.testing.assert_allclose(
        sixd_to_matrix(static["cam_angvel"]), np.tile(np.eye(3), (120, 1, 1)), atol=1e-12
    )
    moving = window_for_seed(
        [walk], 3, 120, SimConfig.noise_free(dtype="float64", camera_kinds={"following": 1.0})
    )
    flag = moving["cam_vel"][:, 3] > 0
    assert flag.mean() > 0.5
    v = moving["v_cam"]
    np.testing.assert_allclose(moving["cam_vel"][flag, :3], (v / np.linalg.norm(v, axis=-1, keepdims=True))[flag],
                               atol=1e-9)  # fmt: skip
    # lm3d: body-relative keypoints in C, centred on the hips' midpoint as the front end's are
    lm = moving["lm3d"]
    ok = lm[:, -1] > 0
    assert ok[moving["valid"]].all()
    local = np.concatenate([moving["R_hw"][:, None], sixd_to_matrix(moving["body_pose"])], axis=1)
    g, pos = forward_kinematics(local, moving["rest_joints"], moving["pelvis_w"])
    kp = keypoints_3d(g, pos, float(moving["body_scale"][0, 0]))
    rel = np.einsum("tji,tkj->tki", moving["cam_R"], kp - moving["pelvis_w"][:, None])
    rel -= rel[:, 11:13].mean(axis=1, keepdims=True)
    np.testing.assert_allclose(lm[ok, :-1], rel[ok].reshape(-1, 63), atol=1e-9)
    # whole windows without lm3d or VO happen by default
    pool = ClipPool([walk])
    flags = [window_for_seed(pool, s, 60) for s in range(30)]
    assert any(not x["lm3d"][:, -1].any() for x in flags) and any(x["lm3d"][:, -1].any() for x in flags)


def test_clip_kinds_are_weighted_evenly():
    rng = np.random.default_rng(0)
    clips = [synthetic_motion(600, rng, 0.0, kind="dance") for _ in range(6)]
    clips.append(synthetic_motion(60, rng, 1.3, kind="walking"))
    pool = ClipPool(clips)
    assert pool.kind_probabilities() == pytest.approx({"dance": 0.5, "walking": 0.5})
    picks = [pool.kinds[pool.pick(rng)] for _ in range(4000)]
    assert picks.count("walking") / 4000 == pytest.approx(0.5, abs=0.03)
    pool2 = ClipPool(clips, kind_weights={"walking": 3.0})
    assert pool2.kind_probabilities()["walking"] == pytest.approx(0.75)


def test_augmentation_varies_scale_speed_and_cameras():
    pool = ClipPool(synthetic_clips(np.random.default_rng(2), 6))
    ws = [window_for_seed(pool, s, 120, SimConfig(extra_info=True)) for s in range(40)]
    scales = np.array([w["body_scale"][0, 0] for w in ws])
    assert scales.std() > 0.02
    np.testing.assert_allclose([w["rest_joints"][16, 0] / w["body_scale"][0, 0] for w in ws[:5]],
                               abs(default_rest_joints(body_only=True)[16, 0]), rtol=1e-5)  # fmt: skip
    assert len({int(w["camera_kind"]) for w in ws}) == len(CAMERA_KIND_NAMES)
    assert any(bool(w["mirrored"]) for w in ws) and not all(bool(w["mirrored"]) for w in ws)
    assert len({float(w["speed"]) for w in ws}) > 10
    sizes = {tuple(w["image_size"]) for w in ws}
    assert any(a < b for a, b in sizes) and any(a > b for a, b in sizes)  # portrait and landscape
    assert np.mean([w["valid"].mean() for w in ws]) > 0.8


def test_collate_and_bad_input():
    pool = ClipPool(synthetic_clips(np.random.default_rng(3), 3))
    batch = collate_windows([window_for_seed(pool, s, 64) for s in range(3)])
    assert batch["kp2d"].shape == (3, 64, 21, 3) and batch["focal_px"].shape == (3, 1)
    with pytest.raises(InputFormatError, match="different lengths"):
        collate_windows([window_for_seed(pool, 0, 64), window_for_seed(pool, 0, 32)])
    bad = Motion(np.zeros((10, 5, 3, 3)), np.zeros((10, 3)), np.zeros((22, 3)))
    with pytest.raises(InputFormatError, match="local_rot"):
        ClipPool([bad])
    with pytest.raises(InputFormatError, match="frames"):
        simulate_window(pool.clips[0], np.random.default_rng(0), 10)


def test_torch_datasets_seed_workers_apart():
    torch = pytest.importorskip("torch")
    from training.simulation.torch_dataset import FixedWindows, SimulatedWindows, collate_to_tensors

    clips = synthetic_clips(np.random.default_rng(5), 3, 90)
    ds = SimulatedWindows(clips, length=48, seed=7, limit=2)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2, collate_fn=collate_to_tensors)
    batches = list(loader)
    assert len(batches) == 2 and batches[0]["kp2d"].shape == (2, 48, 21, 3)
    assert batches[0]["kp2d"].dtype == torch.float32 and batches[0]["valid"].dtype == torch.bool
    assert not torch.equal(batches[0]["joints_w"], batches[1]["joints_w"])  # worker 0 vs worker 1
    again = list(torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2, collate_fn=collate_to_tensors))
    assert all(torch.equal(a["kp2d"], b["kp2d"]) for a, b in zip(batches, again))
    fixed = FixedWindows(clips, size=4, length=48, seed=1)
    np.testing.assert_array_equal(fixed[2]["kp2d"], fixed[2]["kp2d"])
    assert not np.array_equal(fixed[1]["kp2d"], fixed[2]["kp2d"])


def test_keypoints_follow_the_posed_skeleton():
    rng = np.random.default_rng(0)
    rot = random_rotations(22 * 4, rng).reshape(4, 22, 3, 3)
    g, pos = forward_kinematics(rot, default_rest_joints(body_only=True), np.zeros((4, 3)))
    kp = keypoints_3d(g, pos, 1.0)
    assert kp.shape == (4, 21, 3)
    for k, j in KP_ON_JOINT.items():
        np.testing.assert_allclose(kp[:, k], pos[:, j], atol=1e-12)
    assert np.all(np.linalg.norm(kp[:, 0] - pos[:, 15], axis=-1) < 0.25)  # the nose is near the head


def test_correlated_keypoint_noise_lasts_as_long_as_configured():
    from training.simulation.cameras import Intrinsics, ar1_noise
    from training.simulation.observations import detect_keypoints

    x = ar1_noise(np.random.default_rng(0), (20000, 4), 6.0)
    ac5 = np.mean([np.corrcoef(x[:-5, i], x[5:, i])[0, 1] for i in range(4)])
    assert abs(x.std() - 1.0) < 0.05 and abs(ac5 - np.exp(-5 / 6)) < 0.05
    assert np.array_equal(
        ar1_noise(np.random.default_rng(1), (5, 2), 0.0), np.random.default_rng(1).standard_normal((5, 2))
    )
    # the detector's error: 0.64 exp(-25 / 16) = 0.14 correlated 5 frames apart by default, exp(-5 / 6) with 6
    T, intr = 3000, Intrinsics(1000.0, 1280, 720)
    uv = np.tile(np.linspace([500.0, 200.0], [700.0, 600.0], 21)[None], (T, 1, 1))
    box = np.tile([600.0, 400.0, 400.0], (T, 1))
    seen = np.ones((T, 21), bool)
    quiet = dict(p_outlier=0.0, kp_dropout=(0.0, 0.0), occlusion_rate=0.0, p_swap=0.0, p_frame_miss=0.0)
    corr = []
    for frames in (0.0, 6.0):
        cfg = SimConfig(kp_noise_frames=frames, **quiet)
        kp, _ = detect_keypoints(uv, seen, box, intr, np.random.default_rng(2), cfg)
        e = (kp[..., :2] - uv).reshape(T, -1)
        corr.append(np.mean([np.corrcoef(e[:-5, i], e[5:, i])[0, 1] for i in range(e.shape[1])]))
    assert corr[0] < 0.2 and abs(corr[1] - np.exp(-5 / 6)) < 0.08


def test_front_back_flips_come_as_often_as_configured_by_view_and_mirror_both_cues():
    from training.simulation.cameras import Intrinsics
    from training.simulation.observations import detect_keypoints, facing_flips, lm3d_cue, view_angle
    from watch_blender.core.geometry import rot_y
    from watch_blender.core.keypoint_layout import MIRROR

    # the body faces W's +Z; a camera looking down +Z sees its back, one turned about Y its face
    body, cam = np.eye(3)[None], np.eye(3)[None]
    assert view_angle(body, cam)[0] == pytest.approx(180.0)
    assert view_angle(body, rot_y(np.pi)[None])[0] == pytest.approx(0.0, abs=1e-9)
    assert view_angle(body, rot_y(np.pi / 2)[None])[0] == pytest.approx(90.0)
    share, T = (0.2, 0.0, 0.0, 0.0, 0.0, 0.05), 40000
    front = facing_flips(np.full(T, 10.0), np.random.default_rng(0), share, 4.0)
    back = facing_flips(np.full(T, 170.0), np.random.default_rng(0), share, 4.0)
    side = facing_flips(np.full(T, 100.0), np.random.default_rng(0), share, 4.0)
    edges = np.diff(np.concatenate([[0], front.astype(int), [0]]))
    assert abs(front.mean() - 0.2) < 0.02 and abs(back.mean() - 0.05) < 0.01 and not side.any()
    assert abs(front.sum() / (edges == 1).sum() - 4.0) < 0.4  # runs of the mean length asked for
    # a flipped frame carries every label on the other side, in 2D and in the 3D landmarks (mirrored in depth)
    n, intr = 6, Intrinsics(1000.0, 1280, 720)
    uv = np.tile(np.linspace([500.0, 200.0], [700.0, 600.0], 21)[None], (n, 1, 1))
    box, seen = np.tile([600.0, 400.0, 400.0], (n, 1)), np.ones((n, 21), bool)
    flipped = np.array([False, True, True, False, False, False])
    exact = SimConfig.noise_free(p_frame_miss=0.0)
    kp, _ = detect_keypoints(uv, seen, box, intr, np.random.default_rng(1), exact, flipped)
    np.testing.assert_allclose(kp[1:3, :, :2], uv[1:3][:, MIRROR])
    np.testing.assert_allclose(kp[~flipped, :, :2], uv[~flipped])
    kp3d = np.random.default_rng(2).normal(0.0, 0.3, (n, 21, 3)) + [0.0, 0.0, 4.0]
    plain = lm3d_cue(kp3d, np.tile(np.eye(3), (n, 1, 1)), np.ones(n, bool), np.random.default_rng(3), exact)
    lm = lm3d_cue(
        kp3d, np.tile(np.eye(3), (n, 1, 1)), np.ones(n, bool), np.random.default_rng(3), exact, flipped
    )
    rel, rel_flipped = plain[:, :-1].reshape(n, 21, 3), lm[:, :-1].reshape(n, 21, 3)
    np.testing.assert_allclose(rel_flipped[1:3], rel[1:3][:, MIRROR] * [1.0, 1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(rel_flipped[~flipped], rel[~flipped])


def test_calibrated_confidences_follow_the_keypoints_distribution_and_the_error_as_weakly_as_asked():
    from scipy.stats import spearmanr

    from training.simulation.observations import CONF_LEVELS, calibrated_confidence

    T, K = 20000, 3
    q = np.array([np.linspace(0.2, 1.0, 11), np.full(11, 0.99), np.linspace(0.5, 0.9, 11)])
    r = np.sqrt(-2.0 * np.log(np.random.default_rng(0).random((T, K))))  # Rayleigh: 2D unit Gaussian errors
    cfg = SimConfig(conf_quantiles=tuple(map(tuple, q)), conf_error_corr=(0.6, 0.0, 0.0), conf_smooth=0.0)
    conf = calibrated_confidence(r, np.random.default_rng(1), cfg)
    for k in (0, 2):
        np.testing.assert_allclose(np.quantile(conf[:, k], CONF_LEVELS[1:-1]), q[k, 1:-1], atol=0.02)
    np.testing.assert_allclose(conf[:, 1], 0.99)
    # a Gaussian copula of correlation rho has Spearman's correlation (6 / pi) asin(rho / 2)
    assert abs(spearmanr(r[:, 0], conf[:, 0]).correlation + 6 / np.pi * np.arcsin(0.3)) < 0.03
    assert abs(spearmanr(r[:, 2], conf[:, 2]).correlation) < 0.03
    smooth = calibrated_confidence(r, np.random.default_rng(1), cfg.replace(conf_smooth=6.0))
    ac5 = np.corrcoef(smooth[:-5, 2], smooth[5:, 2])[0, 1]
    assert ac5 > 0.8 and np.corrcoef(conf[:-5, 2], conf[5:, 2])[0, 1] < 0.05
