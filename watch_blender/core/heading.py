"""The paper's analytical heading decomposition and trajectory integration (sec. 3.2-3.3, supp. A).

Frame W: Y down along gravity, Z forward, X right. Heading (yaw) is rotation about W's Y axis.
All functions work for the camera (``R_cam``, camera-to-world) and the body (``R_hw``) alike.

Sequences are time-major: ``(T, ..., 3, 3)``. A per-frame "rate" array ``d[t]`` relates frame t to
frame t+1; its last entry carries no information (it repeats the previous rate, or identity for
T == 1), so every per-frame array keeps length T as the network's inputs and outputs do.
"""

from __future__ import annotations

import numpy as np

from .geometry import project_to_so3, rot_y

DEGENERATE_EPS = 1e-6
_E_X = np.array([1.0, 0.0, 0.0])
_E_Y = np.array([0.0, 1.0, 0.0])


def heading_of(R: np.ndarray) -> np.ndarray:
    """R_yaw of each rotation (..., 3, 3) -> (..., 3, 3), paper A.2.

    ``R_yaw = [r, e_y, f_safe]`` with ``f_safe`` the normalised projection of ``R e_z`` on the
    XZ plane (``e_x`` when its norm <= 1e-6, i.e. looking straight up or down) and
    ``r = e_y x f_safe``.
    """
    R = np.asarray(R, dtype=np.float64)
    f = R[..., :, 2].copy()
    f[..., 1] = 0.0
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    f_safe = np.where(n > DEGENERATE_EPS, f / np.maximum(n, DEGENERATE_EPS), _E_X)
    r = np.cross(_E_Y, f_safe)
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    e_y = np.broadcast_to(_E_Y, f_safe.shape)
    return np.stack([r, e_y, f_safe], axis=-1)


def decompose_heading(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split R (..., 3, 3) into ``(R_yaw, R_rp)`` with ``R = R_yaw @ R_rp`` (eq. 1)."""
    R = np.asarray(R, dtype=np.float64)
    R_yaw = heading_of(R)
    return R_yaw, np.swapaxes(R_yaw, -1, -2) @ R


def strip_yaw(R: np.ndarray) -> np.ndarray:
    """The roll-pitch part R_rp of R (..., 3, 3): what the network's ``cam_rp`` head decodes to."""
    return decompose_heading(R)[1]


def yaw_angle(R: np.ndarray) -> np.ndarray:
    """Signed angle about +Y of a (near-)pure yaw rotation (..., 3, 3) -> (...,) radians."""
    R = np.asarray(R, dtype=np.float64)
    return np.arctan2(R[..., 0, 2] - R[..., 2, 0], R[..., 0, 0] + R[..., 2, 2])


def project_to_yaw(M: np.ndarray) -> np.ndarray:
    """Nearest rotation about Y (Frobenius) to each matrix (..., 3, 3).

    Maximises ``trace(R_y(a)^T M)`` = ``cos a (M00 + M22) + sin a (M02 - M20) + M11``.
    """
    return yaw_matrix(yaw_angle(M))


def yaw_matrix(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about W's +Y by ``angle`` radians: (...,) -> (..., 3, 3)."""
    return rot_y(angle)


def _pad_last(d: np.ndarray, T: int, shape: tuple[int, ...]) -> np.ndarray:
    if T == 1:
        return np.broadcast_to(np.eye(3), shape).copy()
    return np.concatenate([d, d[-1:]], axis=0)


def body_angular_velocity(R: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity ``dR_t = R_t^T R_{t+1}`` (paper A.1).

    R (T, ..., 3, 3) -> (T, ..., 3, 3); the last frame repeats the previous one.
    This is what a gyro or visual odometry measures.
    """
    R = np.asarray(R, dtype=np.float64)
    d = np.swapaxes(R[:-1], -1, -2) @ R[1:]
    return _pad_last(d, R.shape[0], R.shape)


def integrate_angular_velocity(dR: np.ndarray, R0: np.ndarray | None = None) -> np.ndarray:
    """Inverse of :func:`body_angular_velocity`: ``R_{t+1} = R_t dR_t``.

    dR (T, ..., 3, 3), R0 (..., 3, 3) or identity -> R (T, ..., 3, 3).
    """
    dR = np.asarray(dR, dtype=np.float64)
    out = np.empty_like(dR)
    out[0] = np.eye(3) if R0 is None else R0
    for t in range(1, dR.shape[0]):
        out[t] = out[t - 1] @ dR[t - 1]
    return out


def heading_rates(R_rp: np.ndarray, dR: np.ndarray, project: bool = True) -> np.ndarray:
    """Heading rate ``dR_yaw_t = R_rp_t dR_t R_rp_{t+1}^T`` (eq. 2).

    R_rp (T, ..., 3, 3) roll-pitch per frame, dR (T, ..., 3, 3) body-frame angular velocity
    -> (T, ..., 3, 3); the last frame repeats the previous one. With true roll-pitch the product
    is already a pure yaw; when ``R_rp`` is a prediction, ``project`` snaps it to the nearest
    rotation about Y so that integration never leaks roll or pitch into the heading.
    """
    R_rp = np.asarray(R_rp, dtype=np.float64)
    dR = np.asarray(dR, dtype=np.float64)
    d = R_rp[:-1] @ dR[:-1] @ np.swapaxes(R_rp[1:], -1, -2)
    if project:
        d = project_to_yaw(d)
    return _pad_last(d, R_rp.shape[0], R_rp.shape)


def integrate_heading(dR_yaw: np.ndarray, R_yaw0: np.ndarray | None = None) -> np.ndarray:
    """Yaw integration ``R_yaw_t = R_yaw_0 prod_{i<t} dR_yaw_i`` (eq. 3).

    dR_yaw (T, ..., 3, 3) -> (T, ..., 3, 3). ``R_yaw0`` defaults to identity (paper A.4).
    Integrates the yaw *angle* (a cumulative sum) so that products of 100k rates stay exactly
    orthonormal; the rates are projected to pure yaw first.
    """
    a = yaw_angle(project_to_yaw(dR_yaw))
    a0 = 0.0 if R_yaw0 is None else yaw_angle(R_yaw0)
    cum = np.concatenate([np.zeros_like(a[:1]), np.cumsum(a[:-1], axis=0)], axis=0) + a0
    return yaw_matrix(cum)


def camera_orientation(cam_rp: np.ndarray, cam_angvel: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations from roll-pitch and body-frame angular velocity (eq. 1-3).

    cam_rp (T, 3, 3), cam_angvel (T, 3, 3) -> R_cam (T, 3, 3) with the frame-0 heading = identity.
    """
    R_rp = strip_yaw(project_to_so3(cam_rp))
    R_yaw = integrate_heading(heading_rates(R_rp, cam_angvel, project=True))
    return R_yaw @ R_rp


def world_orientation(R_yaw: np.ndarray, R_rp: np.ndarray, R_hc: np.ndarray) -> np.ndarray:
    """Body orientation in W, ``R_hw = R_yaw R_rp R_hc`` (eq. 4). All (..., 3, 3)."""
    return np.asarray(R_yaw) @ np.asarray(R_rp) @ np.asarray(R_hc)


def local_velocity(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Local velocity ``v_t = R_t^T (p_{t+1} - p_t)`` in metres per frame.

    p (T, ..., 3) positions in W, R (T, ..., 3, 3) full orientations -> v (T, ..., 3);
    the last frame repeats the previous one (zero for T == 1).
    """
    p = np.asarray(p, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    if p.shape[0] == 1:
        return np.zeros_like(p)
    dp = p[1:] - p[:-1]
    v = np.einsum("...ji,...j->...i", R[:-1], dp)
    return np.concatenate([v, v[-1:]], axis=0)


def integrate_velocity(v: np.ndarray, R: np.ndarray, p0: np.ndarray | None = None) -> np.ndarray:
    """Trajectory integration ``p_{t+1} = p_t + R_t v_t`` (eq. 7).

    v (T, ..., 3), R (T, ..., 3, 3), p0 (..., 3) or the origin -> p (T, ..., 3).
    """
    v = np.asarray(v, dtype=np.float64)
    step = np.einsum("...ij,...j->...i", np.asarray(R, dtype=np.float64), v)
    start = np.zeros_like(v[0]) if p0 is None else np.asarray(p0, dtype=np.float64)
    cum = np.cumsum(step[:-1], axis=0)
    return np.concatenate([start[None], start[None] + cum], axis=0)
