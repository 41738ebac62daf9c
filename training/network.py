"""The WATCH network: per-condition MLPs summed (eq. 6), a RoPE transformer encoder, one linear head.

Inputs per frame follow window_spec.CONDITIONS; the output is the flat raw-output vector in
window_spec.OUTPUTS order (core.model.output_layout), already de-normalised to the raw target
space, with P(static) through a sigmoid and body_scale replaced by its mean over valid frames.
The graph exports to ONNX with dynamic batch and length (training.export).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from watch_blender.core.model.output_layout import CONDITION_NAMES, OUTPUT_SIZE, OUTPUT_SLICES
from watch_blender.core.window_spec import NUM_KP, condition_size

# Fixed affine of the raw output space: output = mean + std * head. L_simple divides errors by std,
# so every target contributes on a comparable scale (metres-per-frame velocities are ~0.05).
_OUTPUT_STATS: dict[str, tuple[float, float]] = {
    "body_pose": (0.0, 1.0),
    "R_hc": (0.0, 1.0),
    "weak_cam": (0.0, 0.3),  # s gets a mean of 1 below
    "cam_rp": (0.0, 1.0),
    "v_h": (0.0, 0.05),
    "v_cam": (0.0, 0.05),
    "contact": (0.0, 1.0),  # through a sigmoid instead
    "aux_h_rp": (0.0, 1.0),
    "aux_yaw_rate": (0.0, 0.05),  # cos gets a mean of 1 below
    "body_scale": (1.0, 0.1),
}
_IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
_LOG_SCALE_STD = 0.5  # weak_cam s = exp(0.5 h): s = 1 at the start, always > 0
# Rotation means (6D): rest pose, level camera; an upright body facing the camera has
# R_hc = R_x(180 deg) and body roll-pitch R_rp = R_z(180 deg).
_MEAN_6D = {
    "body_pose": _IDENTITY_6D,
    "cam_rp": _IDENTITY_6D,
    "R_hc": (1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
    "aux_h_rp": (-1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
}


def output_stats() -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std) of the raw output space, each (OUTPUT_SIZE,)."""
    mean = torch.zeros(OUTPUT_SIZE)
    std = torch.ones(OUTPUT_SIZE)
    for name, (sl, _) in OUTPUT_SLICES.items():
        m, s = _OUTPUT_STATS[name]
        mean[sl], std[sl] = m, s
    s = OUTPUT_SLICES
    for name, m6 in _MEAN_6D.items():
        mean[s[name][0]] = torch.tensor(m6).repeat(s[name][0].stop // 6 - s[name][0].start // 6)
    mean[s["weak_cam"][0].start] = 1.0
    std[s["weak_cam"][0].start] = 0.5
    yaw = s["aux_yaw_rate"][0].start
    mean[yaw], mean[yaw + 2] = 1.0, 1.0
    std[yaw], std[yaw + 2] = 0.01, 0.01
    return mean, std


@dataclass
class NetConfig:
    d_model: int = 160
    layers: int = 4
    heads: int = 4
    ff_mult: int = 2
    dropout: float = 0.1
    lm3d_dropout: float = 0.5  # probability per window that the lm3d condition is dropped in training
    rope_base: float = 10000.0
    # per-frame temporal differences of the box feature and keypoints as one more summed condition
    # (computed inside the graph, so the ONNX inputs are unchanged)
    motion_features: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def rope_tables(
    length: int, dim: int, base: float, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """cos and sin tables (L, dim/2) of rotary position embedding."""
    inv = base ** (-torch.arange(0, dim, 2, device=device, dtype=torch.float32) / dim)
    ang = torch.arange(length, device=device, dtype=torch.float32)[:, None] * inv[None]
    return torch.cos(ang), torch.sin(ang)


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate feature pairs (first half, second half) of x (B, H, L, D) by position angles."""
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1)


MOTION_FEATURE_SIZE = 2 * (3 + 2 * NUM_KP + 1)
_BOX_RATE_GAIN = 30.0  # box-feature steps per 30 Hz frame are ~0.01: bring them to ~1
_KP_RATE_GAIN = 10.0  # keypoint steps in box units (half a box = 1) are ~0.05


def motion_features(kp2d: torch.Tensor, bbox: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Backward and forward frame differences (B, L, MOTION_FEATURE_SIZE) of the box and keypoints.

    kp2d (B, L, 21, 3), bbox (B, L, 3) CLIFF feature, valid (B, L) float. Per direction: 3 box
    columns (the scale as log(s/f), so its difference is the relative approach rate), 42 keypoint
    columns, and a flag that the difference exists. A difference is zero where either frame is
    invalid, or (for a keypoint) missing in either. The per-frame MLPs cannot
    see neighbouring frames, and attention recovers a precise one-frame difference poorly, while
    the pelvis velocity v_h is about exactly such differences (image motion and looming).
    """
    B = bbox.shape[0]
    box = torch.cat([bbox[..., :2], torch.log(bbox[..., 2:3].clamp_min(1e-4))], -1) * _BOX_RATE_GAIN
    both = valid[:, 1:] * valid[:, :-1]  # (B, L-1)
    seen = (kp2d[..., 2] > 0).to(kp2d.dtype)
    kp_both = (seen[:, 1:] * seen[:, :-1] * both[..., None])[..., None]  # (B, L-1, 21, 1)
    d_box = (box[:, 1:] - box[:, :-1]) * both[..., None]
    d_kp = ((kp2d[:, 1:, :, :2] - kp2d[:, :-1, :, :2]) * kp_both * _KP_RATE_GAIN).flatten(2)
    step = torch.cat([d_box, d_kp, both[..., None]], -1)
    pad = bbox.new_zeros((B, 1, MOTION_FEATURE_SIZE // 2))  # not step[:, :1]: empty when L = 1
    return torch.cat([torch.cat([pad, step], 1), torch.cat([step, pad], 1)], -1)


class Block(nn.Module):
    """Pre-norm transformer encoder layer with rotary self-attention."""

    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.norm1 = nn.LayerNorm(cfg.d_model)
        self.qkv = nn.Linear(cfg.d_model, 3 * cfg.d_model)
        self.proj = nn.Linear(cfg.d_model, cfg.d_model)
        self.norm2 = nn.LayerNorm(cfg.d_model)
        self.ff = nn.Sequential(
            nn.Linear(cfg.d_model, cfg.ff_mult * cfg.d_model),
            nn.GELU(),
            nn.Linear(cfg.ff_mult * cfg.d_model, cfg.d_model),
        )
        self.drop = nn.Dropout(cfg.dropout)

    def forward(
        self, x: torch.Tensor, bias: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor
    ) -> torch.Tensor:
        B, L, D = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(B, L, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        q, k = apply_rope(q, cos, sin), apply_rope(k, cos, sin)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        x = x + self.drop(self.proj(a.transpose(1, 2).reshape(B, L, D)))
        return x + self.drop(self.ff(self.norm2(x)))


class WatchNet(nn.Module):
    """conditions (B, L, ...) + valid (B, L) -> raw outputs (B, L, OUTPUT_SIZE)."""

    def __init__(self, cfg: NetConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or NetConfig()
        d = self.cfg.d_model
        if d % self.cfg.heads or (d // self.cfg.heads) % 2:
            raise ValueError("d_model must split into heads of even size")
        self.embed = nn.ModuleDict(
            {
                n: nn.Sequential(nn.Linear(condition_size(n), d), nn.GELU(), nn.Linear(d, d))
                for n in CONDITION_NAMES
            }
        )
        if self.cfg.motion_features:
            self.embed_motion = nn.Sequential(nn.Linear(MOTION_FEATURE_SIZE, d), nn.GELU(), nn.Linear(d, d))
            with torch.no_grad():  # starts as a no-op, so a checkpoint without it fine-tunes from itself
                self.embed_motion[2].weight.zero_()
                self.embed_motion[2].bias.zero_()
        self.blocks = nn.ModuleList([Block(self.cfg) for _ in range(self.cfg.layers)])
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, OUTPUT_SIZE)
        mean, std = output_stats()
        self.register_buffer("out_mean", mean)
        self.register_buffer("out_std", std)
        self.register_buffer("identity_6d", torch.tensor(_IDENTITY_6D))
        with torch.no_grad():  # start at the output means
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()

    def forward(
        self,
        kp2d: torch.Tensor,
        bbox: torch.Tensor,
        cam_angvel: torch.Tensor,
        cam_vel: torch.Tensor,
        lm3d: torch.Tensor,
        valid: torch.Tensor,
    ) -> torch.Tensor:
        B, L = kp2d.shape[:2]
        valid = valid.to(kp2d.dtype)
        if self.training and self.cfg.lm3d_dropout > 0:
            keep = (torch.rand(B, 1, 1, device=lm3d.device) >= self.cfg.lm3d_dropout).to(lm3d.dtype)
            lm3d = lm3d * keep
        # small camera rotations per frame: centre on identity and magnify so the MLP sees them
        feats = {
            "kp2d": kp2d.reshape(B, L, -1),
            "bbox": bbox,
            "cam_angvel": (cam_angvel - self.identity_6d) * 20.0,
            "cam_vel": cam_vel,
            "lm3d": lm3d,
        }
        x = sum(self.embed[n](feats[n]) for n in CONDITION_NAMES)
        if self.cfg.motion_features:
            x = x + self.embed_motion(motion_features(kp2d, bbox, valid))
        # padding / unseen frames are not attended to; a large finite bias keeps an all-invalid window finite
        bias = ((1.0 - valid) * -1e4)[:, None, None, :]
        cos, sin = rope_tables(L, self.cfg.d_model // self.cfg.heads, self.cfg.rope_base, x.device)
        for blk in self.blocks:
            x = blk(x, bias, cos, sin)
        h = self.head(self.norm(x))
        return self._finish(h, h * self.out_std + self.out_mean, valid)

    def _finish(self, h: torch.Tensor, raw: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        s = OUTPUT_SLICES
        assert s["body_scale"][0].stop == OUTPUT_SIZE, "body_scale must be the last output"
        assert s["contact"][0].start > s["weak_cam"][0].start
        c, b, w = s["contact"][0], s["body_scale"][0], s["weak_cam"][0].start
        # the CLIFF scale must stay positive (depth = 2 f / (s b)): predict its logarithm
        cam_s = torch.exp(_LOG_SCALE_STD * h[..., w : w + 1])
        contact = torch.sigmoid(h[..., c])
        scale = raw[..., b]  # (B, L, 1)
        n = valid.sum(1, keepdim=True)[..., None]  # (B, 1, 1)
        mean_valid = (scale * valid[..., None]).sum(1, keepdim=True) / n.clamp_min(1.0)
        mean_all = scale.mean(1, keepdim=True)
        scale = torch.where(n > 0, mean_valid, mean_all).expand_as(scale)
        return torch.cat(
            [raw[..., :w], cam_s, raw[..., w + 1 : c.start], contact, raw[..., c.stop : b.start], scale],
            dim=-1,
        )


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
