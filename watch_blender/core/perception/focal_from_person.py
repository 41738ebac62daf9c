"""The focal length from the person standing on a floor, when the camera does not turn enough for
the frame pairs to measure it (core.perception.focal_estimate).

A person of constant height whose feet are on one floor is a ruler that the camera sees at
several depths and places. With the principal point at the image centre, a camera whose up
direction in the camera frame is u, at height h above the floor, and a ruler (ankles to shoulders)
of eta * h, each frame's ankle point back-projects onto the floor and the shoulders must sit
eta * h above it along u. The foot-to-shoulder lines meet at the vertical vanishing point v, the
lines through two frames' shoulders and through their ankles meet on the horizon, and only the true
focal length puts the two in the pole-polar relation of the image of the absolute conic,
f^2 = -(v - c) . (p - c) for every horizon point p. The fit uses the relation implicitly, as a
profile: for each candidate focal length (``FOCAL_FACTORS`` times the image-size guess) the
camera's roll and pitch, the ruler's relative height and the walker's lean (the shoulders ride a
few centimetres ahead of the ankles, along the walk) are solved by robust Gauss-Newton, and the
profile's minimum is the estimate. The points are averaged over a second first, so that a
stride's sway and bob average out and the walk across depths stays.

The relation needs a pitched camera and a person who changes depth and place in the picture: a
level camera puts the horizon through the centre and v at infinity, and a person at one depth
draws no horizon; then every focal length fits alike. So the answer comes with an interval, the
candidates whose profile cost lies within ``_INTERVAL_NATS`` of the minimum (the Cauchy cost is a
negative log-likelihood, counted once per ``_CORRELATION_S`` of frames, since a stride's sway is
one error, not thirty), and none where the minimum is at the candidates' ends, the interval is open
or wider than ``MAX_SPREAD``, the best fit is an implausible camera, or too few frames stand.

A moving camera: the measured rotation (the front end's ``dR``, solved with the guess) carries u
from frame to frame, as measured (rescaling its pan and tilt for each candidate focal length, as
a pure rotation would need, fitted the validation renders worse: their handheld cameras also
translate); the camera's height above the floor is taken as constant. A camera that follows or
orbits the person keeps them at one depth, and the fit then says that it cannot tell.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..frames import focal_to_fov
from ..keypoint_layout import KEYPOINT_INDEX
from .intrinsics import default_focal_px

# candidates, times the guess (5 % apart): diagonal fields of view from 120 deg (an action
# camera's wide lens) to 20 deg (a short telephoto)
FOCAL_FACTORS = np.geomspace(0.29, 2.84, 47)
MIN_SECONDS = 2.0  # of frames with the whole ruler seen
MAX_SPREAD = 0.5  # the interval's half-width in log focal length beyond which the clip cannot tell
_EDGE_STEPS = 2  # a minimum this close to either end of the candidates is no minimum
_MIN_CONF = 0.3  # keypoint confidence below which a point is missing
_ROBUST = 0.03  # Cauchy scale of the shoulder residual, as a share of the ruler's length in pixels
_SMOOTH_S = 1.0  # running mean of the points: a stride's sway and bob average out
_CORRELATION_S = 1.0  # frames within this span share their errors (the interval's count)
_INTERVAL_NATS = 0.5  # 1 sigma of a profile likelihood
_GN_ITERS = 12
_MAX_FRAMES = 300  # frames fitted (a longer clip is subsampled evenly)
_LEAN = True  # fit the walker's lean (the synthetic walk's 9 cm biased f by 13 % without)
_WALK_SPEED = 0.25  # camera heights a second (about 0.4 m/s): slower is standing, no lean
_MAX_PITCH_DEG = 45.0
_ETA_RANGE = (0.2, 5.0)  # the ruler's length over the camera's height above the floor

FOCAL_SOURCES = ("given", "camera rotation", "person", "image-size guess")

_SHOULDERS = [KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]]
_ANKLES = [KEYPOINT_INDEX["left_ankle"], KEYPOINT_INDEX["right_ankle"]]


@dataclass
class PersonFocal:
    """What the person said about the focal length. focal_px: the estimate, None where the clip
    cannot tell (reason says why); spread: the interval's half-width in log focal length (0.1 is
    about +-10 %); interval (lo, hi) px; frames: frames fitted; pitch_deg, roll_deg, eta: the
    fitted camera (pitch > 0 looks down) and the ruler's length in camera heights."""

    focal_px: float | None
    spread: float = float("inf")
    interval: tuple[float, float] = (0.0, float("inf"))
    frames: int = 0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    eta: float = 0.0
    reason: str = ""
    profile: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (F,) cost per candidate


def ruler_points(kp2d: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ruler's ends per frame: the shoulders' midpoint (top) and the ankles' midpoint (bottom).
    kp2d (T, 21, 3) pixels + conf, valid (T,) -> top (T, 2), bottom (T, 2), ok (T,) all four seen.
    Shoulders rather than the head: on the training motions the head pokes 10-25 cm ahead of the
    ankles, the shoulders less, and both shoulders are seen from any side."""
    kp = np.asarray(kp2d, np.float64)

    def midpoint(idx: list[int]) -> tuple[np.ndarray, np.ndarray]:
        return kp[:, idx, :2].mean(axis=1), (kp[:, idx, 2] >= _MIN_CONF).all(axis=1)

    (top, top_ok), (bottom, bottom_ok) = midpoint(_SHOULDERS), midpoint(_ANKLES)
    return top, bottom, top_ok & bottom_ok & np.asarray(valid, bool)


def running_mean(x: np.ndarray, ok: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Centred running mean of x (T, D) over ``width`` frames, kept only where the whole window is
    ok (T,). -> (T, D), ok (T,)."""
    width = max(1, min(int(width), len(x) - 1 + len(x) % 2) // 2 * 2 + 1)  # odd, at most T
    k = np.ones(width)
    x = np.where(ok[:, None], x, 0.0)
    n = np.convolve(ok.astype(np.float64), k, mode="same")
    s = np.stack([np.convolve(x[:, d], k, mode="same") for d in range(x.shape[1])], -1)
    return s / np.maximum(n, 1.0)[:, None], ok & (n > width - 0.5)


def _up(params: np.ndarray) -> np.ndarray:
    """Camera parameters (..., 3) = (roll slope a, pitch slope b, log eta) -> the floor's up
    direction in the camera (..., 3): (a, -1, -b) normalised (y down: a camera pitched down by
    theta has b = tan theta, one rolled by phi has a = tan phi)."""
    a, b = params[..., 0], params[..., 1]
    u = np.stack([a, -np.ones_like(a), -b], axis=-1)
    return u / np.linalg.norm(u, axis=-1, keepdims=True)


def top_residuals(
    params: np.ndarray, focal: np.ndarray, top: np.ndarray, bottom: np.ndarray, centre: np.ndarray,
    rot: np.ndarray | None = None, times: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """Where the shoulders should be against where they are, for each candidate.

    params (F, P) (see _up; the ruler is exp(params[:, 2]) camera heights long; P = 4 adds the
    walker's lean, params[:, 3] camera heights along the walk); focal (F,) px; top, bottom (T, 2)
    px; centre (2,) the principal point; rot (F, T, 3, 3) optional: frame t's camera to the first
    frame's (the up direction in frame t is rot^T u); times (T,) s (for the lean's direction).
    -> (F, T, 2) px, the predicted top less the seen one; an ankle at or above the horizon gives
    a large residual."""
    f = focal[:, None, None]
    u = _up(params)[:, None, :]  # (F, 1, 3)
    if rot is not None:
        u = np.einsum("ftji,fj->fti", rot, u[:, 0])
    ray = np.concatenate([(bottom - centre)[None] / f, np.ones((len(focal), len(bottom), 1))], -1)
    down = -(u * ray).sum(-1)  # > 0 for a ray that meets the floor
    foot = ray / np.maximum(down, 1e-3)[..., None]  # on the floor, one camera height below
    head = foot + np.exp(params[:, 2])[:, None, None] * u
    if params.shape[1] > 3:
        head = head + params[:, 3, None, None] * walking_direction(foot, u, times)
    res = centre + f * head[..., :2] / np.maximum(head[..., 2:], 1e-3) - top[None]
    return np.where((down < 1e-3)[..., None], 1e3, res)


def walking_direction(foot: np.ndarray, up: np.ndarray, times: np.ndarray | None) -> np.ndarray:
    """The feet's horizontal direction of travel (F, T, 3), faded in from ``_WALK_SPEED`` to twice
    that (camera heights a second): a walker leans into the walk, and a standing person does not.
    foot (F, T, 3) floor points, up (F, T | 1, 3), times (T,) s (None: 30 fps frames)."""
    t = np.arange(foot.shape[1]) / 30.0 if times is None else np.asarray(times, np.float64)
    v = np.gradient(foot, t, axis=1) if foot.shape[1] > 1 else np.zeros_like(foot)
    v = v - (v * up).sum(-1, keepdims=True) * up
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(speed, 1e-9) * np.clip(speed / _WALK_SPEED - 1.0, 0.0, 1.0)


def frame_costs(res: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Cauchy cost (F, T) of residuals (F, T, 2) px, scaled by the ruler's length (T,) px: a
    detector's error grows with the person's size in the picture."""
    return np.log1p((res**2).sum(-1) / (_ROBUST * length) ** 2)


def plausible(params: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(F,) whether fitted params (F, P) describe a camera that films people: pitched by at most
    ``_MAX_PITCH_DEG``, at 1 / ``_ETA_RANGE[1]`` to 1 / ``_ETA_RANGE[0]`` rulers above the floor.
    A camera far above a person and looking steeply down explains a person at one depth at any
    focal length, and the fit slides there where the clip cannot tell. margin: a share of the
    ranges that must be left on either side."""
    pitch = np.degrees(np.arctan(np.abs(params[:, 1])))
    log_eta, (lo, hi) = params[:, 2], np.log(_ETA_RANGE)
    pad = margin * (hi - lo)
    return (pitch <= _MAX_PITCH_DEG * (1 - margin)) & (log_eta >= lo + pad) & (log_eta <= hi - pad)


def _gauss_newton(params: np.ndarray, cost_of, iters: int) -> tuple[np.ndarray, np.ndarray]:
    """IRLS Gauss-Newton from params (F, P) on ``cost_of(p) -> (residuals (F, T, 2), weights
    (F, T, 2), cost (F,))``; a step that raises the cost is halved until it does not.
    -> params (F, P), cost (F,)."""
    F, P = params.shape
    step = 1e-4
    res, w, c0 = cost_of(params)
    for _ in range(iters):
        J = np.stack([(cost_of(params + step * e)[0] - res) / step for e in np.eye(P)], axis=-1)
        A = np.einsum("ftik,fti,ftil->fkl", J, w, J) + 1e-6 * np.eye(P)
        g = np.einsum("ftik,fti,fti->fk", J, w, res)
        delta = -np.linalg.solve(A, g[..., None])[..., 0]
        scale = np.ones(F)
        for _try in range(6):
            trial = params + scale[:, None] * delta
            r1, w1, c1 = cost_of(trial)
            worse = c1 > c0
            if not worse.any():
                break
            scale = np.where(worse, scale * 0.5, scale)
        keep = c1 <= c0
        params = np.where(keep[:, None], trial, params)
        res, w = np.where(keep[:, None, None], r1, res), np.where(keep[:, None, None], w1, w)
        c0 = np.where(keep, c1, c0)
    return params, c0


def fit_candidates(
    focal: np.ndarray, top: np.ndarray, bottom: np.ndarray, centre: np.ndarray,
    rot: np.ndarray | None = None, times: np.ndarray | None = None, iters: int = _GN_ITERS,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """For each candidate focal length (F,) px, ascending, the camera's roll and pitch and the
    ruler's relative length that best explain the tops: robust Gauss-Newton from the best of a
    sweep over pitches, then again from each neighbour's answer, so that the profile follows one
    valley rather than hopping between local minima.
    top, bottom (T, 2) px; rot (F, T, 3, 3) optional, times (T,) s (top_residuals).
    -> params (F, P), per-frame costs (F, T) (inf where the fit is not plausible)."""
    F = len(focal)
    length = np.maximum(np.linalg.norm(top - bottom, axis=-1), 1.0)

    def cost_of(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        res = top_residuals(p, focal, top, bottom, centre, rot, times)
        r2 = (res**2).sum(-1) / (_ROBUST * length) ** 2
        w = (1.0 / (1.0 + r2) / (_ROBUST * length) ** 2)[..., None].repeat(2, -1)  # IRLS, Cauchy
        return res, w, np.log1p(r2).sum(1)

    # start: level roll, the pitch from a sweep, the ruler from the feet's depth below the horizon
    # (small angles: eta = ruler px / (ankle y - horizon y))
    P = 4 if _LEAN else 3
    best, params = np.full(F, np.inf), np.zeros((F, P))
    for b in np.tan(np.radians(np.arange(-30.0, 46.0, 5.0))):
        below = bottom[None, :, 1] - (centre[1] - focal[:, None] * b)  # (F, T)
        ratio = np.where(below > 0, length / np.where(below > 0, below, 1.0), np.nan)
        eta = np.array([np.median(r[np.isfinite(r)]) if np.isfinite(r).any() else 1.0 for r in ratio])
        p = np.zeros((F, P))
        p[:, 1], p[:, 2] = b, np.log(np.clip(eta, 1e-3, 1e3))
        c = cost_of(p)[2]
        better = c < best
        best[better], params[better] = c[better], p[better]
    params, best = _gauss_newton(params, cost_of, iters)
    best = np.where(plausible(params), best, np.inf)
    for _pass in range(2):
        for shift in (1, -1):
            start = params[np.clip(np.arange(F) - shift, 0, F - 1)]
            p, c = _gauss_newton(start, cost_of, iters // 2)
            better = (c < best) & plausible(p)
            best[better], params[better] = c[better], p[better]
    costs = frame_costs(top_residuals(params, focal, top, bottom, centre, rot, times), length)
    return params, np.where(plausible(params)[:, None], costs, np.inf)


def chained_rotations(dR: np.ndarray) -> np.ndarray:
    """Frame t's camera to the first frame's (T, 3, 3) from the body-frame steps dR (T, 3, 3),
    dR_t = R_t^T R_{t+1}."""
    out = np.empty_like(np.asarray(dR, np.float64))
    out[0] = np.eye(3)
    for t in range(1, len(out)):
        out[t] = out[t - 1] @ dR[t - 1]
    return out


def _interval(total: np.ndarray, i: int, count: float) -> tuple[int, int]:
    """Indices (lo, hi) of the run of candidates around the minimum i whose summed cost (F,)
    lies within ``_INTERVAL_NATS`` of it, the cost counted once per ``count`` frames."""
    d = (total - total[i]) / count
    lo, hi = i, i
    while lo > 0 and d[lo - 1] < _INTERVAL_NATS:
        lo -= 1
    while hi < len(total) - 1 and d[hi + 1] < _INTERVAL_NATS:
        hi += 1
    return lo, hi


def focal_from_person(
    kp2d: np.ndarray, person_valid: np.ndarray, image_size: tuple[int, int], guess_px: float,
    fps: float = 30.0, dR: np.ndarray | None = None,
) -> PersonFocal:  # fmt: skip
    """The focal length that makes a standing or walking person's ankles share one floor and
    their shoulders one height above it.

    kp2d (T, 21, 3) pixels + conf; person_valid (T,); image_size (W, H); guess_px the image-size
    guess (the candidates are FOCAL_FACTORS times it); fps the video's; dR (T, 3, 3) the camera's
    measured body-frame rotation steps, solved with guess_px (None: a static camera).
    -> PersonFocal; its focal_px is None where the clip cannot tell (keep the guess)."""
    W, H = image_size
    centre = np.array([W / 2.0, H / 2.0])
    top, bottom, ok = ruler_points(kp2d, person_valid)
    if ok.sum() >= MIN_SECONDS * fps:  # (a running mean longer than the clip would not be one)
        smooth = max(1, round(_SMOOTH_S * fps))
        top, ok_t = running_mean(top, ok, smooth)
        bottom, ok_b = running_mean(bottom, ok, smooth)
        ok = ok_t & ok_b
    idx = np.flatnonzero(ok)
    if len(idx) < MIN_SECONDS * fps:
        return PersonFocal(None, frames=len(idx), reason=f"the whole body is seen for {len(idx) / fps:.1f} s")
    frames = len(idx)
    stride = -(-frames // _MAX_FRAMES)  # the smoothed points change little within a stride
    idx = idx[::stride]
    focal = float(guess_px) * FOCAL_FACTORS
    rot = None
    if dR is not None and np.any(np.abs(np.asarray(dR) - np.eye(3)) > 1e-9):
        rot = np.broadcast_to(chained_rotations(dR)[idx], (len(focal), len(idx), 3, 3))
    params, costs = fit_candidates(focal, top[idx], bottom[idx], centre, rot, idx / fps)
    total = costs.sum(axis=1)
    out = PersonFocal(None, frames=frames, profile=total / len(idx))
    if not np.isfinite(total).any():
        out.reason = "no plausible camera fits the person"
        return out
    i = int(np.argmin(total))
    out.pitch_deg = float(np.degrees(np.arctan(params[i, 1])))
    out.roll_deg = float(np.degrees(np.arctan(params[i, 0])))
    out.eta = float(np.exp(params[i, 2]))
    lo, hi = _interval(total, i, max(1.0, _CORRELATION_S * fps / stride))
    out.interval = (float(focal[lo]), float(focal[hi]))
    out.spread = float(np.log(focal[hi] / focal[lo]) / 2)
    if i < _EDGE_STEPS or i >= len(focal) - _EDGE_STEPS:
        out.reason = "no minimum inside the candidate fields of view"
    elif lo == 0 or hi == len(focal) - 1 or not (np.isfinite(total[lo - 1]) and np.isfinite(total[hi + 1])):
        out.reason = (
            "the fit does not rise on both sides (the person stays at one depth, or the camera is level)"
        )
    elif not plausible(params[i : i + 1], margin=0.1)[0]:
        out.reason = "the best camera is at the edge of the plausible ones"
    elif out.spread > MAX_SPREAD:
        out.reason = f"too wide: {out.interval[0]:.0f}-{out.interval[1]:.0f} px"
    else:  # a parabola through the minimum and its neighbours, in log focal length
        lx = np.log(focal[i - 1 : i + 2])
        a, b, _ = np.polyfit(lx, total[i - 1 : i + 2], 2)
        out.focal_px = float(np.exp(np.clip(-b / (2 * a), lx[0], lx[2]) if a > 0 else lx[1]))
    return out


def choose_focal(
    focal_px: float, guessed: bool, camera, kp2d: np.ndarray, person_valid: np.ndarray,
    image_size: tuple[int, int], fps: float,
) -> tuple[float, str]:  # fmt: skip
    """The front end's focal length and how it was found, once the camera's motion is known.

    focal_px: the user's, or the one the camera stage ended with (the frame pairs' measurement,
    else the image-size guess); guessed: the user gave none; camera: the CameraMotion (its
    ``extra['focal']`` holds the frame pairs' verdict; the person's is added as
    ``extra['focal_person']``). -> (focal px, one of FOCAL_SOURCES)."""
    if not guessed:
        return float(focal_px), "given"
    if camera.extra.get("focal", {}).get("confirmed"):  # measured, or the guess held up
        return float(focal_px), "camera rotation"
    est = focal_from_person(kp2d, person_valid, image_size, focal_px, fps, camera.dR)
    camera.extra["focal_person"] = {
        "focal_px": est.focal_px, "interval": est.interval, "spread": est.spread,
        "frames": est.frames, "pitch_deg": est.pitch_deg, "reason": est.reason,
    }  # fmt: skip
    if est.focal_px is None:
        return float(focal_px), "image-size guess"
    return est.focal_px, "person"


def focal_guess_warning(width: int, height: int) -> str:
    """What to tell the user when the focal length is the image-size guess (an import warning)."""
    fov = np.degrees(focal_to_fov(default_focal_px(width, height), width))
    return (
        "No focal length was given and this video does not measure one (the camera turns too little, "
        f"and the person does not tell it): the import assumes a {fov:.0f} degree horizontal field of "
        "view. Distances toward and away from the camera scale with it; give the lens if you know it "
        "(--fov DEG or --focal PX on the command line, Focal Length in the import options)."
    )
