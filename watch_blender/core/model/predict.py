"""Observations -> decoded world motion at the video's fps: the model stage of the pipeline.

``predict(obs, runner)`` returns the keyword arguments of ``core.result.result_from_world`` (minus
``source``), so the pipeline does ``result_from_world(**predict(obs, runner), source=name)``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..progress import CancelToken, ProgressFn, no_progress, scaled
from .conditions import USE_LM3D, decoded_to_native, get_field, observations_to_conditions
from .decoder import Decoded, decode
from .onnx_runner import WatchRunner
from .smoothing import smooth_outputs

GROUND_DEFAULT = os.environ.get("WATCH_GROUND", "1") == "1"  # TEMP: for the comparison
ABLATIONS = ("full", "no_cam_vel", "hard", "static_camera")


def apply_ablation(conditions: dict[str, np.ndarray], ablation: str) -> dict[str, np.ndarray]:
    """Conditions for an evaluation row: 'no_cam_vel' zeroes the translation cue, 'static_camera'
    also replaces the angular velocity by identity (the camera is assumed not to move)."""
    if ablation not in ABLATIONS:
        raise ValueError(f"unknown ablation {ablation!r}; use one of {ABLATIONS}")
    c = dict(conditions)
    if ablation in ("no_cam_vel", "static_camera"):
        c["cam_vel"] = np.zeros_like(c["cam_vel"])
    if ablation == "static_camera":
        eye = np.array([1, 0, 0, 0, 1, 0], dtype=c["cam_angvel"].dtype)
        c["cam_angvel"] = np.broadcast_to(eye, c["cam_angvel"].shape).copy()
    return c


def run_model(
    conditions: dict[str, np.ndarray],
    valid: np.ndarray,
    runner: WatchRunner,
    ablation: str = "full",
    foot_lock: bool = False,
    rest_joints: np.ndarray | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    smooth: bool = False,
    pin_feet: bool = False,
    hinge: bool = False,
    fuse: bool = False,
    parallax_measured: bool = True,
    ground: bool = False,
) -> Decoded:
    """30 Hz conditions -> decoded 30 Hz motion (network + analytical decoder).

    smooth: the raw outputs smoothed over time first (core.model.smoothing: Hampel, then Gaussian);
    hinge (with rest_joints): knees and elbows as hinges (core.model.limb_hinges) after decoding;
    foot_lock (with rest_joints): core.model.foot_lock's pelvis lock after that; fuse: the pelvis and
    camera trajectories solved with the camera-space pelvis (core.model.trajectory_fusion; with
    parallax_measured, frames without the translation cue count as frames without parallax);
    pin_feet (with foot_lock): the legs bent onto the planted feet last; ground: foot_lock and fuse
    as rows of the ground-contact solve, the world stood on its floor (core.model.grounding).
    """
    c = apply_ablation(conditions, ablation)
    raw = runner(c, valid, progress=progress, cancel=cancel)
    if smooth:
        raw = smooth_outputs(raw)
    return decode(
        raw,
        c["cam_angvel"],
        c["bbox"],
        valid,
        hard=ablation == "hard",
        foot_lock=foot_lock,
        rest_joints=rest_joints,
        pin_feet=pin_feet,
        hinge=hinge,
        fuse=fuse,
        cam_vel=c["cam_vel"] if parallax_measured else None,
        ground=ground,
    )


def parallax_measured(obs: Any) -> bool:
    """Whether a missing translation cue in these observations means the camera showed no parallax:
    yes for the front end's estimate and a static camera, no for a gyro (it measures no
    translation) or a scene camera without positions."""
    cam = get_field(obs, "camera", default=None)
    source = getattr(cam, "source", "estimate")
    if source == "gyro_csv":
        return False
    if source == "camera_track":
        return bool(np.any(cam.trans_valid))
    return True


def predict(
    obs: Any,
    runner: WatchRunner,
    foot_lock: bool = False,
    ablation: str = "full",
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    smooth: bool = True,
    pin_feet: bool = False,
    hinge: bool = True,
    fuse: bool = True,
    ground: bool = True,
    use_lm3d: bool = USE_LM3D,
) -> dict[str, Any]:
    """Observations (see core.model.conditions) -> keyword arguments of result_from_world (no source).

    smooth, hinge, foot_lock and fuse are the post-processes (temporal smoothing; knees and elbows
    bent about their flexion axes only; planted feet; the picture). With ``ground`` (the add-on's
    way) foot_lock and fuse are rows of one ground-contact solve and the world is stood on the
    floor found from the feet (core.model.grounding, docs/GROUNDING.md); without it they are the
    earlier pelvis lock and camera fusion (kept for the comparison rows). pin_feet (with
    foot_lock) also bends the legs so that planted feet stay still. use_lm3d: give the network the
    detector's 3D landmarks (core.model.conditions.USE_LM3D: not by default).
    """
    from ..default_body import default_rest_joints

    progress("model", 0.0)
    cond, valid, info = observations_to_conditions(obs, use_lm3d)
    rest = default_rest_joints()
    dec = run_model(cond, valid, runner, ablation, foot_lock, rest[:22], scaled(progress, 0.0, 0.9), cancel,
                    smooth=smooth, pin_feet=pin_feet, hinge=hinge, fuse=fuse,
                    parallax_measured=parallax_measured(obs), ground=ground)  # fmt: skip
    rest_scaled = rest * dec.body_scale
    T, fps = info["T"], info["fps"]
    nat = decoded_to_native(dec, fps, T, info["frame_times"])
    kp = np.asarray(get_field(obs, "kp2d"), dtype=np.float32)
    person = np.asarray(get_field(obs, "person_valid", default=np.ones(T, bool)), dtype=bool)
    frames = np.asarray(get_field(obs, "frame_index", default=np.arange(T)), dtype=np.int64)
    progress("model", 1.0)
    return {
        "local_rot": nat.local_rot,
        "pelvis_w": nat.pelvis_w,
        "cam_R": nat.R_cam,
        "cam_t": nat.cam_t,
        "focal_px": info["focal_px"],
        "image_size": tuple(int(v) for v in info["image_size"]),
        "rest_joints": rest_scaled,
        "contact": nat.contact,
        "kp2d": kp,
        "valid": person,
        "frame_index": frames,
        "fps": fps,
        "R_hc": nat.R_hc,
        "transl_c": nat.transl_c,
        "body_scale": dec.body_scale,
        "floor": dec.floor,
    }
