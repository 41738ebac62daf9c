"""Camera fusion: the body's and the camera's world trajectories solved together with what the
picture says about the body's place in the camera.

Soft decoding (paper eq. 7) integrates the predicted body-frame velocity v_h, so the pelvis drifts:
on the rendered benchmark the direction of v_h is the largest part of the world error
(docs/MODEL_CARD.md, "Where the world error is"). Yet every frame with a person also observes the
pelvis in the camera, ``transl_c`` (from the box, paper eq. 5), and that observation does not
drift: across the picture it is good to a few centimetres, along the ray it is poor (the weak
camera's depth is off by the focal length guess and the body scale). Hard decoding puts the
pelvis exactly there (``cam_t + R_cam transl_c``) and pays with jitter and with the drift of
``cam_t``; this module weighs the three sources instead, as one linear least-squares problem over
the pelvis p_t and the camera centre c_t, (T, 3) each:

- pelvis steps ``p_{t+1} - p_t`` = the decoded steps (after the pelvis lock), with a standard
  deviation of ``PELVIS_STEP`` metres plus ``PELVIS_STEP_SHARE`` of the step (a fast body's v_h is
  wrong by more), tightened to ``PELVIS_STEP_PLANTED`` while a foot is planted (the pelvis lock
  made those steps kinematic);
- camera steps ``c_{t+1} - c_t`` = the decoded camera steps, ``CAMERA_STEP`` metres plus
  ``CAMERA_STEP_SHARE`` of the step, so a moving camera is free to take the correction; where the
  front end measured parallax on under ``STILL_SHARE`` of the frames within ``STILL_WINDOW`` and
  the network's camera is slower than ``STILL_SPEED``, the step is 0 to within ``CAMERA_STILL``
  (a tripod or a pan: the camera stands, and the camera-space pelvis then fixes the body's place
  in W);
- for each frame with a person: ``R_cam_t^T (p_t - c_t)`` = ``transl_c_t``, with ``LATERAL`` and
  ``DEPTH`` times the depth as the deviations across and along the ray;
- ``c_0`` held where it is (the Result's camera starts at the origin).

So the person stays on the video plate behind the camera in the Blender scene, which soft decoding
alone does not give. Chosen on the training-subject renders (docs/BENCHMARK.md, "Camera fusion").
"""

from __future__ import annotations

import numpy as np

from .foot_lock import contact_weights

PELVIS_STEP = 0.02  # m per 30 Hz frame
PELVIS_STEP_SHARE = 0.5
PELVIS_STEP_PLANTED = 0.003  # m per frame, while a foot is planted (weight 1)
CAMERA_STEP = 0.003  # m per frame
CAMERA_STEP_SHARE = 2.0
CAMERA_STILL = 0.002  # m per frame: a camera without parallax nearby, and slow by the network
STILL_WINDOW = 150  # frames each side over which the share of frames with a translation cue is taken
STILL_SHARE = 0.03  # below this share the camera has no parallax there
STILL_SPEED = 1.0 / 30.0  # m per frame: above this the network's camera counts as moving anyway
LATERAL = 0.04  # x depth: the camera-space pelvis across the ray
DEPTH = 0.3  # x depth: along the ray
_ANCHOR = 1e-4  # m: c_0
_MIN_DEPTH = 0.5  # m


def window_share(x: np.ndarray, half: int) -> np.ndarray:
    """Share (T,) of True in x (T,) bool over the frames within ``half`` of each frame."""
    c = np.concatenate([[0.0], np.cumsum(np.asarray(x, dtype=np.float64))])
    i = np.arange(len(x))
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


def solve_block_tridiagonal(D: np.ndarray, B: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x (T, n) with H x = g for the symmetric positive definite block-tridiagonal H of diagonal
    blocks D (T, n, n) and blocks B (T-1, n, n) at (t, t+1) (so B^T at (t+1, t)).

    Block cyclic reduction: every other unknown is eliminated at once, the half-size system
    solved the same way, the eliminated ones recovered; O(T) work in O(log T) batched numpy
    calls. (numpy has no banded solver and the add-on ships without scipy; a frame-by-frame
    elimination makes 2T calls of a small solve, which multi-threaded BLAS runs 20x slower on a
    busy machine; the blocks are inverted by :func:`spd_inverse` for the same reason.)"""
    D = np.asarray(D, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    L = np.zeros_like(D)  # block (t, t-1)
    U = np.zeros_like(D)  # block (t, t+1)
    if len(D) > 1:
        L[1:] = np.swapaxes(B, 1, 2)
        U[:-1] = B
    return _cyclic_reduction(D, L, U, g)


def spd_inverse(A: np.ndarray) -> np.ndarray:
    """Inverses (N, n, n) of symmetric positive definite matrices A (N, n, n): Gauss-Jordan
    elimination vectorised over N (no pivoting is needed for SPD). LAPACK's batched inverse calls
    the library once per matrix, and multi-threaded BLAS makes each such call of a small matrix
    cost ~0.3 ms on a busy machine."""
    N, n, _ = A.shape
    M = np.concatenate([np.asarray(A, dtype=np.float64), np.broadcast_to(np.eye(n), (N, n, n))], axis=2)
    for k in range(n):
        M[:, k] /= M[:, k, k][:, None]
        f = M[:, :, k].copy()
        f[:, k] = 0.0
        M -= f[:, :, None] * M[:, None, k, :]
    return M[:, :, n:]


def _cyclic_reduction(D: np.ndarray, L: np.ndarray, U: np.ndarray, g: np.ndarray) -> np.ndarray:
    T, n = g.shape
    if T <= 4:  # small enough to solve as one dense system
        H = np.zeros((T * n, T * n))
        for t in range(T):
            H[t * n : (t + 1) * n, t * n : (t + 1) * n] = D[t]
            if t > 0:
                H[t * n : (t + 1) * n, (t - 1) * n : t * n] = L[t]
            if t + 1 < T:
                H[t * n : (t + 1) * n, (t + 1) * n : (t + 2) * n] = U[t]
        return np.linalg.solve(H, g.reshape(-1)).reshape(T, n)
    odd = np.arange(1, T, 2)
    even = np.arange(0, T, 2)
    inv = spd_inverse(D[odd])  # (No, n, n)
    iL, iU = inv @ L[odd], inv @ U[odd]
    ig = np.einsum("kij,kj->ki", inv, g[odd])
    D2, g2 = D[even].copy(), g[even].copy()
    L2, U2 = np.zeros_like(D2), np.zeros_like(D2)
    left = even >= 1  # the odd unknown before an even one: index (i - 1) // 2 among the odd
    kl = (even[left] - 1) // 2
    Le = L[even[left]]
    D2[left] -= Le @ iU[kl]
    L2[left] = -Le @ iL[kl]
    g2[left] -= np.einsum("kij,kj->ki", Le, ig[kl])
    right = even + 1 < T  # the odd unknown after: index i // 2
    kr = even[right] // 2
    Ue = U[even[right]]
    D2[right] -= Ue @ iL[kr]
    U2[right] = -Ue @ iU[kr]
    g2[right] -= np.einsum("kij,kj->ki", Ue, ig[kr])
    x = np.empty_like(g)
    x[even] = _cyclic_reduction(D2, L2, U2, g2)
    rhs = g[odd] - np.einsum("kij,kj->ki", L[odd], x[odd - 1])
    has_next = odd + 1 < T
    rhs[has_next] -= np.einsum("kij,kj->ki", U[odd[has_next]], x[odd[has_next] + 1])
    x[odd] = np.einsum("kij,kj->ki", inv, rhs)
    return x


def camera_still(cam_t: np.ndarray, cue: np.ndarray | None) -> np.ndarray:
    """(T-1,) bool: steps over which the camera is held: the front end measured parallax on under
    ``STILL_SHARE`` of the frames within ``STILL_WINDOW`` and the network's camera (cam_t (T, 3))
    is slower than ``STILL_SPEED``; none without a cue (T, 4)."""
    if cue is None:
        return np.zeros(max(len(cam_t) - 1, 0), bool)
    no_parallax = window_share(np.asarray(cue)[:, 3] > 0.5, STILL_WINDOW) < STILL_SHARE
    speed = np.linalg.norm(np.diff(cam_t, axis=0), axis=-1)
    return no_parallax[:-1] & no_parallax[1:] & (speed < STILL_SPEED)


def picture_weights(
    transl_c: np.ndarray, seen: np.ndarray, depth: float = DEPTH
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows that hold the body where the picture puts it: (frames t (N,) with the person,
    the camera-space pelvis there (N, 3), the inverse standard deviations (N, 3) of its rows,
    ``LATERAL`` x depth across the ray and ``depth`` x depth along it)."""
    t = np.flatnonzero(np.asarray(seen, bool))
    tc = np.asarray(transl_c, dtype=np.float64)[t]
    z = np.maximum(tc[:, 2], _MIN_DEPTH)
    return t, tc, 1.0 / (z[:, None] * np.array([LATERAL, LATERAL, depth]))


def fuse_trajectories(
    pelvis_w: np.ndarray,
    cam_t: np.ndarray,
    R_cam: np.ndarray,
    transl_c: np.ndarray,
    valid: np.ndarray | None = None,
    contact: np.ndarray | None = None,
    cue: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(pelvis_w (T, 3), cam_t (T, 3)) solved together with the camera-space pelvis (module doc).

    R_cam (T, 3, 3) camera-to-world, transl_c (T, 3) the pelvis in C, valid (T,) frames with a
    person (None: all), contact (T, 6) P(static) (None: no foot counted as planted), cue (T, 4)
    the translation cue fed to the network (unit direction in C, validity) where a frame without
    it means no parallax (None: the translation was not measured, no camera is held). Fewer than
    two frames with a person: the input is returned unchanged.
    """
    p = np.asarray(pelvis_w, dtype=np.float64)
    c = np.asarray(cam_t, dtype=np.float64)
    T = len(p)
    seen = np.ones(T, bool) if valid is None else np.asarray(valid, bool).reshape(T)
    if T < 2 or seen.sum() < 2:
        return p.copy(), c.copy()
    dp, dc = np.diff(p, axis=0), np.diff(c, axis=0)
    sig_p = PELVIS_STEP + PELVIS_STEP_SHARE * np.linalg.norm(dp, axis=-1)
    if contact is not None:
        planted = contact_weights(np.minimum(contact[:-1], contact[1:])).max(-1)
        sig_p = sig_p * (1.0 - planted) + PELVIS_STEP_PLANTED * planted
    speed_c = np.linalg.norm(dc, axis=-1)
    sig_c = CAMERA_STEP + CAMERA_STEP_SHARE * speed_c
    if cue is not None:
        # (almost) no parallax for seconds and slow by the network: the camera is taken to stand (its
        # predicted drift there is 0.05-0.25 m/s on the static renders, which would pull the pelvis)
        still = camera_still(c, cue)
        dc = np.where(still[:, None], 0.0, dc)
        sig_c = np.where(still, CAMERA_STILL, sig_c)
    # normal equations of the rows above, block tridiagonal in time over x_t = (p_t, c_t)
    D = np.zeros((T, 6, 6))
    B = np.zeros((T - 1, 6, 6))
    g = np.zeros((T, 6))
    eye = np.eye(3)
    for part, steps, sigma in ((slice(0, 3), dp, sig_p), (slice(3, 6), dc, sig_c)):
        wt = 1.0 / sigma**2  # (T-1,)
        D[:-1, part, part] += wt[:, None, None] * eye
        D[1:, part, part] += wt[:, None, None] * eye
        B[:, part, part] = -wt[:, None, None] * eye
        g[:-1, part] -= wt[:, None] * steps
        g[1:, part] += wt[:, None] * steps
    D[0, 3:, 3:] += eye / _ANCHOR**2
    g[0, 3:] += c[0] / _ANCHOR**2
    # camera-space rows M_t (p_t - c_t) = W_t transl_c_t, M_t = W_t R_cam_t^T, W_t per axis
    t, tc, w = picture_weights(transl_c, seen)
    M = w[:, :, None] * np.swapaxes(np.asarray(R_cam, dtype=np.float64)[t], 1, 2)
    MtM = np.swapaxes(M, 1, 2) @ M
    Mty = np.einsum("nai,na->ni", M, w * tc)
    D[t, :3, :3] += MtM
    D[t, 3:, 3:] += MtM
    D[t, :3, 3:] -= MtM
    D[t, 3:, :3] -= MtM
    g[t, :3] += Mty
    g[t, 3:] -= Mty
    x = solve_block_tridiagonal(D, B, g)
    return x[:, :3], x[:, 3:]
