"""Detector and camera observations (native fps) -> the network's conditions (30 Hz), and back.

DESIGN.md "Time": the network runs at 30 Hz; conditions are resampled from the video's fps and the
decoded outputs resampled back (slerp for rotations, linear for positions) so that the Result has
one row per video frame.

The observations record (a mapping or an object with these attributes), T native frames:
  fps, kp2d (T, 21, 3) pixels + conf, box (T, 3) pixels (cx, cy, s), lm3d (T, 21, 3) metres
  + lm3d_valid (T,), person_valid (T,), focal_px, image_size (W, H), cam_dR (T, 3, 3) camera
  body-frame rotation between consecutive native frames (``dR`` is accepted too; absent = static),
  trans_dir (T, 3) unit camera motion direction in C + trans_valid (T,) (absent = no cue).
  times (T,) optional: each frame's time in seconds, for a variable frame rate (absent = i / fps).
  The three camera fields may instead sit on ``obs.camera`` (core.perception's Observations holds a
  CameraMotion there).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..cliff import bbox_feature, normalize_keypoints
from ..errors import InputFormatError
from ..geometry import matrix_to_6d, resample_linear, resample_rotations
from ..heading import body_angular_velocity, integrate_angular_velocity
from ..window_spec import NET_FPS, NUM_KP
from .decoder import Decoded

_MISSING = object()
# The detector's 3D landmarks (BlazePose's world landmarks) are not given to the network: on the
# validation renders every world figure is as good or better without them and the network's own
# speed is 0.65 of the truth instead of 0.60 (docs/MODEL_CARD.md, "The velocity bias"). The network
# was trained with them missing in about half the windows, so it reads their absence as it should.
USE_LM3D = False


def get_field(obs: Any, *names: str, default: Any = _MISSING) -> Any:
    """obs[name] or obs.name for the first name present; ``default`` (or an InputFormatError) otherwise."""
    for n in names:
        if isinstance(obs, dict):
            if n in obs and obs[n] is not None:
                return obs[n]
        elif getattr(obs, n, None) is not None:
            return getattr(obs, n)
    if default is _MISSING:
        raise InputFormatError(f"The observations lack '{names[0]}'; the perception stage must provide it.")
    return default


def net_times(T: int, fps: float, times: np.ndarray | None = None) -> np.ndarray:
    """Times (s) of the 30 Hz frames covering T native frames at ``fps`` (or at ``times`` (T,) s)."""
    if T <= 0:
        return np.zeros(0)
    span = (T - 1) / fps if times is None else float(times[-1] - times[0])
    n = int(np.floor(span * NET_FPS + 1e-6)) + 1
    return np.arange(n) / NET_FPS


def frame_times(obs: Any, T: int) -> np.ndarray | None:
    """Each native frame's time (T,) s from the first for a variable-rate video (obs.times), else None."""
    times = get_field(obs, "times", default=None)
    if times is None:
        return None
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(times) != T or not np.all(np.diff(times) > 0):
        raise InputFormatError(f"The observations' frame times must be {T} increasing values in seconds.")
    return times - times[0]


def _same_grid(T: int, fps: float) -> bool:
    return abs(fps - NET_FPS) < 1e-6


def resample_masked(
    x: np.ndarray, ok: np.ndarray, t_src: np.ndarray, t_dst: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear resampling along axis 0 where both neighbours are ok, the nearest sample elsewhere.

    x (T, *S, ...) with ok (T, *S) -> (x' (N, *S, ...), ok' (N, *S)): a missing keypoint is
    never blended with a present one.
    """
    x = np.asarray(x, dtype=np.float64)
    ok = np.asarray(ok, dtype=bool)
    T = len(x)
    if T == 1:
        return np.repeat(x, len(t_dst), 0), np.repeat(ok, len(t_dst), 0)
    t_c = np.clip(t_dst, t_src[0], t_src[-1])
    i = np.clip(np.searchsorted(t_src, t_c, side="right") - 1, 0, T - 2)
    w = (t_c - t_src[i]) / (t_src[i + 1] - t_src[i])
    extra = (1,) * (x.ndim - ok.ndim)
    wx = w.reshape((-1,) + (1,) * (x.ndim - 1))
    lin = (1 - wx) * x[i] + wx * x[i + 1]
    both = ok[i] & ok[i + 1]
    near = np.where(w < 0.5, i, i + 1)
    near_x = x[near]
    out = np.where(both.reshape(both.shape + extra), lin, near_x)
    return out, np.where(both, True, ok[near])


def observations_to_conditions(
    obs: Any, use_lm3d: bool = USE_LM3D
) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, Any]]:
    """-> (conditions {name: (N, ...)} float32 at 30 Hz, valid (N,) bool, info).

    use_lm3d: give the network the detector's 3D landmarks (``USE_LM3D``: not by default); without
    them the lm3d condition is all zeros, its validity 0, as in training windows that lack them.

    info: fps, T (native frames), times (N,), frame_times (T,) s or None (constant rate), focal_px,
    image_size, box (N, 3) pixels.
    """
    fps = float(get_field(obs, "fps"))
    if not fps > 0:
        raise InputFormatError(f"The observations' fps must be positive, got {fps}.")
    kp = np.asarray(get_field(obs, "kp2d"), dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (NUM_KP, 3):
        raise InputFormatError(f"kp2d must be (T, {NUM_KP}, 3) pixels + confidence, got {kp.shape}.")
    T = len(kp)
    box = np.asarray(get_field(obs, "box"), dtype=np.float64).reshape(T, 3)
    person = np.asarray(get_field(obs, "person_valid", default=np.ones(T, bool)), dtype=bool).reshape(T)
    focal = float(np.asarray(get_field(obs, "focal_px")).reshape(-1)[0])
    size = np.asarray(get_field(obs, "image_size"), dtype=np.float64).reshape(2)
    lm = np.asarray(get_field(obs, "lm3d", default=np.zeros((T, NUM_KP, 3))), dtype=np.float64).reshape(
        T, NUM_KP, 3
    )
    lm_ok = (
        np.asarray(get_field(obs, "lm3d_valid", default=np.zeros(T, bool)), dtype=bool).reshape(T) & person
    )
    if not use_lm3d:
        lm_ok = np.zeros(T, bool)
    # the camera's cues sit on obs.camera (a perception CameraMotion) or on obs itself (a flat dict)
    cam = get_field(obs, "camera", default=None)
    cam = obs if cam is None else cam
    dR = get_field(cam, "cam_dR", "dR", default=None)
    dR = (
        np.broadcast_to(np.eye(3), (T, 3, 3))
        if dR is None
        else np.asarray(dR, dtype=np.float64).reshape(T, 3, 3)
    )
    tdir = np.asarray(get_field(cam, "trans_dir", default=np.zeros((T, 3))), dtype=np.float64).reshape(T, 3)
    t_ok = np.asarray(get_field(cam, "trans_valid", default=np.zeros(T, bool)), dtype=bool).reshape(T)
    if T == 0:
        raise InputFormatError("The observations have no frames.")

    times = frame_times(obs, T)
    t_src = np.arange(T) / fps if times is None else times
    t_dst = net_times(T, fps, times)
    if _same_grid(T, fps) and times is None:
        kp_n, box_n, valid, lm_n, lm_ok_n, tdir_n, t_ok_n = kp, box, person, lm, lm_ok, tdir, t_ok
        R_n = integrate_angular_velocity(dR)
    else:
        kp_ok = (kp[..., 2] > 0) & person[:, None]
        kp_n, _ = resample_masked(kp, kp_ok, t_src, t_dst)
        box_n, valid = resample_masked(box, person, t_src, t_dst)
        lm_n, lm_ok_n = resample_masked(lm, lm_ok, t_src, t_dst)
        tdir_n, t_ok_n = resample_masked(tdir, t_ok, t_src, t_dst)
        R_n = resample_rotations(integrate_angular_velocity(dR), t_src, t_dst)
    N = len(t_dst)
    v = valid[:, None]
    kp2d = np.where(v[..., None], normalize_keypoints(kp_n, box_n), 0.0)
    bbox = np.where(v, bbox_feature(box_n, focal, size), 0.0)
    norm = np.linalg.norm(tdir_n, axis=-1, keepdims=True)
    t_ok_n = t_ok_n & (norm[:, 0] > 1e-9)
    cam_vel = np.concatenate(
        [np.where(t_ok_n[:, None], tdir_n / np.maximum(norm, 1e-9), 0.0), t_ok_n[:, None]], -1
    )
    lm_ok_n = lm_ok_n & valid
    lm3d = np.concatenate([lm_n.reshape(N, -1) * lm_ok_n[:, None], lm_ok_n[:, None]], -1)
    conditions = {
        "kp2d": kp2d,
        "bbox": bbox,
        "cam_angvel": matrix_to_6d(body_angular_velocity(R_n)),
        "cam_vel": cam_vel,
        "lm3d": lm3d,
    }
    info = {"fps": fps, "T": T, "times": t_dst, "frame_times": times, "focal_px": focal, "image_size": size,
            "box": box_n}  # fmt: skip
    return {k: a.astype(np.float32) for k, a in conditions.items()}, valid.astype(bool), info


def decoded_to_native(dec: Decoded, fps: float, T: int, frame_times: np.ndarray | None = None) -> Decoded:
    """Resample a 30 Hz :class:`Decoded` to T native frames at ``fps``, or at ``frame_times`` (T,) s
    for a variable-rate video (slerp / linear)."""
    if frame_times is None and _same_grid(T, fps) and len(dec) == T:
        return dec
    t_src = np.arange(len(dec)) / NET_FPS
    t_dst = np.arange(T) / fps if frame_times is None else np.asarray(frame_times, dtype=np.float64)
    rot = lambda R: resample_rotations(R, t_src, t_dst)  # noqa: E731
    lin = lambda x: resample_linear(x, t_src, t_dst)  # noqa: E731
    return replace(
        dec,
        body_pose=rot(dec.body_pose),
        R_hc=rot(dec.R_hc),
        transl_c=lin(dec.transl_c),
        R_cam=rot(dec.R_cam),
        R_hw=rot(dec.R_hw),
        pelvis_w=lin(dec.pelvis_w),
        cam_t=lin(dec.cam_t),
        contact=lin(dec.contact),
        extras={k: lin(v) for k, v in dec.extras.items()},
    )
