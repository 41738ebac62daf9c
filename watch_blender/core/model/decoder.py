"""Analytical decoding of the network's raw outputs into camera- and world-space motion (numpy).

Paper sec. 3.2-3.4: the camera orientation comes from the predicted roll-pitch and the measured
angular velocity (eq. 1-3), the body's world orientation from eq. 4, both trajectories from the
predicted local velocities (eq. 7). ``training.decoder_torch`` is the torch twin; a test
holds the two equal.

All arrays are one sequence at 30 Hz, time-major: ``(T, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..cliff import weak_cam_to_translation
from ..geometry import sixd_to_matrix
from ..heading import camera_orientation, integrate_velocity
from . import foot_lock as feet
from .grounding import ground_motion
from .limb_hinges import hinge_limbs
from .output_layout import OUTPUT_SIZE, split_outputs
from .trajectory_fusion import fuse_trajectories


@dataclass
class Decoded:
    """One decoded sequence (30 Hz unless resampled). Rotations are (T, ..., 3, 3) matrices."""

    body_pose: np.ndarray  # (T, 21, 3, 3) local rotations of joints 1..21
    R_hc: np.ndarray  # (T, 3, 3) body-to-camera
    transl_c: np.ndarray  # (T, 3) pelvis in C
    R_cam: np.ndarray  # (T, 3, 3) camera-to-world
    R_hw: np.ndarray  # (T, 3, 3) body-to-world (eq. 4)
    pelvis_w: np.ndarray  # (T, 3) pelvis in W
    cam_t: np.ndarray  # (T, 3) camera centre in W (frame 0 at the origin)
    contact: np.ndarray  # (T, 6) P(static), window_spec order
    body_scale: float
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    floor: str = ""  # how the floor was found (core.model.floor), "" when the motion was not grounded

    @property
    def local_rot(self) -> np.ndarray:
        """(T, 22, 3, 3) local rotations with joint 0 = R_hw (what core.result expects)."""
        return np.concatenate([self.R_hw[:, None], self.body_pose], axis=1)

    def __len__(self) -> int:
        return int(self.R_hw.shape[0])


def transl_from_bbox_feature(weak_cam: np.ndarray, bbox: np.ndarray) -> np.ndarray:
    """CLIFF weak camera (..., 3) + box feature (..., 3) -> camera-space root translation (..., 3).

    The translation depends on the box only through the CLIFF feature ((cx-W/2)/f, (cy-H/2)/f,
    s/f), so the decoder needs neither pixels nor the focal length: it is
    :func:`core.cliff.weak_cam_to_translation` with f = 1 and the principal point at 0.
    """
    return weak_cam_to_translation(weak_cam, bbox, 1.0, np.zeros(2))


def window_body_scale(scale: np.ndarray, valid: np.ndarray | None) -> float:
    """Mean of per-frame body scales (T,) over valid frames (all frames when none is valid)."""
    scale = np.asarray(scale, dtype=np.float64).reshape(-1)
    if valid is None or not np.any(valid):
        return float(np.mean(scale)) if scale.size else 1.0
    return float(np.mean(scale[np.asarray(valid, dtype=bool)]))


def decode(
    outputs: np.ndarray,
    cam_angvel: np.ndarray,
    bbox: np.ndarray,
    valid: np.ndarray | None = None,
    hard: bool = False,
    foot_lock: bool = False,
    rest_joints: np.ndarray | None = None,
    pin_feet: bool = False,
    hinge: bool = False,
    fuse: bool = False,
    cam_vel: np.ndarray | None = None,
    ground: bool = False,
) -> Decoded:
    """Raw outputs (T, OUTPUT_SIZE) + conditions -> :class:`Decoded`.

    cam_angvel (T, 6): the 6D camera angular velocity fed to the network (identity if static).
    bbox (T, 3): the CLIFF box feature fed to the network. valid (T,) bool: frames with a person
    (for the body-scale mean). ``hard=True`` is the paper's 'hard decoding' ablation: the pelvis is
    put into W through the camera, ``pelvis_w = cam_t + R_cam transl_c``, instead of integrating
    v_h; otherwise eq. 7 integrates v_h from the first valid frame a, where the pelvis is put
    through the camera (``p_a = cam_t_a + R_cam_a transl_c_a``; a = 0 gives the paper's
    ``p0 = R_cam_0 transl_c_0``). Frames without a person hold the nearest valid transl_c.
    The post-processes, in this order: ``hinge`` turns knees and elbows about their flexion axes
    only (core.model.limb_hinges); ``foot_lock`` takes the contact joints' slide out of the pelvis
    steps (core.model.foot_lock.lock_pelvis); ``fuse`` solves the pelvis and camera trajectories
    together with the camera-space pelvis (core.model.trajectory_fusion; not with ``hard``, which
    is that observation alone); ``pin_feet`` (with foot_lock) bends the legs onto the planted feet's
    anchors. With ``ground`` (core.model.predict's default) foot_lock and fuse are instead the
    planted-feet and picture rows of core.model.grounding's solve, which also makes the camera's
    roll-pitch agree with the measured rotation and stands W on the floor found from the feet
    (``Decoded.floor`` says how). hinge, foot_lock and ground need the skeleton ``rest_joints``
    (22, 3) in S at unit scale (scaled here by the predicted body scale).
    """
    outputs = np.asarray(outputs, dtype=np.float64)
    if outputs.ndim != 2 or outputs.shape[1] != OUTPUT_SIZE:
        raise ValueError(f"outputs must be (T, {OUTPUT_SIZE}), got {outputs.shape}")
    T = outputs.shape[0]
    if np.shape(cam_angvel) != (T, 6) or np.shape(bbox) != (T, 3):
        raise ValueError(f"cam_angvel must be (T, 6) and bbox (T, 3) with T = {T}")
    o = split_outputs(outputs)
    body_pose = sixd_to_matrix(o["body_pose"])
    R_hc = sixd_to_matrix(o["R_hc"])
    transl_c = transl_from_bbox_feature(o["weak_cam"], bbox)
    if valid is not None:
        transl_c = hold_nearest_valid(transl_c, valid)
    R_cam = camera_orientation(sixd_to_matrix(o["cam_rp"]), sixd_to_matrix(cam_angvel))
    R_hw = R_cam @ R_hc
    cam_t = integrate_velocity(o["v_cam"], R_cam)
    through_camera = cam_t + np.einsum("tij,tj->ti", R_cam, transl_c)
    if hard:
        pelvis_w = through_camera
    else:
        # eq. 7 from the first frame with a person: p_a = c_a + R_cam_a transl_c_a (a = 0: R_cam_0 transl_c_0)
        a = first_valid(valid, T)
        pelvis_w = integrate_velocity(o["v_h"], R_hw)
        pelvis_w += through_camera[a] - pelvis_w[a]
    contact = np.clip(o["contact"], 0.0, 1.0)
    scale = window_body_scale(o["body_scale"][:, 0], valid)
    dec = Decoded(body_pose, R_hc, transl_c, R_cam, R_hw, pelvis_w, cam_t, contact, scale)
    if (hinge or foot_lock) and rest_joints is None:
        raise ValueError("hinge and foot_lock need rest_joints (22, 3)")
    rest = None if rest_joints is None else np.asarray(rest_joints)[:22] * scale
    if hinge:
        dec.body_pose = hinge_limbs(dec.local_rot, rest)[:, 1:]
    if ground and not hard:
        if rest is None:
            raise ValueError("ground needs rest_joints (22, 3)")
        found = ground_motion(
            dec, rest, sixd_to_matrix(cam_angvel), valid, cam_vel, feet=foot_lock, picture=fuse
        )
        dec.floor = found.source
    else:
        if foot_lock:
            dec.pelvis_w = feet.lock_pelvis(dec.local_rot, dec.pelvis_w, contact, rest)
        if fuse and not hard:
            dec.pelvis_w, dec.cam_t = fuse_trajectories(dec.pelvis_w, dec.cam_t, R_cam, transl_c, valid, contact,
                                                         cam_vel)  # fmt: skip
    if foot_lock and pin_feet:
        dec.body_pose = feet.pin_feet(dec.local_rot, dec.pelvis_w, dec.contact, rest)[:, 1:]
    return dec


def first_valid(valid: np.ndarray | None, T: int) -> int:
    """Index of the first valid frame (0 when none is, or no mask is given)."""
    if valid is None:
        return 0
    v = np.asarray(valid, dtype=bool).reshape(T)
    return int(np.argmax(v)) if v.any() else 0


def hold_nearest_valid(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """x (T, ...) with frames where ``valid`` is False replaced by the nearest valid frame's value.

    The camera-space translation of a frame without a person (no box) is meaningless; holding the
    nearest seen value keeps the Result finite and smooth across gaps.
    """
    v = np.asarray(valid, dtype=bool).reshape(len(x))
    if v.all() or not v.any():
        return x
    idx = np.flatnonzero(v)
    t = np.arange(len(x))
    pos = np.searchsorted(idx, t)
    left = idx[np.clip(pos - 1, 0, len(idx) - 1)]
    right = idx[np.clip(pos, 0, len(idx) - 1)]
    return x[np.where(np.abs(t - left) <= np.abs(right - t), left, right)]
