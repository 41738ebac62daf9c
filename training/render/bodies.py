"""The default (CC0) body posed and placed in W for rendering, with its ground-truth keypoints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from watch_blender.core.default_body import load_default_body
from watch_blender.core.geometry import rot_x, rot_y, rot_z
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.skeleton import JOINT_INDEX, NUM_JOINTS, forward_kinematics
from watch_blender.core.skinning import lbs


@dataclass
class PosedBody:
    """vertices (T, V, 3) and keypoints (T, 21, 3) in W; faces (F, 3); strip_v (V,) 0 at the top
    of the head, 1 at the soles (for the clothes colour strip of the renderer)."""

    vertices: np.ndarray
    keypoints: np.ndarray
    faces: np.ndarray
    strip_v: np.ndarray


def walking_body(
    T: int,
    position: tuple[float, float, float] = (0.0, 1.5, 4.0),
    yaw_deg: float = 0.0,
    swing_rad: float = 0.4,
    cycles: float = 1.0,
) -> PosedBody:
    """The default body, arms lowered, swinging arms and legs ``cycles`` times over T frames.

    Standing upright in W (``R_hw = R_y(yaw) R_x(180 deg)``: yaw 0 faces a camera at the origin
    looking along +Z) with the soles at ``position`` (floor point, W's y is down).
    """
    b = load_default_body()
    phase = 2.0 * np.pi * cycles * np.arange(T) / max(T, 1)
    s = swing_rad * np.sin(phase)
    d = np.deg2rad
    local = np.tile(np.eye(3), (T, NUM_JOINTS, 1, 1))
    local[:, JOINT_INDEX["left_shoulder"]] = rot_z(d(-65) + 0.3 * s)
    local[:, JOINT_INDEX["right_shoulder"]] = rot_z(d(65) - 0.3 * s)
    local[:, JOINT_INDEX["left_elbow"]] = rot_y(np.full(T, d(-20)))
    local[:, JOINT_INDEX["right_elbow"]] = rot_y(np.full(T, d(20)))
    local[:, JOINT_INDEX["left_hip"]] = rot_x(-s)
    local[:, JOINT_INDEX["right_hip"]] = rot_x(s)
    local[:, JOINT_INDEX["left_knee"]] = rot_x(d(10) + 0.5 * np.abs(s))
    local[:, JOINT_INDEX["right_knee"]] = rot_x(d(10) + 0.5 * np.abs(s))
    g, p = forward_kinematics(local, b.rest_joints, np.tile(b.rest_joints[0], (T, 1)))
    verts = lbs(b.vertices, b.rest_joints, g, p, b.joint_index, b.joint_weight)
    kp = keypoints_3d(g, p)
    R = rot_y(d(yaw_deg)) @ rot_x(np.pi)
    off = np.asarray(position, np.float64)
    y = b.vertices[:, 1]
    strip = (y.max() - y) / max(float(np.ptp(y)), 1e-9)
    return PosedBody(verts @ R.T + off, kp @ R.T + off, np.asarray(b.faces), strip)
