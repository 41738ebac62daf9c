"""Ground truth for every network output (core.window_spec.OUTPUTS) and the GROUND_TRUTH entries,
from a posed motion and a camera track in the same (anchored) W."""

from __future__ import annotations

import numpy as np

from watch_blender.core.cliff import translation_to_weak_cam
from watch_blender.core.geometry import matrix_to_6d
from watch_blender.core.heading import (
    body_angular_velocity,
    heading_rates,
    local_velocity,
    strip_yaw,
    yaw_angle,
)

# left_ankle, left_foot, right_ankle, right_foot, left_wrist, right_wrist (DESIGN.md order)
CONTACT_JOINTS = np.array([7, 10, 8, 11, 20, 21])
# the same six after a left/right mirror
CONTACT_MIRROR = np.array([2, 3, 0, 1, 5, 4])


def contact_labels(joints_w: np.ndarray, fps: float = 30.0, threshold: float = 0.15) -> np.ndarray:
    """P(static) labels: 1 where a contact joint's world speed is below ``threshold`` m/s.

    joints_w (T, 22, 3) -> (T, 6). Speed by central differences (one-sided at the ends).
    """
    p = np.asarray(joints_w, dtype=np.float64)[:, CONTACT_JOINTS]
    if len(p) < 2:
        return np.ones(p.shape[:2])
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps
    return (speed < threshold).astype(np.float64)


def heading_rate_cos_sin(R: np.ndarray, R_rp: np.ndarray | None = None) -> np.ndarray:
    """(cos, sin) of the heading-rate angle of R (T, 3, 3), with true roll-pitch -> (T, 2).

    ``R_rp``: strip_yaw(R) when the caller has it already."""
    R_rp = strip_yaw(R) if R_rp is None else R_rp
    rate = heading_rates(R_rp, body_angular_velocity(R), project=True)
    a = yaw_angle(rate)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def camera_space(cam_R: np.ndarray, cam_t: np.ndarray, x_w: np.ndarray) -> np.ndarray:
    """World points x_w (T, ..., 3) -> camera frame ``R^T (x - c)``, per frame."""
    R = np.asarray(cam_R, dtype=np.float64)
    x = np.asarray(x_w, dtype=np.float64)
    if x.ndim == 2:
        return np.matmul((x - cam_t)[:, None, :], R)[:, 0]
    lead = x.shape[1:-1]
    d = (x - np.asarray(cam_t).reshape((len(R),) + (1,) * len(lead) + (3,))).reshape(len(R), -1, 3)
    return np.matmul(d, R).reshape(x.shape)  # rows: (R^T d)^T = d^T R


def build_targets(
    local_rot: np.ndarray,
    pelvis_w: np.ndarray,
    joints_w: np.ndarray,
    cam_R: np.ndarray,
    cam_t: np.ndarray,
    box: np.ndarray,
    box_ok: np.ndarray,
    focal_px: float,
    image_size: np.ndarray,
    body_scale: float,
    fps: float = 30.0,
    contact_speed: float = 0.15,
) -> dict[str, np.ndarray]:
    """Outputs and ground truth of a window (float64, time-major, T frames).

    local_rot (T, 22, 3, 3) with joint 0 = R_hw; pelvis_w (T, 3); joints_w (T, 22, 3); cam_R (T, 3, 3)
    camera-to-W; cam_t (T, 3); box (T, 3) the box the network sees; box_ok (T,) where that box exists
    (weak_cam is 0 elsewhere). Returns the OUTPUTS keys and R_hw, pelvis_w, cam_R, cam_t, transl_c,
    joints_c, joints_w.
    """
    R_hw = local_rot[:, 0]
    T = len(R_hw)
    R_hc = np.swapaxes(cam_R, -1, -2) @ R_hw
    transl_c = camera_space(cam_R, cam_t, pelvis_w)
    joints_c = camera_space(cam_R, cam_t, joints_w)
    weak = translation_to_weak_cam(transl_c, np.where(box_ok[:, None], box, 1.0), focal_px, image_size)
    h_rp, cam_rp = strip_yaw(R_hw), strip_yaw(cam_R)
    yaw_rate = np.stack([heading_rate_cos_sin(R_hw, h_rp), heading_rate_cos_sin(cam_R, cam_rp)], axis=1)
    return {
        "body_pose": matrix_to_6d(local_rot[:, 1:22]),
        "R_hc": matrix_to_6d(R_hc),
        "weak_cam": np.where(box_ok[:, None], weak, 0.0),
        "cam_rp": matrix_to_6d(cam_rp),
        "v_h": local_velocity(pelvis_w, R_hw),
        "v_cam": local_velocity(cam_t, cam_R),
        "contact": contact_labels(joints_w, fps, contact_speed),
        "aux_h_rp": matrix_to_6d(h_rp),
        "aux_yaw_rate": yaw_rate,
        "body_scale": np.full((T, 1), float(body_scale)),
        "R_hw": np.asarray(R_hw, dtype=np.float64),
        "pelvis_w": np.asarray(pelvis_w, dtype=np.float64),
        "cam_R": np.asarray(cam_R, dtype=np.float64),
        "cam_t": np.asarray(cam_t, dtype=np.float64),
        "transl_c": transl_c,
        "joints_c": joints_c,
        "joints_w": np.asarray(joints_w, dtype=np.float64),
    }
