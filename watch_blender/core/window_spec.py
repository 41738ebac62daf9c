"""The network's per-window arrays: names, per-frame shapes and meaning (DESIGN.md "Network I/O").

One window is ``L`` frames at 30 Hz (L <= 120 in training, any length at inference). The
simulation (training.simulation) produces dicts with exactly these keys; the network
(training.network), the losses and the ONNX inference (core.model) consume them.
Shapes below are per frame, so a window's array is ``(L,) + shape`` and a batch's ``(B, L) + shape``.
Arrays are float32 unless the dtype column says otherwise.
"""

from __future__ import annotations

NET_FPS = 30.0
WINDOW = 120
NUM_KP = 21

# name: (per-frame shape, meaning)
CONDITIONS: dict[str, tuple[tuple[int, ...], str]] = {
    "kp2d": (
        (NUM_KP, 3),
        "keypoints normalised to the box ((x-cx)/(s/2), (y-cy)/(s/2)) and conf; 0 where missing",
    ),
    "bbox": ((3,), "CLIFF box feature ((cx-W/2)/f, (cy-H/2)/f, s/f)"),
    "cam_angvel": (
        (6,),
        "6D of the camera's body-frame angular velocity dR_t = R_t^T R_{t+1} (last repeats)",
    ),
    "cam_vel": ((4,), "unit direction of the camera's motion in C, then a validity flag (0 = no cue)"),
    "lm3d": (
        (NUM_KP * 3 + 1,),
        "detector's body-relative 3D keypoints in C (metres, pelvis-centred), then validity",
    ),
}

# Outputs in the raw space that L_simple supervises, in this order (the network's output vector).
OUTPUTS: dict[str, tuple[tuple[int, ...], str]] = {
    "body_pose": ((21, 6), "6D local rotations of joints 1..21"),
    "R_hc": ((6,), "6D body(S)-to-camera rotation"),
    "weak_cam": ((3,), "CLIFF weak-perspective (s, tx, ty) on the box"),
    "cam_rp": ((6,), "6D camera roll-pitch R_rp (yaw stripped)"),
    "v_h": ((3,), "human local velocity R_hw^T (p_{t+1}-p_t), metres per 30 Hz frame"),
    "v_cam": ((3,), "camera local velocity R_cam^T (c_{t+1}-c_t), metres per 30 Hz frame"),
    "contact": ((6,), "P(static) of left_ankle, left_foot, right_ankle, right_foot, left_wrist, right_wrist"),
    "aux_h_rp": ((6,), "6D body roll-pitch (auxiliary)"),
    "aux_yaw_rate": ((2, 2), "(cos, sin) of the heading rate of the body, then of the camera (auxiliary)"),
    "body_scale": ((1,), "person's size relative to the default skeleton (constant over a window)"),
}

# Ground truth beside the targets, for decoding and the HMR / trajectory losses and metrics.
GROUND_TRUTH: dict[str, tuple[tuple[int, ...], str]] = {
    "R_hw": ((3, 3), "body-to-W rotation"),
    "pelvis_w": ((3,), "pelvis position in W"),
    "cam_R": ((3, 3), "camera-to-W rotation, heading of frame 0 = identity"),
    "cam_t": ((3,), "camera centre in W, frame 0 at the origin"),
    "transl_c": ((3,), "pelvis position in C"),
    "joints_c": ((22, 3), "camera-space positions of joints 0..21"),
    "joints_w": ((22, 3), "world positions of joints 0..21"),
    "kp2d_px": ((NUM_KP, 2), "true keypoint pixels (before noise)"),
    "box": ((3,), "box (cx, cy, s) in pixels"),
}

# Per-window constants (no time axis).
WINDOW_CONSTANTS: dict[str, tuple[tuple[int, ...], str]] = {
    "focal_px": ((1,), "focal length in pixels"),
    "image_size": ((2,), "(W, H) in pixels"),
    "rest_joints": ((22, 3), "the subject's rest joints in S (default skeleton times body_scale)"),
}

# Masks: per frame, bool. ``valid`` marks real (unpadded, person-visible) frames; ``<name>_mask``
# (per frame, bool) says whether the target <name> is supervised (L_simple masking, supp. B.2).
MASKS = ("valid",) + tuple(f"{k}_mask" for k in OUTPUTS)


def output_size() -> int:
    """Length of the network's flat output vector per frame (sum over OUTPUTS)."""
    n = 0
    for shape, _ in OUTPUTS.values():
        size = 1
        for d in shape:
            size *= d
        n += size
    return n


def condition_size(name: str) -> int:
    """Flat size of one condition per frame."""
    size = 1
    for d in CONDITIONS[name][0]:
        size *= d
    return size
