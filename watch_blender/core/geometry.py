"""Rotation representations, vectorised over leading axes.

Conventions (DESIGN.md): matrices are ``(..., 3, 3)``; quaternions are **w-first** ``(..., 4)``;
axis-angle is ``(..., 3)`` (SMPL's); the 6D representation is the first two columns of R stacked
as ``[R[..., :, 0], R[..., :, 1]]`` and decoded with Gram-Schmidt.

Closed forms in numpy (no scipy at run time: the Blender extension ships only numpy, opencv and
onnxruntime); tests hold them equal to scipy.spatial.transform. Arbitrary leading shapes,
w-first quaternions, hemisphere continuity, the 6D form and vectorised slerp resampling.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def axis_angle_to_matrix(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3, 3) through the unit quaternion (exact also near angle 0)."""
    aa = np.asarray(aa, dtype=np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a with its series near 0
    k = np.where(angle > 1e-6, np.sin(half) / np.maximum(angle, 1e-300), 0.5 - angle**2 / 48.0)
    return quat_to_matrix(np.concatenate([np.cos(half), aa * k], axis=-1))


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) axis-angle with angle in [0, pi], through the quaternion."""
    q = matrix_to_quat(R)
    w, v = q[..., :1], q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, w)
    # angle / sin(angle / 2) tends to 2 / w as the rotation vanishes
    k = np.where(n > 1e-8, angle / np.maximum(n, 1e-300), 2.0 / np.maximum(w, 1e-300))
    return v * k


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) w-first quaternion (any norm > 0) -> (..., 3, 3).

    Closed form rather than scipy: the simulation and scene building call it on millions of
    rotations, where scipy's per-call validation costs more than the arithmetic.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (yy + zz)
    out[..., 0, 1] = 2 * (xy - wz)
    out[..., 0, 2] = 2 * (xz + wy)
    out[..., 1, 0] = 2 * (xy + wz)
    out[..., 1, 1] = 1 - 2 * (xx + zz)
    out[..., 1, 2] = 2 * (yz - wx)
    out[..., 2, 0] = 2 * (xz - wy)
    out[..., 2, 1] = 2 * (yz + wx)
    out[..., 2, 2] = 1 - 2 * (xx + yy)
    return out


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4) unit w-first quaternions with w >= 0.

    Shepperd's method on the largest of w, x, y, z: exact for rotation matrices and much faster
    than an SVD-based projection (a 10,000-frame import converts 550,000 bone matrices).
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    diag = np.stack([m00 + m11 + m22, m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22], axis=-1)
    k = np.argmax(diag, axis=-1)
    s = np.sqrt(np.maximum(1.0 + np.take_along_axis(diag, k[..., None], -1)[..., 0], 1e-300)) * 2.0  # 4|q_k|
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    a01, a02, a12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    q = np.stack(
        [
            np.choose(k, [s / 4, d21 / s, d02 / s, d10 / s]),
            np.choose(k, [d21 / s, s / 4, a01 / s, a02 / s]),
            np.choose(k, [d02 / s, a01 / s, s / 4, a12 / s]),
            np.choose(k, [d10 / s, a02 / s, a12 / s, s / 4]),
        ],
        axis=-1,
    )
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions lie in one hemisphere.

    q and -q are the same rotation; F-curves and slerp need the sign that keeps
    ``dot(q_t, q_{t+1}) >= 0`` or the interpolation spins the long way round.
    (..., 4) -> same shape.
    """
    q = np.moveaxis(np.array(q, dtype=np.float64), axis, 0)
    if q.shape[0] > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def matrix_to_6d(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): first column then second column."""
    R = np.asarray(R, dtype=np.float64)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def sixd_to_matrix(x: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt; columns a, b, a x b.

    A degenerate input (zero or parallel columns) falls back to a valid rotation instead of NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    a, b = x[..., :3], x[..., 3:]
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    e1 = np.where(na > _EPS, a / np.maximum(na, _EPS), np.array([1.0, 0.0, 0.0]))
    b = b - np.sum(e1 * b, axis=-1, keepdims=True) * e1
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    # any unit vector orthogonal to e1 will do when b collapses
    alt = np.cross(e1, np.where(np.abs(e1[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    alt /= np.linalg.norm(alt, axis=-1, keepdims=True)
    e2 = np.where(nb > _EPS, b / np.maximum(nb, _EPS), alt)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to each (..., 3, 3) matrix, via SVD."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def rot_x(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about X by ``angle`` radians: (...,) -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about Y by ``angle`` radians: (...,) -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about Z by ``angle`` radians: (...,) -> (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def turns_to_dot(u: np.ndarray, v: np.ndarray, axis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Both angles phi (..., 2) that turn v about the unit ``axis`` so that u . R_axis(phi) v = target.

    u, v, axis (..., 3) and target (...) broadcast together. With Rodrigues' formula the dot
    product is u.v_par + cos(phi) u.v_perp + sin(phi) u.(axis x v); a target it cannot reach is
    clamped to the nearest one it can (the two roots then coincide).
    """
    u, v, axis = (np.asarray(x, dtype=np.float64) for x in (u, v, axis))
    v_par = np.sum(v * axis, -1, keepdims=True) * axis
    a = np.sum(u * (v - v_par), -1)
    b = np.sum(u * np.cross(axis, v), -1)
    k = np.asarray(target, dtype=np.float64) - np.sum(u * v_par, -1)
    alpha = np.arctan2(b, a)
    delta = np.arccos(np.clip(k / np.maximum(np.hypot(a, b), _EPS), -1.0, 1.0))
    return np.stack([alpha + delta, alpha - delta], -1)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle in radians of each rotation (..., 3, 3) -> (...,), robust near 0 and pi."""
    R = np.asarray(R, dtype=np.float64)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    sin = np.linalg.norm(skew, axis=-1) / 2.0
    return np.arctan2(sin, cos)


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniformly distributed rotations (n, 3, 3), reproducible from ``rng``: normalised
    Gaussian quaternions, drawn as scipy's ``Rotation.random(n, random_state=rng)`` draws them (the
    same rotations to 1e-15 and the same draws from ``rng``), without scipy, which core never imports."""
    q = rng.normal(size=(n, 4))  # x, y, z, w as scipy orders them
    return quat_to_matrix(q[:, [3, 0, 1, 2]])


def slerp_quat(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spherical interpolation between w-first unit quaternions (..., 4) at weights w (...)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-8
    s0 = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / np.where(small, 1.0, sin))
    s1 = np.where(small, w, np.sin(w * theta) / np.where(small, 1.0, sin))
    q = s0 * q0 + s1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _segment(t_src: np.ndarray, t_dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t_src = np.asarray(t_src, dtype=np.float64)
    t_dst = np.clip(np.asarray(t_dst, dtype=np.float64), t_src[0], t_src[-1])
    if len(t_src) == 1:
        return np.zeros(len(t_dst), dtype=np.int64), np.zeros(len(t_dst))
    i = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 2)
    w = (t_dst - t_src[i]) / (t_src[i + 1] - t_src[i])
    return i, w


def resample_linear(x: np.ndarray, t_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear resampling along axis 0: x (T, ...) at sorted times t_src (T,) -> (len(t_dst), ...).

    Times outside the source range hold the end values.
    """
    x = np.asarray(x, dtype=np.float64)
    i, w = _segment(t_src, t_dst)
    if len(x) == 1:
        return np.repeat(x, len(i), axis=0)
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i] + w * x[i + 1]


def resample_rotations(R: np.ndarray, t_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Slerp resampling along axis 0: R (T, ..., 3, 3) -> (len(t_dst), ..., 3, 3)."""
    q = quat_continuous(matrix_to_quat(R), axis=0)
    i, w = _segment(t_src, t_dst)
    if len(q) == 1:
        return np.repeat(np.asarray(R, dtype=np.float64), len(i), axis=0)
    w = np.broadcast_to(w.reshape((-1,) + (1,) * (q.ndim - 2)), (len(i),) + q.shape[1:-1])
    return quat_to_matrix(slerp_quat(q[i], q[i + 1], w))


def best_rotation(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Kabsch: the rotations M (..., 3, 3) minimising sum_n w_n ||b_n - M a_n||^2 for point sets
    a, b (..., N, 3) with optional weights w (..., N); a proper rotation (det +1) always."""
    bw = b if w is None else b * np.asarray(w)[..., None]
    H = np.swapaxes(bw, -1, -2) @ a
    U, _, Vt = np.linalg.svd(H)
    D = np.ones(H.shape[:-1])
    D[..., 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt
