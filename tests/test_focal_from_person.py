"""The focal length from a walking person (core.perception.focal_from_person) on synthetic
projections: a procedural walk (training.synthetic) filmed by a static camera of known focal length."""

from __future__ import annotations

import numpy as np
import pytest

from training.synthetic import synthetic_motion
from watch_blender.core.geometry import rot_x, rot_y
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.perception import focal_from_person as fp
from watch_blender.core.perception.intrinsics import default_focal_px
from watch_blender.core.skeleton import forward_kinematics

W, H, FPS = 1280, 720, 30.0


def walker_keypoints(
    focal: float, pitch_deg: float, cam_height: float, start: tuple[float, float], turn_rate: float,
    seconds: float = 8.0, seed: int = 0, noise_px: float = 1.0, heading: float | None = None,
) -> np.ndarray:  # fmt: skip
    """kp2d (T, 21, 3) of a walk (W: Y down, floor at y = 0) starting at floor point start (x, z)
    with the camera at (0, -cam_height, 0) looking along +Z, pitched down by pitch_deg."""
    rng = np.random.default_rng(seed)
    T = int(seconds * FPS)
    m = synthetic_motion(T, rng, speed=1.2, turn_rate=turn_rate, noise_deg=2.0)
    if heading is not None:  # turn the whole walk so that it sets off along ``heading``
        d = m.pelvis_w[min(30, T - 1)] - m.pelvis_w[0]
        turn = rot_y(heading - np.arctan2(d[0], d[2]))
        m.local_rot[:, 0] = turn @ m.local_rot[:, 0]
        m.pelvis_w = (m.pelvis_w - m.pelvis_w[0]) @ turn.T + m.pelvis_w[0]
    g_rot, pos = forward_kinematics(m.local_rot, m.rest_joints, m.pelvis_w)
    kp = keypoints_3d(g_rot, pos)  # (T, 21, 3) W
    soles = kp[..., 1].max()  # the lowest keypoint stands on the floor
    kp = kp - np.array([kp[0, 0, 0] - start[0], soles, kp[0, 0, 2] - start[1]])
    R = rot_x(-np.radians(pitch_deg))  # camera to W: looking down tilts +Z towards +Y (down)
    c = np.array([0.0, -cam_height, 0.0])
    x = (kp - c) @ R  # W -> camera: R^T (p - c)
    uv = np.array([W / 2, H / 2]) + focal * x[..., :2] / x[..., 2:]
    uv += rng.normal(0.0, noise_px, uv.shape)
    return np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)


# a walk that curves towards the camera from 10 m, across the right half of the picture
WALK = {"start": (0.0, 10.0), "turn_rate": -0.6, "heading": np.radians(190)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pitched_static_camera_recovers_the_focal_length(seed):
    """A camera 2 m up pitched down 15 deg, 1 px of keypoint noise."""
    focal = 900.0  # the guess (the image diagonal) is 1.63 x this
    kp = walker_keypoints(focal, 15.0, 2.0, seed=seed, **WALK)
    assert (kp[..., 0] > 0).all() and (kp[..., 0] < W).all() and (kp[..., 1] < H).all()
    T = len(kp)
    est = fp.focal_from_person(kp, np.ones(T, bool), (W, H), default_focal_px(W, H), FPS)
    assert est.focal_px is not None, est.reason
    assert est.focal_px == pytest.approx(focal, rel=0.10)
    assert est.interval[0] <= est.focal_px <= est.interval[1] and 0 < est.spread < fp.MAX_SPREAD
    assert est.pitch_deg == pytest.approx(15.0, abs=3.0)
    assert est.frames > 0.8 * T


def test_moving_camera_uses_the_measured_rotation():
    """The same walk seen by a camera that tilts and pans a little: the measured rotation steps
    carry the floor's direction from frame to frame."""
    focal = 900.0
    kp = walker_keypoints(focal, 15.0, 2.0, noise_px=0.0, **WALK)
    T = len(kp)
    # re-film with a camera whose pitch wanders by +-4 deg and heading by +-6 deg
    t = np.arange(T) / FPS
    pitch = np.radians(15.0 + 4.0 * np.sin(0.7 * t))
    yaw = np.radians(6.0 * np.sin(0.4 * t))
    R = rot_y(yaw) @ rot_x(-pitch)  # (T, 3, 3) camera to W
    R0 = rot_x(-np.radians(15.0))
    centre = np.array([W / 2, H / 2])
    rays = np.concatenate([(kp[..., :2] - centre) / focal, np.ones(kp.shape[:-1] + (1,))], -1)
    x = np.einsum("tji,jk,tnk->tni", R, R0, rays)  # the same world rays in the moving camera
    kp[..., :2] = centre + focal * x[..., :2] / x[..., 2:]
    dR = np.einsum("tji,tjk->tik", R[:-1], R[1:])
    dR = np.concatenate([dR, np.eye(3)[None]], 0)
    est = fp.focal_from_person(kp, np.ones(T, bool), (W, H), default_focal_px(W, H), FPS, dR)
    assert est.focal_px is not None, est.reason
    assert est.focal_px == pytest.approx(focal, rel=0.10)


def test_level_camera_person_at_one_depth_keeps_the_guess():
    """A level camera, the person walking across at one depth: every focal length fits alike."""
    focal = 900.0
    kp = walker_keypoints(
        focal, 0.0, 1.5, start=(-2.5, 6.0), turn_rate=0.0, seconds=4.0, heading=np.radians(90)
    )
    T = len(kp)
    est = fp.focal_from_person(kp, np.ones(T, bool), (W, H), default_focal_px(W, H), FPS)
    assert est.focal_px is None and est.reason


def test_too_few_frames_keeps_the_guess():
    kp = walker_keypoints(900.0, 15.0, 2.0, seconds=1.5, **WALK)
    valid = np.ones(len(kp), bool)
    est = fp.focal_from_person(kp, valid, (W, H), default_focal_px(W, H), FPS)
    assert est.focal_px is None and "seen for" in est.reason
    kp[:, fp._ANKLES, 2] = 0.0  # ankles missing: no ruler at all
    assert fp.focal_from_person(kp, valid, (W, H), default_focal_px(W, H), FPS).frames == 0


def test_top_residuals_vanish_for_the_true_camera():
    """The floor model itself: a ruler standing on the floor projects where top_residuals says."""
    f, b, eta = 700.0, np.tan(np.radians(12.0)), 0.8
    params = np.array([[0.0, b, np.log(eta)]])
    u = fp._up(params)[0]
    rng = np.random.default_rng(1)
    centre = np.array([W / 2, H / 2])
    # floor points one camera height below (u . X = -1), in front of the camera
    e1 = np.cross(u, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    feet = -u + rng.uniform(2, 6, (20, 1)) * np.sign(e1[2]) * e1 + rng.uniform(-1, 1, (20, 1)) * e2
    heads = feet + eta * u
    proj = lambda X: centre + f * X[:, :2] / X[:, 2:]  # noqa: E731
    res = fp.top_residuals(params, np.array([f]), proj(heads), proj(feet), centre)
    assert np.abs(res).max() < 1e-6


def test_level_camera_walker_changing_depth_keeps_the_guess():
    """A level camera puts the horizon through the centre and the vertical vanishing point at
    infinity: a walk towards the camera fits every focal length alike."""
    kp = walker_keypoints(900.0, 0.0, 1.5, **WALK)
    est = fp.focal_from_person(kp, np.ones(len(kp), bool), (W, H), default_focal_px(W, H), FPS)
    assert est.focal_px is None and est.reason


class _Camera:
    """The two things choose_focal reads from a CameraMotion."""

    def __init__(self, T: int, extra: dict | None = None):
        self.dR = np.broadcast_to(np.eye(3), (T, 3, 3))
        self.extra = dict(extra or {})


def test_choose_focal_says_how_the_focal_length_was_found():
    guess = default_focal_px(W, H)
    kp = walker_keypoints(900.0, 15.0, 2.0, **WALK)
    T, valid = len(kp), np.ones(len(kp), bool)
    assert fp.choose_focal(700.0, False, _Camera(T), kp, valid, (W, H), FPS) == (700.0, "given")
    measured = _Camera(T, {"focal": {"estimated": True, "confirmed": True}})
    assert fp.choose_focal(950.0, True, measured, kp, valid, (W, H), FPS) == (950.0, "camera rotation")
    camera = _Camera(T, {"focal": {"estimated": False, "reason": "2 informative frame pairs (need 8)"}})
    f, source = fp.choose_focal(guess, True, camera, kp, valid, (W, H), FPS)
    assert source == "person" and f == pytest.approx(900.0, rel=0.10)
    assert camera.extra["focal_person"]["focal_px"] == f
    level = walker_keypoints(900.0, 0.0, 1.5, **WALK)
    camera = _Camera(T)
    assert fp.choose_focal(guess, True, camera, level, valid, (W, H), FPS) == (guess, "image-size guess")
    assert camera.extra["focal_person"]["focal_px"] is None and camera.extra["focal_person"]["reason"]


def test_frontend_takes_the_focal_length_from_the_person(tmp_path):
    """A tripod video with a keypoint file: no frame pairs, so the person sets the focal length."""
    from known_motion import write_video

    from watch_blender.core.perception.frontend import run_frontend

    scale = 0.25  # a 320 x 180 video: the same picture, a quarter the size
    kp = walker_keypoints(900.0, 15.0, 2.0, **WALK)
    kp[..., :2] *= scale
    video = write_video(tmp_path / "walk.mp4", len(kp), (int(W * scale), int(H * scale)), FPS)
    np.savez(tmp_path / "kp.npz", keypoints=kp[:, :17])
    obs = run_frontend(video, keypoints_file=str(tmp_path / "kp.npz"), camera_source="static")
    assert obs.focal_guessed and obs.focal_source == "person"
    assert obs.focal_px == pytest.approx(900.0 * scale, rel=0.10)
    given = run_frontend(
        video, (0, 90), focal_px=300.0, keypoints_file=str(tmp_path / "kp.npz"), camera_source="static"
    )
    assert given.focal_source == "given" and given.focal_px == 300.0
    assert not any("field of view" in w for w in obs.warnings + given.warnings)
    # a person who stays at one depth on a level camera cannot tell: the guess, said
    level = walker_keypoints(900.0, 0.0, 1.5, **WALK)
    level[..., :2] *= scale
    np.savez(tmp_path / "level.npz", keypoints=level[:, :17])
    guessed = run_frontend(video, keypoints_file=str(tmp_path / "level.npz"), camera_source="static")
    assert guessed.focal_source == "image-size guess"
    assert any("47 degree horizontal field of view" in w and "--fov" in w for w in guessed.warnings)
