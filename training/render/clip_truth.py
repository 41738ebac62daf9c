"""The ground truth of a rendered clip, as a Result (pure numpy; no bpy).

A motion in W (22 local rotations with joint 0 = R_hw, pelvis path, scaled rest skeleton) and a
camera track in the same W become one Result row per video frame: world SMPL-X parameters, camera
poses and intrinsics, contacts (the simulation's threshold), and kp2d = the projected keypoints with
conf 1 where inside the image. The world is first re-anchored so that the frame-0 camera sits at
the origin with identity heading (paper A.4), as WATCH's own Results are; the floor then lies at
``y = floor_y`` (the frame-0 camera's height above it, W's y is down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.frames import intrinsics_matrix, project_points
from watch_blender.core.geometry import resample_linear, resample_rotations
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.result import Result, result_from_world
from watch_blender.core.skeleton import NUM_BODY_JOINTS, forward_kinematics

from ..simulation.cameras import anchor_of, reanchor_points, reanchor_rotations
from ..simulation.targets import contact_labels

CONTACT_SPEED = 0.15  # m/s, the simulation's threshold (SimConfig.contact_speed)
MIN_VISIBLE_KP = 4  # fewer keypoints inside the picture: the person counts as not seen
MIN_DEPTH = 0.5  # metres: a pelvis closer than this to the camera is not a valid frame


@dataclass
class ClipMotion:
    """A motion to render: local_rot (T, 22, 3, 3) with joint 0 = R_hw, pelvis_w (T, 3) in W (floor
    at y = 0 unless ``floor_y`` says otherwise), body_scale (rest skeleton = default x body_scale)."""

    local_rot: np.ndarray
    pelvis_w: np.ndarray
    body_scale: float
    fps: float = 30.0
    floor_y: float = 0.0

    @property
    def num_frames(self) -> int:
        return int(self.pelvis_w.shape[0])

    def rest_joints(self) -> np.ndarray:
        """(55, 3) the default skeleton times body_scale, in S."""
        return default_rest_joints() * float(self.body_scale)

    def joints_w(self) -> np.ndarray:
        """(T, 22, 3) joint positions in W by forward kinematics."""
        return forward_kinematics(self.local_rot, self.rest_joints()[:NUM_BODY_JOINTS], self.pelvis_w)[1]


def motion_from_clip(clip, start: int = 0, frames: int | None = None, scale: float = 1.0) -> ClipMotion:
    """A window of a training.mocap Clip (or alike) as a ClipMotion, the body scaled by ``scale``.

    Scaling multiplies the skeleton and the pelvis path about W's origin, so the floor (y = 0)
    stays put and the feet do not slide (training.simulation.augment.scale_body).
    """
    stop = clip.num_frames if frames is None else min(clip.num_frames, start + int(frames))
    rot = np.asarray(clip.local_rot, np.float64)[start:stop, :NUM_BODY_JOINTS]
    pel = np.asarray(clip.pelvis_w, np.float64)[start:stop] * float(scale)
    return ClipMotion(rot, pel, float(clip.body_scale) * float(scale), float(getattr(clip, "fps", 30.0)))


def resample_time(
    rot: np.ndarray, pos: np.ndarray, fps_src: float, fps_dst: float, frames: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (T, ..., 3, 3) (slerp) and positions (T, ..., 3) (linear) from fps_src to fps_dst.

    The output covers the same time span, ``frames`` rows (default: as many as fit).
    """
    T = len(pos)
    if abs(fps_src - fps_dst) < 1e-9 and (frames is None or frames == T):
        return np.asarray(rot, np.float64), np.asarray(pos, np.float64)
    n = frames if frames is not None else int(np.floor((T - 1) * fps_dst / fps_src + 1e-9)) + 1
    t_src = np.arange(T) / fps_src
    t_dst = np.minimum(np.arange(n) / fps_dst, t_src[-1])
    return resample_rotations(rot, t_src, t_dst), resample_linear(pos, t_src, t_dst)


def at_fps(motion: ClipMotion, cam_R: np.ndarray, cam_t: np.ndarray, fps: float):
    """The motion and a camera track (both at motion.fps) resampled to the video rate ``fps``.

    -> (ClipMotion at fps, cam_R (N, 3, 3), cam_t (N, 3)).
    """
    rot, pel = resample_time(motion.local_rot, motion.pelvis_w, motion.fps, fps)
    R, c = resample_time(cam_R, cam_t, motion.fps, fps, frames=len(pel))
    return ClipMotion(rot, pel, motion.body_scale, float(fps), motion.floor_y), R, c


def anchored(motion: ClipMotion, cam_R: np.ndarray, cam_t: np.ndarray):
    """Move the world so that the frame-0 camera is at the origin with identity heading.

    -> (ClipMotion with ``floor_y`` set, cam_R, cam_t) in the anchored W.
    """
    A, c0 = anchor_of(cam_R[0], cam_t[0])
    rot = np.array(motion.local_rot, np.float64)
    rot[:, 0] = reanchor_rotations(rot[:, 0], A)
    pel = reanchor_points(motion.pelvis_w, A, c0)
    floor = float(reanchor_points(np.array([0.0, motion.floor_y, 0.0]), A, c0)[1])  # A keeps y
    out = ClipMotion(rot, pel, motion.body_scale, motion.fps, floor)
    return out, reanchor_rotations(cam_R, A), reanchor_points(cam_t, A, c0)


def project_truth(
    motion: ClipMotion, cam_R: np.ndarray, cam_t: np.ndarray, focal_px: float, image_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """kp2d (T, 21, 3) projected keypoints with conf 1 inside the picture (0 elsewhere, x, y kept)
    and valid (T,): pelvis at least MIN_DEPTH in front and >= MIN_VISIBLE_KP keypoints inside."""
    W, H = (int(v) for v in image_size)
    g, p = forward_kinematics(motion.local_rot, motion.rest_joints()[:NUM_BODY_JOINTS], motion.pelvis_w)
    kp_w = keypoints_3d(g, p, scale=motion.body_scale)
    proj = project_points(kp_w, cam_R, cam_t, intrinsics_matrix(focal_px, W, H))
    x, y, z = proj[..., 0], proj[..., 1], proj[..., 2]
    inside = (z > 0.1) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    pelvis_z = np.einsum("tji,tj->ti", cam_R, motion.pelvis_w - cam_t)[:, 2]
    valid = (pelvis_z > MIN_DEPTH) & (inside.sum(axis=1) >= MIN_VISIBLE_KP)
    kp2d = np.concatenate([np.where(z[..., None] > 0.1, proj[..., :2], 0.0), inside[..., None]], axis=-1)
    return kp2d.astype(np.float32), valid


def truth_result(
    motion: ClipMotion,
    cam_R: np.ndarray,
    cam_t: np.ndarray,
    focal_px: float,
    image_size: tuple[int, int],
    source: str,
) -> Result:
    """The ground-truth Result of a clip filmed by ``cam_R (T, 3, 3), cam_t (T, 3)`` (same W, same fps).

    Contacts: 1 where a contact joint moves slower than CONTACT_SPEED m/s (as training labels them).
    """
    T = motion.num_frames
    if cam_R.shape != (T, 3, 3) or cam_t.shape != (T, 3):
        raise ValueError(
            f"camera track must be (T, 3, 3) and (T, 3) with T = {T}; got {cam_R.shape}, {cam_t.shape}"
        )
    kp2d, valid = project_truth(motion, cam_R, cam_t, focal_px, image_size)
    contact = contact_labels(motion.joints_w(), motion.fps, CONTACT_SPEED)
    return result_from_world(
        motion.local_rot,
        motion.pelvis_w,
        cam_R,
        cam_t,
        focal_px,
        image_size,
        motion.rest_joints(),
        contact,
        kp2d,
        valid,
        np.arange(T),
        motion.fps,
        source,
        body_scale=motion.body_scale,
    )


def truth_at_net_rate(truth: Result):
    """A rendered clip's truth on the network's 30 Hz frames -> (Motion, CameraTrack, Intrinsics) of
    training.simulation (60 fps clips are taken on every second frame)."""
    from ..metrics import net_rate_step
    from ..simulation import Motion
    from ..simulation.cameras import CameraTrack, Intrinsics

    k = slice(None, None, net_rate_step(float(truth.mocap_framerate)))
    rest = default_rest_joints(float(truth.body_scale), body_only=True)
    motion = Motion(truth.local_rotations()[k, :22], truth.pelvis_w[k], rest, float(truth.body_scale))
    size = np.asarray(truth.image_size).astype(int)
    intr = Intrinsics(float(truth.focal_px), int(size[0]), int(size[1]))
    return motion, CameraTrack("rendered", truth.cam_R[k], truth.cam_t[k]), intr
