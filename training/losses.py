"""WATCH training losses (paper sec. 3.5, supp. B).

total = L_simple + w_cr_j3d L_cr_j3d + w_j2d L_j2d + w_transl_c L_transl_c
        + w_traj L_traj^h + w_cam L_traj^cam + w_static L_static

Normalisation (our choice, documented in docs/MODEL_CARD.md):
- L_simple: squared error of each raw target divided by the network's fixed output std
  (training.network.output_stats), averaged over the target's dimensions and its supervised
  frames (``valid & <name>_mask``), then summed over the ten targets: each is ~1 at the start.
- L_cr_j3d: mean squared error (m^2) of root-aligned camera-space joints (FK of the 22 body joints
  with the window's rest joints and the predicted R_hc and pose); x500 (B.5).
- L_j2d: mean squared error of the 22 joints projected with the decoded transl_c in box-normalised
  units ((u - cx)/(s/2)), depth clamped at 0.3 m (B.4); x1000.
- L_transl_c: L1 (m) of the decoded camera-space root translation; x1.
- L_traj^h, L_traj^cam: teacher forcing (B.3), L1 (m) of the trajectory integrated from the
  predicted velocity with the true orientation plus the one from the true velocity with the
  predicted orientation, against the true trajectory; x1 each.
- L_static: L1 (m/frame) of the world velocity of the six contact joints where the label says
  static; x1.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from watch_blender.core.cliff import MIN_DEPTH
from watch_blender.core.model.output_layout import CONTACT_JOINTS, OUTPUT_SLICES, split_outputs

from . import decoder_torch as dt
from .network import output_stats


@dataclass
class LossWeights:
    simple: float = 1.0
    cr_j3d: float = 500.0
    j2d: float = 1000.0
    transl_c: float = 1.0
    traj: float = 1.0
    cam: float = 1.0
    static: float = 1.0
    # extra factor on L_simple's body-pose term: at 1 it is ~2 % of the total, and the network
    # learned twisted thighs with sideways knees that put the joints in the right places
    simple_body_pose: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of x (B, L, ...) over frames where mask (B, L) holds (0 when none does)."""
    m = mask.to(x.dtype)
    per_frame = x.reshape(x.shape[0], x.shape[1], -1).mean(-1)
    return (per_frame * m).sum() / m.sum().clamp_min(1.0)


def simple_loss(pred: torch.Tensor, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-target normalised MSE on the raw output space; {name: loss}."""
    _, std = output_stats()
    std = std.to(pred.device, pred.dtype)
    valid = batch["valid"].bool()
    out = {}
    for name, (sl, _) in OUTPUT_SLICES.items():
        target = batch[name].reshape(pred.shape[0], pred.shape[1], -1)
        err = ((pred[..., sl] - target) / std[sl]) ** 2
        out[name] = _masked_mean(err, valid & batch[f"{name}_mask"].bool())
    return out


def project_box_units(x_c: torch.Tensor, bbox: torch.Tensor) -> torch.Tensor:
    """Camera-space points (B, L, N, 3) -> box-normalised image coords (B, L, N, 2).

    With the CLIFF feature b = ((cx-W/2)/f, (cy-H/2)/f, s/f): (u - cx)/(s/2) = (x/z - b_xy)/(b_s/2).
    """
    z = x_c[..., 2:3].clamp_min(MIN_DEPTH)
    return (x_c[..., :2] / z - bbox[:, :, None, :2]) / (bbox[:, :, None, 2:3] / 2.0).clamp_min(1e-6)


def _integrate_local(v: torch.Tensor, R: torch.Tensor, p0: torch.Tensor) -> torch.Tensor:
    return dt.integrate_velocity(v, R, p0)


def watch_loss(
    pred: torch.Tensor, batch: dict[str, torch.Tensor], weights: LossWeights | None = None
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss of raw predictions (B, L, OUTPUT_SIZE) on a batch of windows -> (loss, terms)."""
    w = weights or LossWeights()
    valid = batch["valid"].bool()
    terms: dict[str, torch.Tensor] = {}
    simple = simple_loss(pred, batch)
    terms["simple"] = sum(simple.values()) + (w.simple_body_pose - 1.0) * simple["body_pose"]

    dec = dt.decode(pred, batch["cam_angvel"], batch["bbox"], batch["valid"])
    o = split_outputs(pred)
    B, L = pred.shape[:2]
    rest = batch["rest_joints"]

    # camera-space reconstruction (root-aligned 3D joints, 2D reprojection, translation)
    local = torch.cat([dec["R_hc"][:, :, None], dec["body_pose"]], dim=2)
    zero = torch.zeros(B, L, 3, dtype=pred.dtype, device=pred.device)
    _, j_rel = dt.forward_kinematics(local, rest, zero)
    gt_c = batch["joints_c"]
    gt_rel = gt_c - gt_c[:, :, :1]
    pose_mask = valid & batch["body_pose_mask"].bool() & batch["R_hc_mask"].bool()
    terms["cr_j3d"] = _masked_mean(((j_rel - gt_rel) ** 2).sum(-1), pose_mask)
    cam_mask = valid & batch["weak_cam_mask"].bool()
    j_c = j_rel + dec["transl_c"][:, :, None]
    err2d = ((project_box_units(j_c, batch["bbox"]) - project_box_units(gt_c, batch["bbox"])) ** 2).sum(-1)
    terms["j2d"] = _masked_mean(err2d, cam_mask & pose_mask)
    terms["transl_c"] = _masked_mean((dec["transl_c"] - batch["transl_c"]).abs(), cam_mask)

    # teacher-forced trajectories (B.3)
    p_gt = batch["pelvis_w"]
    R_hw_gt = batch["R_hw"]
    h_mask = valid & batch["v_h_mask"].bool()
    t_orient = _integrate_local(o["v_h"], R_hw_gt, p_gt[:, 0])
    t_vel = _integrate_local(batch["v_h"], dec["R_hw"], p_gt[:, 0])
    terms["traj"] = _masked_mean((t_orient - p_gt).abs() + (t_vel - p_gt).abs(), h_mask)
    c_gt = batch["cam_t"]
    c_mask = batch["v_cam_mask"].bool() & batch["cam_rp_mask"].bool()
    c_orient = _integrate_local(o["v_cam"], batch["cam_R"], c_gt[:, 0])
    c_vel = _integrate_local(batch["v_cam"], dec["R_cam"], c_gt[:, 0])
    terms["cam"] = _masked_mean((c_orient - c_gt).abs() + (c_vel - c_gt).abs(), c_mask)

    # static contacts: world velocity of joints labelled static should vanish
    local_w = torch.cat([dec["R_hw"][:, :, None], dec["body_pose"]], dim=2)
    _, j_w = dt.forward_kinematics(local_w, rest, dec["pelvis_w"])
    feet = j_w[:, :, list(CONTACT_JOINTS)]
    if L > 1:
        vel = (feet[:, 1:] - feet[:, :-1]).norm(dim=-1)  # (B, L-1, 6)
        label = (batch["contact"][:, :-1] > 0.5) & (batch["contact_mask"][:, :-1, None].bool())
        label = label & valid[:, :-1, None] & valid[:, 1:, None]
        terms["static"] = (vel * label).sum() / label.sum().clamp_min(1)
    else:
        terms["static"] = pred.new_zeros(())

    total = sum(getattr(w, k) * v for k, v in terms.items())
    report = {k: float(v.detach()) for k, v in terms.items()}
    report.update({f"simple/{k}": float(v.detach()) for k, v in simple.items()})
    report["total"] = float(total.detach())
    return total, report
