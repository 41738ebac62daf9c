"""Motion metrics, defined as in GVHMR's evaluation (hmr4d/utils/eval/eval_utils.py), numpy only.

Joints are (T, J, 3) in metres; results are per-frame arrays (their mean is the reported number):
- camera space: MPJPE and PA-MPJPE (mm, joints centred on the mean of the two hips, PA = per-frame
  similarity Procrustes), Accel (acceleration error, m/s^2: GVHMR multiplies the per-frame second
  difference in metres by fps^2).
- world space: WA-MPJPE100 / W-MPJPE100 (mm; 100-frame chunks aligned by a similarity transform
  over the whole chunk / over its first two frames), RTE (%: root error after a rigid, fixed-scale
  alignment of the whole root trajectory, over the ground truth's travelled distance), Jitter
  (third difference x fps^3, in units of 10 m/s^3), Foot sliding (mm per frame of the predicted foot
  displacement where the ground-truth foot moves < 1 cm/frame). GVHMR uses four SMPL foot vertices;
  with no mesh we use the ankle and foot joints (7, 8, 10, 11).
- frames without a person (``valid`` False) are dropped, as WHAM and GVHMR do; the temporal metrics
  (Jitter, Accel, Foot sliding) take only differences whose frames are all valid, so a gap where the
  person left the picture is not counted as one huge jump.
- LocalRot (deg): mean geodesic angle between predicted and true local rotations of joints 1..21
  (not in GVHMR's set). Joint positions cannot see a thigh twisted about its own axis with the
  knee bent sideways to make up for it, but a skinned mesh and a retargeted rig can.
- camera: rotation error (deg, geodesic) and translation error (m) of the camera trajectory; both
  trajectories start at the origin with identity heading, so no alignment is applied.
"""

from __future__ import annotations

import numpy as np

from watch_blender.core.geometry import rotation_angle
from watch_blender.core.window_spec import NET_FPS

HIPS = (1, 2)
FOOT_JOINTS = (7, 8, 10, 11)
CHUNK = 100


def jpe(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean joint position error per frame: (..., J, 3) x2 -> (...)."""
    return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1).mean(-1)


def umeyama(
    Y: np.ndarray, X: np.ndarray, fixed_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) with ``s R X + t ~ Y``; X, Y (..., N, 3) -> s (...), R (..., 3, 3), t (..., 3)."""
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    mx, my = X.mean(-2), Y.mean(-2)
    x0, y0 = X - mx[..., None, :], Y - my[..., None, :]
    C = np.swapaxes(y0, -1, -2) @ x0 / X.shape[-2]
    U, D, Vt = np.linalg.svd(C)
    S = np.broadcast_to(np.eye(3), C.shape).copy()
    S[..., 2, 2] = np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)
    R = U @ S @ Vt
    if fixed_scale:
        s = np.ones(C.shape[:-2])
    else:
        var = (x0**2).sum((-1, -2)) / X.shape[-2]
        s = (D * np.diagonal(S, axis1=-2, axis2=-1)).sum(-1) / np.maximum(var, 1e-12)
    t = my - s[..., None] * np.einsum("...ij,...j->...i", R, mx)
    return s, R, t


def _apply(s: np.ndarray, R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    return s[..., None, None] * np.einsum("...ij,...nj->...ni", R, X) + t[..., None, :]


def align_by_hips(j: np.ndarray) -> np.ndarray:
    """Joints (T, J, 3) minus the mid-hip point of each frame."""
    return j - j[:, list(HIPS)].mean(1, keepdims=True)


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Hip-centred MPJPE per frame (T,), mm."""
    return jpe(align_by_hips(pred), align_by_hips(gt)) * 1000.0


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Procrustes-aligned (similarity per frame) MPJPE per frame (T,), mm."""
    p, g = align_by_hips(pred), align_by_hips(gt)
    return jpe(_apply(*umeyama(g, p), p), g) * 1000.0


def accel_error(pred: np.ndarray, gt: np.ndarray, fps: float = 30.0) -> np.ndarray:
    """Acceleration error per frame (T-2,), m/s^2, on hip-centred joints."""
    p, g = align_by_hips(pred), align_by_hips(gt)
    ap = p[:-2] - 2 * p[1:-1] + p[2:]
    ag = g[:-2] - 2 * g[1:-1] + g[2:]
    return np.linalg.norm(ap - ag, axis=-1).mean(-1) * fps**2


def w_mpjpe(pred: np.ndarray, gt: np.ndarray, chunk: int = CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """(WA-MPJPE100, W-MPJPE100) per frame (T,), mm: 100-frame chunks aligned over all / first two frames."""
    wa, w2 = [], []
    for s0 in range(0, len(pred), chunk):
        p, g = pred[s0 : s0 + chunk], gt[s0 : s0 + chunk]
        wa.append(jpe(_apply(*umeyama(g.reshape(-1, 3), p.reshape(-1, 3)), p), g))
        w2.append(jpe(_apply(*umeyama(g[:2].reshape(-1, 3), p[:2].reshape(-1, 3)), p), g))
    return np.concatenate(wa) * 1000.0, np.concatenate(w2) * 1000.0


def rte(pred_root: np.ndarray, gt_root: np.ndarray) -> np.ndarray:
    """Root translation error per frame (T,), % of the ground truth's travelled distance."""
    s, R, t = umeyama(gt_root, pred_root, fixed_scale=True)
    hat = _apply(s, R, t, pred_root)
    dist = np.linalg.norm(np.diff(gt_root, axis=0), axis=-1).sum()
    return np.linalg.norm(gt_root - hat, axis=-1) / max(dist, 1e-6) * 100.0


def jitter(joints: np.ndarray, fps: float = 30.0) -> np.ndarray:
    """Jitter per frame (T-3,), in 10 m/s^3."""
    d3 = joints[3:] - 3 * joints[2:-1] + 3 * joints[1:-2] - joints[:-3]
    return np.linalg.norm(d3 * fps**3, axis=-1).mean(-1) / 10.0


def foot_sliding(
    pred: np.ndarray, gt: np.ndarray, thr: float = 0.01, pairs: np.ndarray | None = None
) -> np.ndarray:
    """Predicted displacement (mm) of foot joints over steps where the true foot moves < thr m/frame.

    pairs (T-1,) bool: which steps t -> t+1 to count (both frames valid); all when None.
    """
    f = list(FOOT_JOINTS)
    contact = np.linalg.norm(np.diff(gt[:, f], axis=0), axis=-1) < thr
    if pairs is not None:
        contact &= np.asarray(pairs, bool)[:, None]
    disp = np.linalg.norm(np.diff(pred[:, f], axis=0), axis=-1)
    return disp[contact] * 1000.0


TRAVEL_MIN_M = 2.0  # the travel ratio is scored on clips whose pelvis travels at least this far
TRAVEL_SMOOTH_FRAMES = 8  # 30 Hz frames averaged before path lengths are taken (jitter is not travel)


def path_length(root: np.ndarray, smooth: int = TRAVEL_SMOOTH_FRAMES) -> float:
    """Horizontal (W's X and Z) path length (m) of a root track (T, 3) after a running mean of
    ``smooth`` frames."""
    xz = np.asarray(root, dtype=np.float64)[:, [0, 2]]
    if len(xz) > smooth > 1:
        k = np.ones(smooth) / smooth
        xz = np.stack([np.convolve(xz[:, i], k, mode="valid") for i in range(2)], axis=1)
    return float(np.linalg.norm(np.diff(xz, axis=0), axis=-1).sum()) if len(xz) > 1 else 0.0


def travel_ratio(pred_root: np.ndarray, gt_root: np.ndarray) -> float:
    """Predicted / true horizontal pelvis path length; nan where the truth travels under
    TRAVEL_MIN_M."""
    true = path_length(gt_root)
    return path_length(pred_root) / true if true >= TRAVEL_MIN_M else float("nan")


def contact_precision_recall(pred: np.ndarray, gt: np.ndarray, thr: float = 0.5) -> tuple[float, float]:
    """Precision and recall of contacts P(static) (T, C) > thr against true labels (T, C)."""
    p, g = np.asarray(pred) > thr, np.asarray(gt) > 0.5
    tp = float((p & g).sum())
    return tp / max(float(p.sum()), 1.0), tp / max(float(g.sum()), 1.0)


def camera_errors(
    pred_R: np.ndarray, pred_t: np.ndarray, gt_R: np.ndarray, gt_t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera rotation error (deg) and translation error (m) per frame, (T,) each."""
    rot = np.degrees(rotation_angle(np.swapaxes(gt_R, -1, -2) @ pred_R))
    return rot, np.linalg.norm(np.asarray(pred_t) - np.asarray(gt_t), axis=-1)


def local_rotation_error(pred_rot: np.ndarray, gt_rot: np.ndarray) -> np.ndarray:
    """Mean geodesic angle (deg) per frame: local rotations (T, J, 3, 3) x2 -> (T,)."""
    rel = np.swapaxes(np.asarray(gt_rot), -1, -2) @ np.asarray(pred_rot)
    return np.degrees(rotation_angle(rel)).mean(-1)


def consecutive_valid(valid: np.ndarray, n: int) -> np.ndarray:
    """(T,) bool -> (T - n + 1,) bool: True where frames t .. t+n-1 are all valid."""
    v = np.asarray(valid, dtype=bool)
    if len(v) < n:
        return np.zeros(0, bool)
    return np.lib.stride_tricks.sliding_window_view(v, n).all(-1)


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if np.size(x) else float("nan")


def sequence_metrics(
    pred_w: np.ndarray,
    gt_w: np.ndarray,
    pred_c: np.ndarray | None = None,
    gt_c: np.ndarray | None = None,
    cams: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    valid: np.ndarray | None = None,
    fps: float = 30.0,
    rots: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, float]:
    """All metrics of one sequence as means.

    pred_w, gt_w (T, J, 3) world joints; pred_c, gt_c (T, J, 3) camera-space joints;
    cams = (pred_R, pred_t, gt_R, gt_t); rots = (pred, gt) local rotations (T, 21, 3, 3) of joints
    1..21. Frames with ``valid`` False are dropped (as WHAM and GVHMR do); Jitter, Accel and Foot
    sliding count only differences over consecutive valid frames.
    """
    keep = np.ones(len(gt_w), bool) if valid is None else np.asarray(valid, bool)
    pw_all, gw_all = np.asarray(pred_w), np.asarray(gt_w)
    pw, gw = pw_all[keep], gw_all[keep]
    out: dict[str, float] = {}
    wa, w2 = w_mpjpe(pw, gw)
    out["WA-MPJPE100"] = _mean(wa)
    out["W-MPJPE100"] = _mean(w2)
    out["RTE"] = _mean(rte(pw[:, 0], gw[:, 0]))
    out["Jitter"] = (
        _mean(jitter(pw_all, fps)[consecutive_valid(keep, 4)]) if len(pw_all) > 3 else float("nan")
    )
    pairs = consecutive_valid(keep, 2)
    out["FootSliding"] = _mean(foot_sliding(pw_all, gw_all, pairs=pairs))
    out["Travel"] = travel_ratio(pw[:, 0], gw[:, 0])
    if pred_c is not None and gt_c is not None:
        pc_all, gc_all = np.asarray(pred_c), np.asarray(gt_c)
        out["PA-MPJPE"] = _mean(pa_mpjpe(pc_all[keep], gc_all[keep]))
        out["MPJPE"] = _mean(mpjpe(pc_all[keep], gc_all[keep]))
        acc = accel_error(pc_all, gc_all, fps) if len(pc_all) > 2 else np.zeros(0)
        out["Accel"] = _mean(acc[consecutive_valid(keep, 3)]) if acc.size else float("nan")
    if cams is not None:
        rot, tr = camera_errors(*(np.asarray(c)[keep] for c in cams))
        out["CamRot"] = _mean(rot)
        out["CamTrans"] = _mean(tr)
    if rots is not None:
        out["LocalRot"] = _mean(local_rotation_error(*(np.asarray(r)[keep] for r in rots)))
    return out


def net_rate_step(fps: float) -> int:
    """Every how many native frames the metrics take one: they are defined at 30 Hz (100-frame
    chunks, Jitter, Accel), so a 60 fps Result is scored on every second frame."""
    step = int(round(float(fps) / NET_FPS))
    return step if step >= 1 and abs(step * NET_FPS - float(fps)) < 1e-3 else 1
