"""Torch twin of core.model.decoder (differentiable, batched): used by the losses.

Every function mirrors a numpy one in core.geometry / core.heading / core.model.decoder and a test
holds them equal. Shapes are (B, L, ...) with time on axis 1 unless a docstring says otherwise.
"""

from __future__ import annotations

import torch

from watch_blender.core.model.output_layout import split_outputs
from watch_blender.core.skeleton import PARENTS

_EPS = 1e-8


def sixd_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt, columns a, b, a x b (core.geometry.sixd_to_matrix)."""
    a, b = x[..., :3], x[..., 3:]
    e1 = a / a.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b = b - (e1 * b).sum(-1, keepdim=True) * e1
    e2 = b / b.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    e3 = torch.linalg.cross(e1, e2, dim=-1)
    return torch.stack([e1, e2, e3], dim=-1)


def matrix_to_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): first column then second column."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rot_y(angle: torch.Tensor) -> torch.Tensor:
    """Rotation about +Y: (...,) -> (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    return torch.stack(
        [torch.stack([c, z, s], -1), torch.stack([z, o, z], -1), torch.stack([-s, z, c], -1)], -2
    )


def heading_angle(R: torch.Tensor) -> torch.Tensor:
    """Yaw angle of heading_of(R) (paper A.2): atan2 of the forward vector's X and Z; (..., 3, 3) -> (...)."""
    fx, fz = R[..., 0, 2], R[..., 2, 2]
    degenerate = (fx * fx + fz * fz) <= 1e-12
    # heading_of falls back to f_safe = e_x (yaw pi/2) when looking straight up or down
    return torch.where(degenerate, torch.full_like(fx, torch.pi / 2), torch.atan2(fx, fz))


def strip_yaw(R: torch.Tensor) -> torch.Tensor:
    """Roll-pitch part R_yaw^T R of (..., 3, 3)."""
    return rot_y(heading_angle(R)).transpose(-1, -2) @ R


def yaw_angle(M: torch.Tensor) -> torch.Tensor:
    """Angle of the nearest rotation about Y to M (..., 3, 3) -> (...) (core.heading.yaw_angle)."""
    return torch.atan2(M[..., 0, 2] - M[..., 2, 0], M[..., 0, 0] + M[..., 2, 2])


def _shift_cumsum(a: torch.Tensor) -> torch.Tensor:
    """Exclusive cumulative sum along axis 1: out[:, t] = sum_{i<t} a[:, i]."""
    return torch.cumsum(a, dim=1) - a


def heading_rate_angles(R_rp: torch.Tensor, dR: torch.Tensor) -> torch.Tensor:
    """Yaw angles of dR_yaw_t = R_rp_t dR_t R_rp_{t+1}^T (eq. 2), (B, L, 3, 3) -> (B, L); last repeats."""
    if R_rp.shape[1] == 1:
        return torch.zeros(R_rp.shape[:2], dtype=R_rp.dtype, device=R_rp.device)
    a = yaw_angle(R_rp[:, :-1] @ dR[:, :-1] @ R_rp[:, 1:].transpose(-1, -2))
    return torch.cat([a, a[:, -1:]], dim=1)


def camera_orientation(R_rp: torch.Tensor, dR: torch.Tensor) -> torch.Tensor:
    """Camera-to-world rotations from roll-pitch (B, L, 3, 3) and angular velocity (B, L, 3, 3) (eq. 1-3)."""
    R_rp = strip_yaw(R_rp)
    return rot_y(_shift_cumsum(heading_rate_angles(R_rp, dR))) @ R_rp


def integrate_velocity(v: torch.Tensor, R: torch.Tensor, p0: torch.Tensor | None = None) -> torch.Tensor:
    """p_{t+1} = p_t + R_t v_t (eq. 7): v (B, L, 3), R (B, L, 3, 3), p0 (B, 3) or origin -> (B, L, 3)."""
    step = (R @ v.unsqueeze(-1)).squeeze(-1)
    p = torch.cumsum(step, dim=1) - step
    return p if p0 is None else p + p0[:, None]


def transl_from_bbox_feature(weak_cam: torch.Tensor, bbox: torch.Tensor) -> torch.Tensor:
    """CLIFF weak camera + box feature (..., 3) -> camera-space root translation (..., 3)."""
    bs = weak_cam[..., 0].clamp_min(1e-6) * bbox[..., 2].clamp_min(1e-6)
    tz = 2.0 / bs
    txy = weak_cam[..., 1:3] + 2.0 * bbox[..., :2] / bs[..., None]
    return torch.cat([txy, tz[..., None]], dim=-1)


def forward_kinematics(
    local_rot: torch.Tensor, rest_joints: torch.Tensor, root: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """FK of the 22 body joints (core.skeleton.forward_kinematics).

    local_rot (B, L, J, 3, 3) with joint 0 the root orientation, rest_joints (B, J, 3),
    root (B, L, 3) -> (global_rot (B, L, J, 3, 3), positions (B, L, J, 3)).
    """
    J = local_rot.shape[-3]
    par = PARENTS[:J].tolist()
    off = rest_joints.clone()
    off[:, 1:] = rest_joints[:, 1:] - rest_joints[:, par[1:]]
    g = [local_rot[:, :, 0]]
    p = [root]
    for j in range(1, J):
        g.append(g[par[j]] @ local_rot[:, :, j])
        p.append(p[par[j]] + (g[par[j]] @ off[:, None, j, :, None]).squeeze(-1))
    return torch.stack(g, dim=2), torch.stack(p, dim=2)


def first_valid(valid: torch.Tensor) -> torch.Tensor:
    """Index (B,) of each window's first valid frame (0 when none is)."""
    v = valid.bool()
    return torch.where(
        v.any(1), torch.argmax(v.to(torch.int64), dim=1), torch.zeros_like(v[:, 0], dtype=torch.int64)
    )


def body_scale_mean(scale: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per-window mean of per-frame scales (B, L) over valid frames (B, L) -> (B,)."""
    w = valid.to(scale.dtype)
    n = w.sum(1)
    mean_valid = (scale * w).sum(1) / n.clamp_min(1.0)
    return torch.where(n > 0, mean_valid, scale.mean(1))


def decode(
    outputs: torch.Tensor,
    cam_angvel: torch.Tensor,
    bbox: torch.Tensor,
    valid: torch.Tensor,
    hard: bool = False,
) -> dict[str, torch.Tensor]:
    """Raw outputs (B, L, OUTPUT_SIZE) + conditions -> decoded tensors (core.model.decoder.decode).

    Keys: body_pose (B, L, 21, 3, 3), R_hc, transl_c, R_cam, R_hw, pelvis_w, cam_t, contact,
    body_scale (B,).
    """
    o = split_outputs(outputs)
    R_hc = sixd_to_matrix(o["R_hc"])
    transl_c = transl_from_bbox_feature(o["weak_cam"], bbox)
    R_cam = camera_orientation(sixd_to_matrix(o["cam_rp"]), sixd_to_matrix(cam_angvel))
    R_hw = R_cam @ R_hc
    cam_t = integrate_velocity(o["v_cam"], R_cam)
    through_camera = cam_t + (R_cam @ transl_c.unsqueeze(-1)).squeeze(-1)
    if hard:
        pelvis_w = through_camera
    else:
        # anchored at the first valid frame a (core.model.decoder.decode): p_a = c_a + R_cam_a transl_c_a
        a = first_valid(valid)
        pelvis_w = integrate_velocity(o["v_h"], R_hw)
        rows = torch.arange(pelvis_w.shape[0], device=pelvis_w.device)
        pelvis_w = pelvis_w + (through_camera[rows, a] - pelvis_w[rows, a])[:, None]
    return {
        "body_pose": sixd_to_matrix(o["body_pose"]),
        "R_hc": R_hc,
        "transl_c": transl_c,
        "R_cam": R_cam,
        "R_hw": R_hw,
        "pelvis_w": pelvis_w,
        "cam_t": cam_t,
        "contact": o["contact"].clamp(0.0, 1.0),
        "body_scale": body_scale_mean(o["body_scale"][..., 0], valid),
    }
