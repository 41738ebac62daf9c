"""Results made from known motion (ground truth), for the Result and Blender-scene tests.

A body walks a curved path in W with smooth joint rotations (sums of sinusoids, within +-0.5 rad
per axis, far from any wrap), and a moving camera keeps it in view. Every array is what the
model would produce, so tests compare Blender's evaluation against core's maths on it.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from watch_blender.core import geometry, result, skeleton
from watch_blender.core.default_body import default_rest_joints


def look_at(c: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-W rotations (T,3,3) at c (T,3) looking at target (T,3), W's Y down."""
    z = target - c
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)  # image x right when y is down
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def known_motion(T: int = 90, fps: float = 30.0, seed: int = 0, joints: int = 22, first_frame: int = 0):
    """-> dict of W quantities: local_rot (T,joints,3,3) (joint 0 = R_hw), pelvis_w, cam_R, cam_t, ..."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / fps
    freq = rng.uniform(0.3, 1.5, (joints, 3))
    phase = rng.uniform(0, 2 * np.pi, (joints, 3))
    amp = rng.uniform(0.05, 0.5, (joints, 3))
    aa = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    local = geometry.axis_angle_to_matrix(aa)
    # walk a circle of radius 3 m on W's floor (y = 0, Y down), facing along the path
    ang = 0.4 * t
    pelvis = np.stack([3.0 * np.sin(ang), -0.91 + 0.03 * np.sin(4 * np.pi * t), 3.0 * np.cos(ang) + 4.0], -1)
    heading = ang + np.pi / 2
    tilt = geometry.axis_angle_to_matrix(0.1 * aa[:, 0] * np.array([1.0, 0.0, 1.0]))
    local[:, 0] = geometry.rot_y(heading) @ geometry.rot_x(np.pi) @ tilt
    cam_t = np.stack([0.5 * np.sin(0.3 * t), -1.5 + 0.1 * t, -2.0 + 0.2 * t], -1)
    cam_R = look_at(cam_t, pelvis)
    return {
        "local_rot": local,
        "pelvis_w": pelvis,
        "cam_R": cam_R,
        "cam_t": cam_t,
        "focal_px": 480.0,
        "image_size": (320, 180),
        "contact": rng.uniform(0, 1, (T, 6)),
        "kp2d": np.concatenate([rng.uniform(0, 320, (T, 21, 2)), rng.uniform(0, 1, (T, 21, 1))], -1),
        "valid": rng.uniform(0, 1, T) > 0.1,
        "frame_index": np.arange(first_frame, first_frame + T),
        "fps": fps,
    }


def known_result(T: int = 90, fps: float = 30.0, seed: int = 0, source: str = "clip.mp4", body_scale: float = 1.0,
                 joints: int = 22, first_frame: int = 0) -> result.Result:  # fmt: skip
    m = known_motion(T, fps, seed, joints, first_frame)
    rest = default_rest_joints() * body_scale
    return result.result_from_world(rest_joints=rest, source=source, body_scale=body_scale, **m)


def expected_joints_b(res: result.Result) -> np.ndarray:
    """(T,55,3) joint positions in B by core FK on the default skeleton scaled by body_scale."""
    rest = default_rest_joints() * res.body_scale
    _, pos = skeleton.forward_kinematics(res.local_rotations(), rest, res.pelvis_w)
    from watch_blender.core import frames

    return frames.points_w_to_b(pos)


def write_video(path: str | os.PathLike, frames: int, size=(320, 180), fps: float = 30.0) -> str:
    """A tiny mp4v video whose frame k shows k as a grey level (so a test can tell frames apart)."""
    w, h = size
    out = cv2.VideoWriter(os.fspath(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert out.isOpened(), "OpenCV could not open an mp4v writer"
    for k in range(frames):
        img = np.full((h, w, 3), (40 + 5 * k) % 256, np.uint8)
        cv2.putText(img, str(k), (10, h - 20), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        out.write(img)
    out.release()
    return os.fspath(path)
