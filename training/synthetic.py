"""Consistent ground-truth sequences through simulated camera protocols (numpy, no torch).

A small, self-contained stand-in for the training simulation (training.simulation): it
films a body motion (a mocap clip or a procedural walk: procedural_motion; synthetic_motion and
synthetic_clips give the same walk as the simulation's Motion) with one of four camera protocols
(static, follow, orbit, handheld) and returns a dict with every window_spec key, built with the
same core functions the decoder inverts (core.heading, core.cliff). Used by the evaluation harness
on held-out motion, by tests (decoder round trips, network shapes) and by training smoke runs.

Frames: W is Y down, Z forward. Each sequence is re-expressed so that the camera's frame-0 heading
is identity and its frame-0 centre the origin (paper A.4).
"""

from __future__ import annotations

import numpy as np

from watch_blender.core import default_body
from watch_blender.core.cliff import (
    bbox_feature,
    box_from_keypoints,
    normalize_keypoints,
    translation_to_weak_cam,
)
from watch_blender.core.geometry import axis_angle_to_matrix, matrix_to_6d, rot_x, rot_y, rot_z
from watch_blender.core.heading import (
    body_angular_velocity,
    heading_of,
    heading_rates,
    local_velocity,
    strip_yaw,
    yaw_angle,
)
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.model.output_layout import CONTACT_JOINTS
from watch_blender.core.skeleton import forward_kinematics
from watch_blender.core.window_spec import NET_FPS, OUTPUTS

from .simulation.cameras import band_noise
from .simulation.motion import Motion

PROTOCOLS = ("static", "follow", "orbit", "handheld")
STATIC_SPEED = 0.15  # m/s: contact label threshold (supp. B.4)

PELVIS_HEIGHT = 0.95  # roughly, for aiming cameras


def upright_facing(heading: np.ndarray | float) -> np.ndarray:
    """R_hw of an upright body facing W's horizontal direction (sin h, 0, cos h) -> (..., 3, 3).

    heading 0 faces +Z (away from a frame-0 camera); R_x(180 deg) (DESIGN.md) is heading pi.
    """
    return rot_y(np.asarray(heading, dtype=np.float64) + np.pi) @ rot_x(np.pi)


def procedural_motion(T: int, rng: np.random.Generator, scale: float = 1.0) -> dict[str, np.ndarray]:
    """A walk at a random speed (0-1.6 m/s) with slowly wandering turns, at the network's rate:
    local_rot (T, 22, 3, 3) (joint 0 = R_hw), pelvis_w (T, 3), rest_joints (22, 3)."""
    speed = rng.uniform(0.0, 1.6)
    turn = np.cumsum(rng.normal(0.0, 0.02, T)) * rng.uniform(0, 1)  # rad/s, a random walk
    return _walk(T, rng, speed, turn, scale, NET_FPS)


def synthetic_motion(
    num_frames: int,
    rng: np.random.Generator,
    speed: float = 1.3,
    turn_rate: float = 0.0,
    body_scale: float = 1.0,
    kind: str = "walking",
    noise_deg: float = 3.0,
    fps: float = 30.0,
) -> Motion:
    """The same walk at ``speed`` m/s (0: in place) turning ``turn_rate`` rad/s, with band-limited
    noise of ``noise_deg`` on every joint, as a training.simulation Motion (for the simulation's
    tests and benchmarks: motion for exercising it, not for training a model)."""
    m = _walk(num_frames, rng, speed, np.full(num_frames, float(turn_rate)), body_scale, fps)
    rot = m["local_rot"]
    wiggle = band_noise(rng, (num_frames, 22, 3), 6.0) * np.deg2rad(noise_deg)
    rot[:, 1:] = rot[:, 1:] @ axis_angle_to_matrix(wiggle[:, 1:])
    meta = {"kind": kind, "name": f"synthetic_{kind}"}
    return Motion(rot, m["pelvis_w"], m["rest_joints"], float(body_scale), fps, meta)


def synthetic_clips(rng: np.random.Generator, count: int = 8, num_frames: int = 180) -> list[Motion]:
    """A mix of walking, running, turning and in-place clips of varying length and body scale."""
    kinds = [("walking", 1.3, 0.0), ("running", 3.0, 0.0), ("walking", 1.0, 0.6), ("dance", 0.0, 0.0)]
    out = []
    for i in range(count):
        kind, speed, turn = kinds[i % len(kinds)]
        n = int(num_frames * rng.uniform(0.5, 1.5))
        out.append(synthetic_motion(n, rng, speed * rng.uniform(0.8, 1.2), turn * rng.choice([-1, 1]),
                                    float(rng.uniform(0.9, 1.1)), kind))  # fmt: skip
    return out


def _walk(
    T: int, rng: np.random.Generator, speed: float, turn: np.ndarray, scale: float, fps: float
) -> dict[str, np.ndarray]:
    """The gait: swinging hips, knees and arms at a stride rate that grows with ``speed`` (m/s),
    the heading turning ``turn`` (T,) rad/s from a random start; dict as procedural_motion's."""
    t = np.arange(T) / fps
    yaw = rng.uniform(-np.pi, np.pi) + np.cumsum(turn) / fps
    freq = 0.9 + 0.6 * min(speed, 1.6) + rng.uniform(-0.1, 0.1)
    phase = 2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi)
    amp = 0.15 + 0.35 * min(speed, 1.6) / 1.6
    tilt = rot_x(0.05 * np.sin(2 * phase)) @ rot_z(0.04 * np.sin(phase))
    R_hw = rot_y(yaw) @ rot_x(np.pi) @ tilt
    local = np.broadcast_to(np.eye(3), (T, 22, 3, 3)).copy()
    local[:, 0] = R_hw
    swing = amp * np.sin(phase)
    local[:, 1] = rot_x(-swing)
    local[:, 2] = rot_x(swing)
    local[:, 4] = rot_x(np.maximum(0, amp * 1.5 * np.sin(phase + 1.2)))
    local[:, 5] = rot_x(np.maximum(0, -amp * 1.5 * np.sin(phase + 1.2)))
    local[:, 16] = rot_z(-1.2 + 0.1 * np.sin(phase)) @ rot_x(swing)
    local[:, 17] = rot_z(1.2 - 0.1 * np.sin(phase)) @ rot_x(-swing)
    local[:, 18] = rot_y(0.3 + 0.2 * np.sin(phase))
    local[:, 19] = rot_y(-0.3 - 0.2 * np.sin(phase))
    local[:, 15] = rot_y(0.3 * np.sin(0.3 * t + rng.uniform(0, 6)))
    forward = np.einsum("tij,j->ti", rot_y(yaw), [0.0, 0.0, -1.0])  # R_hw e_z
    pelvis = np.cumsum(forward * speed / fps, axis=0)
    rest = default_body.default_rest_joints(scale, body_only=True)
    pelvis[:, 1] = -rest[0, 1] - 0.02 * np.abs(np.sin(phase)) * min(speed, 1.6)
    return {"local_rot": local, "pelvis_w": pelvis, "rest_joints": rest}


def _look_at(c: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations (T, 3, 3) looking from c (T, 3) at target (T, 3), image Y ~ down."""
    z = target - c
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-9)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def camera_path(
    protocol: str, pelvis_w: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world rotations (T, 3, 3) and centres (T, 3) for one protocol."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown camera protocol {protocol!r}; use one of {PROTOCOLS}")
    T = len(pelvis_w)
    t = np.arange(T) / NET_FPS
    dist = rng.uniform(3.0, 6.0)
    height = -rng.uniform(1.0, 1.8)
    ang0 = rng.uniform(-np.pi, np.pi)
    centre = pelvis_w.mean(0)
    if protocol == "follow":
        k = max(1, int(NET_FPS))  # the operator lags the subject by about a second
        pad = np.concatenate([np.repeat(pelvis_w[:1], k, 0), pelvis_w], 0)
        lag = np.cumsum(pad, 0)
        lag = (lag[k:] - lag[:-k]) / k
        off = np.array([np.sin(ang0), 0.0, np.cos(ang0)]) * dist
        c = lag + off
        target = lag
    elif protocol == "orbit":
        w = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.6)  # rad/s
        a = ang0 + w * t
        c = centre + dist * np.stack([np.sin(a), np.zeros(T), np.cos(a)], -1)
        target = np.repeat(centre[None], T, 0)
    else:
        c = np.repeat((centre + dist * np.array([np.sin(ang0), 0.0, np.cos(ang0)]))[None], T, 0)
        target = np.repeat(centre[None], T, 0)
    c[:, 1] = height
    target = target.copy()
    target[:, 1] = -PELVIS_HEIGHT * 0.9
    R = _look_at(c, target)
    roll = rng.normal(0.0, 0.05)
    if protocol == "handheld":
        shake = np.cumsum(rng.normal(0.0, 1.0, (T, 6)), 0)
        shake -= np.linspace(0, 1, T)[:, None] * shake[-1:]  # a bounded random walk
        shake /= max(np.abs(shake).max(), 1e-9)
        c = c + 0.05 * shake[:, :3]
        R = R @ rot_x(0.03 * shake[:, 3]) @ rot_y(0.03 * shake[:, 4]) @ rot_z(roll + 0.03 * shake[:, 5])
    else:
        R = R @ rot_z(np.full(T, roll))
    return R, c


def _keypoints(g_rot: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """21 COCO+feet keypoints (T, 21, 3) from the body joints (core.keypoint_layout)."""
    return keypoints_3d(g_rot, joints)


def film(
    motion: dict[str, np.ndarray],
    protocol: str,
    rng: np.random.Generator,
    image_size: tuple[int, int] = (1280, 720),
    kp_noise_px: float = 0.0,
) -> dict[str, np.ndarray]:
    """Film a motion with a camera protocol -> one sequence with every window_spec key.

    motion: local_rot (T, 22, 3, 3) with joint 0 = R_hw, pelvis_w (T, 3), rest_joints (22, 3).
    Conditions are what a perfect detector and gyro would report (plus ``kp_noise_px`` pixel
    noise); targets are exactly the raw outputs the decoder inverts.
    """
    local = np.asarray(motion["local_rot"], dtype=np.float64)
    pelvis = np.asarray(motion["pelvis_w"], dtype=np.float64)
    rest = np.asarray(motion["rest_joints"], dtype=np.float64)[:22]
    T = len(local)
    cam_R, cam_t = camera_path(protocol, pelvis, rng)
    # Re-express W so that the camera starts at the origin with identity heading (A.4).
    G = heading_of(cam_R[0]).T
    c0 = cam_t[0].copy()
    cam_R = G @ cam_R
    cam_t = (cam_t - c0) @ G.T
    local = local.copy()
    local[:, 0] = G @ local[:, 0]
    pelvis = (pelvis - c0) @ G.T
    R_hw = local[:, 0]
    g_rot, joints_w = forward_kinematics(local, rest, pelvis)
    R_hc = np.swapaxes(cam_R, -1, -2) @ R_hw
    to_c = lambda x: np.einsum("tji,tnj->tni", cam_R, x - cam_t[:, None])  # noqa: E731
    joints_c = to_c(joints_w)
    transl_c = joints_c[:, 0]
    W, H = image_size
    focal = float(rng.uniform(0.7, 1.4) * W)
    kp_c = to_c(_keypoints(g_rot, joints_w))
    z = np.maximum(kp_c[..., 2:3], 1e-3)
    px = kp_c[..., :2] / z * focal + np.array([W / 2.0, H / 2.0])
    seen = (kp_c[..., 2] > 0.3) & (px[..., 0] >= 0) & (px[..., 0] < W) & (px[..., 1] >= 0) & (px[..., 1] < H)
    noisy = px + rng.normal(0.0, kp_noise_px, px.shape) if kp_noise_px > 0 else px
    kp_px = np.concatenate([noisy, seen[..., None].astype(np.float64)], -1)
    box, ok = box_from_keypoints(kp_px)
    valid = ok & (seen.sum(-1) >= 6)
    kp2d = normalize_keypoints(kp_px, box) * valid[:, None, None]
    bbox = bbox_feature(box, focal, np.asarray(image_size)) * valid[:, None]
    dR_cam = body_angular_velocity(cam_R)
    cam_step = local_velocity(cam_t, cam_R)
    n = np.linalg.norm(cam_step, axis=-1, keepdims=True)
    moving = n[:, 0] > 1e-4
    cam_vel = np.concatenate(
        [np.where(moving[:, None], cam_step / np.maximum(n, 1e-9), 0.0), moving[:, None]], -1
    )
    lm = (kp_c - transl_c[:, None]).reshape(T, -1)
    lm3d = np.concatenate([lm * valid[:, None], valid[:, None]], -1)

    R_rp_cam = strip_yaw(cam_R)
    R_rp_h = strip_yaw(R_hw)
    yaw_h = yaw_angle(heading_rates(R_rp_h, body_angular_velocity(R_hw)))
    yaw_c = yaw_angle(heading_rates(R_rp_cam, dR_cam))
    speed = np.linalg.norm(np.diff(joints_w[:, list(CONTACT_JOINTS)], axis=0), axis=-1) * NET_FPS
    speed = np.concatenate([speed, speed[-1:]], 0) if T > 1 else np.zeros((1, 6))
    ref = default_body.default_rest_joints(body_only=True)
    scale = float(
        motion.get("body_scale", np.linalg.norm(rest[15] - rest[7]) / np.linalg.norm(ref[15] - ref[7]))
    )
    weak_cam = translation_to_weak_cam(transl_c, box, focal, np.asarray(image_size))
    targets = {
        "body_pose": matrix_to_6d(local[:, 1:22]),
        "R_hc": matrix_to_6d(R_hc),
        "weak_cam": np.where(valid[:, None], weak_cam, 0.0),
        "cam_rp": matrix_to_6d(R_rp_cam),
        "v_h": local_velocity(pelvis, R_hw),
        "v_cam": cam_step,
        "contact": (speed < STATIC_SPEED).astype(np.float64),
        "aux_h_rp": matrix_to_6d(R_rp_h),
        "aux_yaw_rate": np.stack(
            [np.stack([np.cos(yaw_h), np.sin(yaw_h)], -1), np.stack([np.cos(yaw_c), np.sin(yaw_c)], -1)], 1
        ),  # fmt: skip
        "body_scale": np.full((T, 1), scale),
    }
    out: dict[str, np.ndarray] = {
        "kp2d": kp2d, "bbox": bbox, "cam_angvel": matrix_to_6d(dR_cam), "cam_vel": cam_vel, "lm3d": lm3d,
        "R_hw": R_hw, "pelvis_w": pelvis, "cam_R": cam_R, "cam_t": cam_t, "transl_c": transl_c,
        "joints_c": joints_c, "joints_w": joints_w, "kp2d_px": px, "box": box,
        "focal_px": np.array([focal]), "image_size": np.asarray(image_size, dtype=np.float64),
        "rest_joints": rest, "valid": valid,
    }  # fmt: skip
    out.update(targets)
    for k in OUTPUTS:
        out[f"{k}_mask"] = valid.copy() if k in ("weak_cam", "body_pose", "R_hc") else np.ones(T, bool)
    return {k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in out.items()}


def synthetic_sequence(
    T: int, rng: np.random.Generator, protocol: str | None = None, kp_noise_px: float = 0.0
) -> dict[str, np.ndarray]:
    """A procedural walk of T frames filmed with ``protocol`` (random when None)."""
    protocol = protocol or str(rng.choice(PROTOCOLS))
    motion = procedural_motion(T, rng, scale=float(rng.uniform(0.85, 1.15)))
    return film(motion, protocol, rng, kp_noise_px=kp_noise_px)
