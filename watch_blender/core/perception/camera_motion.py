"""Camera motion from the video: per-frame relative rotation and translation direction.

Sparse KLT tracks on the background (the person's box masked out) between consecutive frames,
tracked on a copy downscaled to ~480 px wide. Each frame pair is explained by two models, fitted
with RANSAC on bearing vectors:

- rotation only (the homography ``K R K^-1`` of a camera that does not translate, or whose
  translation is negligible against the scene depth): 2-point RANSAC + Kabsch on bearings;
- the essential matrix (OpenCV USAC_ACCURATE), decomposed with a cheirality vote, giving R and
  the direction of translation.

The rotation model is kept while its median residual is at the noise level (``_PARALLAX_PX``) or
not clearly worse than the essential model's (``_GENERAL_GAIN``); otherwise translation parallax
is measurable, the essential model is used and only then is ``trans_valid`` set. When the focal
length is known (the user's, or measured by :class:`PairSolver` from the rotating pairs), the
essential model's rotation is taken from a lower bar (``_ROTATION_PARALLAX_PX``,
``_ROTATION_GAIN``): a slightly translating camera otherwise drifts. Confidence is the chosen
model's inlier count. A clip whose background barely moves in 95 % of the frame pairs
(median flow < ``_STATIC_FLOW_PX``) is reported static with identity rotations.

Conventions (DESIGN.md): ``dR_t = R_t^T R_{t+1}`` with R camera-to-world, so for bearings
``x_C(t) = dR_t x_C(t+1)`` under pure rotation; ``trans_dir[t]`` is the unit direction of
``c_{t+1} - c_t`` in C of frame t. The last frame repeats the previous one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import InputFormatError
from ..frames import intrinsics_matrix
from ..geometry import best_rotation
from ..progress import CancelToken, ProgressFn, no_progress
from .focal_estimate import FOCAL_FACTORS, MIN_FLOW_PX, best_focal, focal_sweep

TRACK_WIDTH = 480  # px; tracking resolution (speed), results are mapped back to full pixels
_MAX_CORNERS = 300
_FB_MAX_ERR = 0.5  # px at tracking scale; forward-backward consistency
_INLIER_PX = 0.75  # px at tracking scale; RANSAC thresholds
_PARALLAX_PX = 0.15  # px at tracking scale; rotation-only residual above which translation may show
_GENERAL_GAIN = 3.0  # ... and the essential model's residual must be this many times smaller
# With the focal length known (the user's, or measured), the essential matrix's rotation is taken
# from a lower bar: a camera that translates a little is fitted by the rotation-only model with its
# translation turned into rotation (0.19-0.25 deg per frame on rendered orbiting and handheld
# clips, 8-18 deg of drift); the essential model's rotation needs the right K. Its translation
# direction is still only trusted above the two bars above.
_ROTATION_PARALLAX_PX = 0.05
_ROTATION_GAIN = 1.5
CALIBRATION_PAIRS = 300  # pairs whose tracks are kept until the focal length is measured (~3 MB)
_MIN_TRACKS = 12
# the essential model from fewer background matches is noise: on a white studio wall (a dozen
# tracks on its shading) it turned a tripod 0.05-1.9 deg a frame and "saw" translation on 23 % of
# the pairs; the rotation-only model (3 parameters) still fits such pairs
_MIN_ESSENTIAL_TRACKS = 40
_STATIC_FLOW_PX = 0.15  # px at tracking scale; median background flow of a tripod shot
_STATIC_FRACTION = 0.95


@dataclass
class CameraMotion:
    """Per-frame camera motion for T frames (see the module docstring for conventions).

    dR (T, 3, 3); trans_dir (T, 3) unit or zero; trans_valid (T,) bool; confidence (T,) the
    inlier count of the fitted model (0 where nothing was measured); source: 'estimate',
    'static', 'gyro_csv', 'camera_track'.
    """

    dR: np.ndarray
    trans_dir: np.ndarray
    trans_valid: np.ndarray
    confidence: np.ndarray
    is_static: bool
    focal_px: float
    source: str
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.dR)

    def check(self, T: int | None = None) -> CameraMotion:
        """Raise InputFormatError if shapes disagree (with each other or with T frames)."""
        n = len(self.dR)
        if T is not None and n != T:
            raise InputFormatError(
                f"Camera motion covers {n} frames but the video range has {T}. "
                "Give camera data for exactly the imported frames."
            )
        shapes = {"dR": (n, 3, 3), "trans_dir": (n, 3), "trans_valid": (n,), "confidence": (n,)}
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise InputFormatError(f"CameraMotion.{name} has shape {got}, expected {shape}.")
        return self


def static_motion(T: int, focal_px: float, source: str = "static") -> CameraMotion:
    """A camera that does not move."""
    return CameraMotion(
        dR=np.tile(np.eye(3), (T, 1, 1)),
        trans_dir=np.zeros((T, 3)),
        trans_valid=np.zeros(T, bool),
        confidence=np.zeros(T),
        is_static=True,
        focal_px=float(focal_px),
        source=source,
    )


@dataclass
class PairTracks:
    """Matched points between frame t and t+1, full-resolution pixels: p0 (N, 2), p1 (N, 2)."""

    p0: np.ndarray
    p1: np.ndarray


class FeatureTracker:
    """Streams frames and matches background points between each frame and the one before.

    ``push(frame_bgr, mask_box=None)`` once per frame in order returns the PairTracks of that
    frame and the previous one (None for the first frame); nothing is kept, so memory does not
    grow with the video. ``mask_box`` (cx, cy, s) in full pixels, if known at push time, keeps
    new corners off the person (they are filtered again exactly in :func:`solve_pair`).
    """

    def __init__(self, width: int, height: int, track_width: int = TRACK_WIDTH):
        self.scale = min(1.0, track_width / float(width))
        self.size = (max(1, round(width * self.scale)), max(1, round(height * self.scale)))
        self._prev: np.ndarray | None = None
        self._prev_box: np.ndarray | None = None
        self._lk = dict(
            winSize=(15, 15), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        )

    def _gray(self, frame: np.ndarray) -> np.ndarray:
        g = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if self.scale < 1.0:
            g = cv2.resize(g, self.size, interpolation=cv2.INTER_AREA)
        return g

    def push(self, frame: np.ndarray, mask_box: np.ndarray | None = None) -> PairTracks | None:
        gray = self._gray(frame)
        pair = None if self._prev is None else self._track(self._prev, gray, self._prev_box)
        self._prev = gray
        self._prev_box = mask_box
        return pair

    def _track(self, g0: np.ndarray, g1: np.ndarray, box: np.ndarray | None) -> PairTracks:
        mask = None
        if box is not None and box[2] > 0:
            mask = np.full(g0.shape, 255, np.uint8)
            cx, cy, s = np.asarray(box, float) * self.scale
            h = 0.55 * s
            cv2.rectangle(mask, (int(cx - h), int(cy - h)), (int(cx + h), int(cy + h)), 0, -1)
        p0 = cv2.goodFeaturesToTrack(g0, _MAX_CORNERS, 0.005, 7, mask=mask, blockSize=5)
        empty = PairTracks(np.zeros((0, 2)), np.zeros((0, 2)))
        if p0 is None or len(p0) < _MIN_TRACKS:
            return empty
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, **self._lk)
        pb, st2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, **self._lk)
        fb = np.linalg.norm((pb - p0).reshape(-1, 2), axis=1)
        ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < _FB_MAX_ERR)
        return PairTracks(p0.reshape(-1, 2)[ok] / self.scale, p1.reshape(-1, 2)[ok] / self.scale)


def _bearings(p: np.ndarray, K: np.ndarray) -> np.ndarray:
    x = np.column_stack([(p[:, 0] - K[0, 2]) / K[0, 0], (p[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(p))])
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def fit_rotation(
    x0: np.ndarray, x1: np.ndarray, thresh_rad: float, rng: np.random.Generator, iters: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-only RANSAC: bearings x0, x1 (N, 3) with x1 ~ M x0 -> (M (3, 3), inlier mask (N,))."""
    n = len(x0)
    idx = rng.integers(0, n, size=(iters, 2))
    idx = idx[idx[:, 0] != idx[:, 1]]
    Ms = best_rotation(x0[idx], x1[idx])
    res = np.linalg.norm(x1[None] - x0[None] @ Ms.transpose(0, 2, 1), axis=-1)
    inl = res < thresh_rad
    best = inl[np.argmax(inl.sum(1))]
    for _ in range(2):  # refit on inliers, re-select
        M = best_rotation(x0[best], x1[best])
        best = np.linalg.norm(x1 - x0 @ M.T, axis=1) < thresh_rad
    return best_rotation(x0[best], x1[best]), best


def _outside_box(p: np.ndarray, box: np.ndarray | None, margin: float = 1.1) -> np.ndarray:
    if box is None or box[2] <= 0:
        return np.ones(len(p), bool)
    h = 0.5 * margin * box[2]
    return (np.abs(p[:, 0] - box[0]) > h) | (np.abs(p[:, 1] - box[1]) > h)


@dataclass
class PairMotion:
    dR: np.ndarray
    trans_dir: np.ndarray
    trans_valid: bool
    inliers: int
    flow_px: float  # median background flow at tracking scale (static detection)
    # (F,) float32 rotation-only residual for each candidate focal length (focal_estimate.FOCAL_FACTORS),
    # where the pair was swept: a rotation-only pair that moved enough to measure f
    focal_cost: np.ndarray | None = None


def _sampson(E: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Sampson distances (N,) of bearings x0, x1 (N, 3) to ``x1^T E x0 = 0``, in normalised units."""
    a, b = x0 / x0[:, 2:], x1 / x1[:, 2:]
    Ea, Etb = a @ E.T, b @ E
    num = np.sum(b * Ea, axis=1)
    return np.abs(num) / np.sqrt(Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2 + 1e-30)


def _decompose(E: np.ndarray, x0: np.ndarray, x1: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with x1 ~ R x0 + t from E. Of the two rotations the one nearer the rotation-only fit M
    wins (frames of a video are close); the sign of t is the one that puts most points in front of
    both cameras. (OpenCV's recoverPose counts only points nearer than 50 baselines, which with a
    few-centimetre baseline leaves almost none and picks at random.)"""
    R1, R2, t = cv2.decomposeEssentialMat(E)
    R = R1 if np.linalg.norm(R1 - M) <= np.linalg.norm(R2 - M) else R2
    t = t.ravel()
    a, b = x0 @ R.T, -x1
    aa, bb, ab = np.sum(a * a, 1), np.sum(b * b, 1), np.sum(a * b, 1)
    det = aa * bb - ab * ab + 1e-18
    best_t, best_n = t, -1
    for ts in (t, -t):
        # depths l0, l1 of each point solving l0 R x0 - l1 x1 = -t in least squares
        ra, rb = -(a @ ts), -(b @ ts)
        l0, l1 = (bb * ra - ab * rb) / det, (aa * rb - ab * ra) / det
        n = int(np.sum((l0 > 0) & (l1 > 0)))
        if n > best_n:
            best_t, best_n = ts, n
    return R, best_t


def solve_pair(
    tracks: PairTracks,
    K: np.ndarray,
    scale: float,
    box0=None,
    box1=None,
    rng: np.random.Generator | None = None,
    focal_known: bool = False,
    sweep: bool = False,
) -> PairMotion | None:
    """Camera motion between two frames from their matches, or None if too few background tracks.

    The rotation-only model is kept while its median residual is at the noise level; when
    translation parallax shows (residual above ``_PARALLAX_PX`` and ``_GENERAL_GAIN`` times the
    essential model's), the essential matrix gives rotation and translation direction.
    """
    rng = rng or np.random.default_rng(0)
    keep = _outside_box(tracks.p0, box0) & _outside_box(tracks.p1, box1)
    p0, p1 = tracks.p0[keep], tracks.p1[keep]
    if len(p0) < _MIN_TRACKS:
        return None
    flow = float(np.median(np.linalg.norm(p1 - p0, axis=1)) * scale)
    x0, x1 = _bearings(p0, K), _bearings(p1, K)
    f_track = K[0, 0] * scale  # focal at tracking scale: residuals in tracking pixels
    thresh_px = _INLIER_PX / scale
    M, inl_rot = fit_rotation(x0, x1, _INLIER_PX / f_track, rng)
    n_rot = int(inl_rot.sum())
    rot_res = float(np.median(np.linalg.norm(x1[inl_rot] - x0[inl_rot] @ M.T, axis=1))) * f_track
    low_bar = focal_known and rot_res > _ROTATION_PARALLAX_PX
    if (rot_res > _PARALLAX_PX or low_bar) and len(p0) >= _MIN_ESSENTIAL_TRACKS:
        E, inl = cv2.findEssentialMat(p0, p1, K, method=cv2.USAC_ACCURATE, prob=0.999, threshold=thresh_px)
        if (
            E is not None
            and E.shape == (3, 3)
            and inl is not None
            and int(inl.sum()) >= _MIN_ESSENTIAL_TRACKS
        ):
            m = inl.ravel() > 0
            e_res = float(np.median(_sampson(E, x0[m], x1[m]))) * f_track
            parallax = rot_res > _PARALLAX_PX and rot_res > _GENERAL_GAIN * e_res
            if parallax or (low_bar and rot_res > _ROTATION_GAIN * e_res):
                R, t = _decompose(E, x0[m], x1[m], M)
                # x_{t+1} = R x_t + t  =>  x_t = R^T x_{t+1} - R^T t: dR = R^T, motion -R^T t
                d = -R.T @ t
                d = d / np.linalg.norm(d) if parallax else np.zeros(3)  # a direction only from clear parallax
                return PairMotion(R.T, d, parallax, int(m.sum()), flow)
    cost = None
    if sweep and flow >= MIN_FLOW_PX:  # a rotation large enough to tell focal lengths apart
        cost = focal_sweep(p0[inl_rot], p1[inl_rot], float(K[0, 0]), K[:2, 2], scale).astype(np.float32)
    return PairMotion(M.T, np.zeros(3), False, n_rot, flow, cost)


def pair_rng(t: int) -> np.random.Generator:
    """The RANSAC generator of pair t: each pair's fit is reproducible whenever it is solved."""
    return np.random.default_rng([0, t])


def assemble_motion(
    motions: list[PairMotion | None],
    T: int,
    focal_px: float,
    detect_static: bool = True,
) -> CameraMotion:
    """The T-frame CameraMotion from the solved pairs (t, t+1) in order (None: not measurable).

    A pair that cannot be measured (too few background tracks) copies the nearest measured pair's
    motion with confidence 0: a camera keeps turning over a blurred frame more often than it stops.
    """
    dR = np.tile(np.eye(3), (T, 1, 1))
    tdir = np.zeros((T, 3))
    tval = np.zeros(T, bool)
    conf = np.zeros(T)
    flows = np.full(T, np.nan)
    measured = np.zeros(T, bool)
    n_pairs = max(T - 1, 0)
    for t, pm in enumerate(motions[:n_pairs]):
        if pm is not None:
            dR[t], tdir[t], tval[t], conf[t], flows[t] = (
                pm.dR,
                pm.trans_dir,
                pm.trans_valid,
                pm.inliers,
                pm.flow_px,
            )
            measured[t] = True
    if n_pairs and measured[:n_pairs].any():
        idx = np.flatnonzero(measured[:n_pairs])
        for t in np.flatnonzero(~measured[:n_pairs]):
            dR[t] = dR[idx[np.argmin(np.abs(idx - t))]]
    if T >= 2:
        dR[T - 1], tdir[T - 1], tval[T - 1], conf[T - 1] = dR[T - 2], tdir[T - 2], tval[T - 2], conf[T - 2]
    valid_flows = flows[:n_pairs][measured[:n_pairs]]
    is_static = bool(
        detect_static and len(valid_flows) > 0 and np.mean(valid_flows < _STATIC_FLOW_PX) >= _STATIC_FRACTION
    )
    if is_static:
        out = static_motion(T, focal_px, source="estimate")
        out.confidence = conf
        out.extra["median_flow_px"] = valid_flows
        return out
    return CameraMotion(
        dR, tdir, tval, conf, False, float(focal_px), "estimate", {"median_flow_px": valid_flows}
    )


class PairSolver:
    """Solves the frame pairs (t, t+1) in order as they come and assembles the CameraMotion.

    ``focal_known``: the focal length is the user's, so the essential matrix's rotation is taken
    from the lower bar (``_ROTATION_GAIN``) at once. ``estimate_focal``: it is a guess to measure
    (core.perception.focal_estimate): rotation-only pairs are swept over candidate focal lengths and
    the last ``CALIBRATION_PAIRS`` pairs' tracks are kept; every ``CALIBRATION_PAIRS`` pairs, and at
    the end, the sweeps so far are summed. Once they measure the focal length (or confirm the
    guess), the kept pairs are solved again with it and every later pair too, from the lower bar;
    the pairs before them keep their solution. Only those tracks are ever held, so memory does not
    grow with the video.
    """

    def __init__(
        self, focal_px: float, width: int, height: int, scale: float, focal_known: bool = False,
        estimate_focal: bool = False,
    ) -> None:  # fmt: skip
        self.size = (int(width), int(height))
        self.focal_px, self.scale = float(focal_px), float(scale)
        self.K = intrinsics_matrix(self.focal_px, *self.size)
        self.focal_known = bool(focal_known)
        self._calibrating = bool(estimate_focal) and not self.focal_known
        self.focal_info: dict | None = None
        self.motions: list[PairMotion | None] = []
        self._kept: list[tuple] = []

    def add(self, tracks: PairTracks, box0: np.ndarray | None, box1: np.ndarray | None) -> None:
        """Solve the next pair (its frames' person boxes masked out)."""
        t = len(self.motions)
        self.motions.append(solve_pair(tracks, self.K, self.scale, box0, box1, pair_rng(t), self.focal_known,
                                       sweep=self._calibrating))  # fmt: skip
        if self._calibrating:
            self._kept.append((tracks, box0, box1))
            if len(self._kept) >= CALIBRATION_PAIRS:
                self._calibrate()

    def _calibrate(self) -> None:
        costs = [m.focal_cost for m in self.motions if m is not None and m.focal_cost is not None]
        f_new, self.focal_info = best_focal(np.array(costs).reshape(-1, len(FOCAL_FACTORS)), self.focal_px)
        if self.focal_info.get("confirmed"):  # measured, or the guess held up: solve with it as known
            self.focal_px, self.focal_known, self._calibrating = f_new, True, False
            self.K = intrinsics_matrix(f_new, *self.size)
            t0 = len(self.motions) - len(self._kept)
            self.focal_info["from_pairs"] = len(self.motions)
            self.motions[t0:] = [solve_pair(tr, self.K, self.scale, b0, b1, pair_rng(t0 + i), True)
                                 for i, (tr, b0, b1) in enumerate(self._kept)]  # fmt: skip
        self._kept = []

    def finish(self, T: int, detect_static: bool = True) -> CameraMotion:
        """The T-frame CameraMotion (focal_px: the one the later pairs were solved with)."""
        if self._calibrating and self._kept:  # the pairs since the last try
            self._calibrate()
        out = assemble_motion(self.motions, T, self.focal_px, detect_static)
        if self.focal_info is not None:
            out.extra["focal"] = self.focal_info
        return out


def estimate_camera_motion(
    frames,
    T: int,
    width: int,
    height: int,
    focal_px: float,
    boxes: np.ndarray | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    track_width: int = TRACK_WIDTH,
    estimate_focal: bool = False,
) -> CameraMotion:
    """Camera motion over an iterable of T BGR frames (consumed once, streaming).

    ``boxes`` (T, 3) optional person boxes to mask; ``estimate_focal``: ``focal_px`` is a guess
    to be measured, else it is known (see :class:`PairSolver`). See :class:`CameraMotion`.
    """
    tracker = FeatureTracker(width, height, track_width)
    solver = PairSolver(focal_px, width, height, tracker.scale, not estimate_focal, estimate_focal)
    for t, frame in enumerate(frames):
        if cancel is not None:
            cancel.check()
        box = None if boxes is None else boxes[t]
        pair = tracker.push(frame, box)
        if pair is not None:  # solved at once: only per-frame results are kept
            solver.add(pair, boxes[t - 1] if boxes is not None else None, box)
        if t % 20 == 0:
            progress("Camera motion", t / max(T, 1))
    progress("Camera motion", 1.0)
    return solver.finish(T)
