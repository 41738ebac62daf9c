"""The ground-contact solve: the body's and the camera's world paths as one least-squares problem
in which planted feet stay where they were put and on the floor, the pelvis follows the legs,
and the body stays where the picture shows it.

The pose (every local rotation and ``R_hw``) and the camera's rotation are fixed; the unknowns
are the pelvis p_t and the camera centre c_t, (T, 3) each (and the pelvis step v_t), so every sole point is p_t + o_tk with
o_tk (T, 4, 3) known from forward kinematics (core.soles). The rows, each a Gaussian with the
standard deviation named:

- pelvis steps = the network's steps (eq. 7), ``PELVIS_STEP`` m + ``PELVIS_STEP_SHARE`` of the step:
  a weak prior, because the network's speeds are about half the truth;
- a planted sole point does not move: ``(p_{t+1} + o_{t+1,k}) - (p_t + o_tk) = 0``, ``STANCE_STEP``
  m per frame over the stance weight, so the pelvis travels as the planted leg moves it;
- with a floor, the frame's lowest sole point, where a foot is planted, is on it:
  ``y(p_t + o_tk) = 0``, ``FLOOR`` m over the weight (:func:`floor_weights`; frames without a
  planted foot, a hop's flight, get no floor row and keep their vertical motion);
- the pelvis's acceleration (a third part of the state, v_t = p_{t+1} - p_t, tied to the
  positions): ``ACCEL`` with a foot planted, ``ACCEL_FLIGHT`` about a free fall in a short flight
  between two stances (:func:`flight_steps`);
- camera steps = the network's camera steps, held still where the front end saw no parallax
  (core.model.trajectory_fusion's rule);
- the camera-space pelvis ``R_cam_t^T (p_t - c_t) = transl_c_t``, tight across the ray
  (core.model.trajectory_fusion's weights) and ``DEPTH`` x depth along it;
- c_0 fixed where it is (across the floor only, when the floor fixes its height).

Every row couples at most two neighbouring frames, so the normal equations are block
tridiagonal in time and solve in O(T) (core.model.trajectory_fusion.solve_block_tridiagonal).

A stance weight per sole point and frame comes from the network's contact probability (ankle for
the heel, foot for the toe), kept only where that point is within ``LOWEST_BAND`` of the frame's
lowest sole point: a foot the network calls planted while it is clearly the raised one is not.
"""

from __future__ import annotations

import numpy as np

from ..skeleton import forward_kinematics
from ..soles import sole_points
from .foot_lock import contact_weights
from .smoothing import gaussian_smooth
from .trajectory_fusion import (
    CAMERA_STEP,
    CAMERA_STEP_SHARE,
    camera_still,
    picture_weights,
    solve_block_tridiagonal,
)

# m per 30 Hz frame; 0.02 with the detector's 3D landmarks given to the network (until this
# version): without them the looser prior lets the feet and the picture carry the pelvis further
# (validation renders: W-MPJPE100 678 -> 639 moving, 837 -> 827 static, with GAIN_RANGE's floor at 1)
PELVIS_STEP = 0.05
PELVIS_STEP_SHARE = 0.5
STANCE_STEP = 0.008  # m per frame: a planted sole point
FLOOR = 0.01  # m: a planted sole point on the floor
FLOOR_BAND = 0.05  # m: Cauchy scale of a planted sole's height above the floor before the floor rows
LOWEST_BAND = 0.05  # m above the frame's lowest sole point
SLIDE_SCALE = 0.02  # m per frame: Cauchy scale of a planted sole's slide
STANCE_ITERATIONS = 3  # reweighted solves
STEP_SMOOTH = 1.5  # frames: sigma of the Gaussian over the reweighted step weights
GAIN_SECONDS = 1.5  # s: sigma of the running legs / network speed gain
# the legs may speed the network's steps up, never slow them down: the network's speeds are short
# of the truth, and a gain under 1 came from contacts the network put on a swinging foot
GAIN_RANGE = (1.0, 3.0)
GAIN_MIN_WEIGHT = 10.0  # frames of stance in the clip before any gain is taken
GAIN_MIN_SHARE = 0.3  # stance share of the window above which its own gain is trusted fully
CAMERA_STILL = 0.0005  # m per frame: a camera without parallax (a tripod or a pan) stands
ACCEL = 0.005  # m per frame^2: the pelvis's acceleration with a foot planted (3.2 m/s^2 in a walk's bounce)
ACCEL_FLIGHT = 0.03  # m per frame^2 about GRAVITY with no planted sole: push-off and landing (27 m/s^2)
GRAVITY = 9.81 / 30.0**2  # m per 30 Hz frame^2
MAX_FLIGHT_FRAMES = 24  # 0.8 s: no flight of a person lasts longer (a 0.8 m high jump)
# x depth: the camera-space pelvis along the ray, tighter than the earlier fusion's (0.3). Toward
# or away from the camera the network's legs swing short, so the planted feet carry the body too
# short a way and the picture's depth (the box's size) has to hold the walk, though it is only as
# good as the focal length (validation renders: travel 0.75 -> 0.84, W-MPJPE100 851 -> 689 static,
# 730 -> 722 moving, for 1.8 / 0.2 mm a frame more foot sliding; docs/GROUNDING.md)
DEPTH = 0.1
_ANCHOR = 1e-4  # m
_TIE = 1e-3  # m: the step state against the pelvis positions


def sole_offsets(local_rot: np.ndarray, rest_joints: np.ndarray, scale: float) -> np.ndarray:
    """(T, 4, 3) sole points of the posed body relative to its pelvis, in W.

    local_rot (T, 22, 3, 3) with joint 0 = R_hw; rest_joints (22, 3) at the body's size."""
    g, pos = forward_kinematics(local_rot, rest_joints, np.zeros((len(local_rot), 3)))
    return sole_points(g, pos, scale)


def stance_weights(contact: np.ndarray, offsets: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(T, 4) stance weights of the sole points from P(static) contact (T, >= 4) and the sole
    offsets (T, 4, 3) (module doc); 0 on frames without the person."""
    w = contact_weights(np.asarray(contact)[:, :4])
    y = offsets[..., 1]  # W is Y down: the lowest point has the largest y
    near = np.clip(1.0 - (y.max(1, keepdims=True) - y - LOWEST_BAND) / LOWEST_BAND, 0.0, 1.0)
    w = w * near
    if valid is not None:
        w = w * np.asarray(valid, bool)[:, None]
    return w


def sole_slide(pelvis_w: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T-1, 4) how far (m) each sole point moves in W over each step of a pelvis path (T, 3)."""
    soles = pelvis_w[:, None] + offsets
    return np.linalg.norm(np.diff(soles, axis=0), axis=-1)


def robust_step_stance(stance: np.ndarray, slide: np.ndarray) -> np.ndarray:
    """(T-1, 4) step weights: the stance weights of both frames, each scaled by a Cauchy weight of
    how far the sole slides over the step under the current paths (slide (T-1, 4), m). A walker's
    swing foot that the network calls planted slides at twice the walking speed where the
    planted one slides at the network's speed error, so the planted foot wins the pelvis."""
    both = np.minimum(stance[:-1], stance[1:])
    w = both / (1.0 + (slide / SLIDE_SCALE) ** 2)
    # a weight that switches from one frame to the next jerks the pelvis (Jitter)
    return np.minimum(gaussian_smooth(w, STEP_SMOOTH), both) if STEP_SMOOTH else w


def floor_weights(stance: np.ndarray, soles_y: np.ndarray) -> np.ndarray:
    """(T, 4) weights of the on-the-floor rows: on each frame only the lowest sole point's (the
    DESIGN's "lowest sole at z = 0": a heel and a toe of a foot that is not flat cannot both be on
    the floor), with the frame's largest stance weight, scaled by a Cauchy weight of how far (m)
    it stands above the floor (y = 0) in a solution without floor rows (soles_y (T, 4), W's Y
    down). A hop's flight that the network calls planted stays in the air."""
    T = len(soles_y)
    low = np.argmax(soles_y, axis=1)
    above = np.maximum(-soles_y[np.arange(T), low], 0.0)
    out = np.zeros_like(stance, dtype=np.float64)
    out[np.arange(T), low] = stance.max(1) / (1.0 + (above / FLOOR_BAND) ** 2)
    return out


def flight_steps(planted: np.ndarray, max_frames: int = MAX_FLIGHT_FRAMES) -> np.ndarray:
    """(T-1,) bool: steps in a run of steps without a planted foot (planted (T-1,) < 0.5) that is
    at most ``max_frames`` long and has planted steps on both sides: a hop's or a stride's flight.
    A longer run, or one at an end of the clip, is the contacts missing, not a fall."""
    off = np.concatenate([[False], planted < 0.5, [False]])
    edges = np.flatnonzero(off[1:] != off[:-1])
    out = np.zeros(len(planted), bool)
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a <= max_frames and a > 0 and b < len(planted):
            out[a:b] = True
    return out


class _NormalEquations:
    """The normal equations of rows that each touch one frame or two neighbouring frames of a
    state x_t (n,): blocks D (T, n, n) on the diagonal, B (T-1, n, n) at (t, t+1), right side g."""

    def __init__(self, T: int, n: int) -> None:
        self.D = np.zeros((T, n, n))
        self.B = np.zeros((T - 1, n, n))
        self.g = np.zeros((T, n))

    def frames(self, t: np.ndarray, J: np.ndarray, y: np.ndarray, w: np.ndarray) -> None:
        """Rows J_i x_{t_i} = y_i: t (N,), J (N, m, n), y (N, m), weights w (N, m)."""
        Jw = J * w[..., None]
        np.add.at(self.D, t, np.swapaxes(J, 1, 2) @ Jw)
        np.add.at(self.g, t, np.einsum("nmi,nm->ni", Jw, y))

    def steps(self, J0: np.ndarray, J1: np.ndarray, y: np.ndarray, w: np.ndarray) -> None:
        """Rows J0_t x_t + J1_t x_{t+1} = y_t for every step t: J0, J1 (T-1, m, n), y, w (T-1, m)."""
        J0w, J1w = J0 * w[..., None], J1 * w[..., None]
        self.D[:-1] += np.swapaxes(J0, 1, 2) @ J0w
        self.D[1:] += np.swapaxes(J1, 1, 2) @ J1w
        self.B += np.swapaxes(J0, 1, 2) @ J1w
        self.g[:-1] += np.einsum("nmi,nm->ni", J0w, y)
        self.g[1:] += np.einsum("nmi,nm->ni", J1w, y)

    def solve(self) -> np.ndarray:
        return solve_block_tridiagonal(self.D, self.B, self.g)


# the state of a frame: pelvis (0:3), camera centre (3:6), the pelvis step to the next frame (6:9)
_P, _C, _V, _N = slice(0, 3), slice(3, 6), slice(6, 9), 9


def _select(part: slice, T: int) -> np.ndarray:
    """(T, 3, 9) Jacobians picking the pelvis, the camera centre or the pelvis step of the state."""
    J = np.zeros((T, 3, _N))
    J[:, np.arange(3), np.arange(part.start, part.stop)] = 1.0
    return J


def solve_ground(
    pelvis_w: np.ndarray,
    cam_t: np.ndarray,
    R_cam: np.ndarray,
    transl_c: np.ndarray,
    offsets: np.ndarray,
    stance: np.ndarray | None,
    valid: np.ndarray | None = None,
    cue: np.ndarray | None = None,
    floor: bool = False,
    picture: bool = True,
    step_stance: np.ndarray | None = None,
    floor_stance: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(pelvis_w (T, 3), cam_t (T, 3)) solved as the module doc says.

    pelvis_w, cam_t: the network's paths (their steps are the priors); R_cam (T, 3, 3); transl_c
    (T, 3) the camera-space pelvis; offsets (T, 4, 3) sole points less the pelvis; stance (T, 4)
    weights (None: no feet rows); valid (T,) frames with a person; cue (T, 4) the translation cue
    (None: the camera is never held); floor: soles of planted feet at W y = 0; picture: the
    camera-space pelvis rows; step_stance (T-1, 4) the weights of the planted-sole rows of each step
    (None: the smaller of the two frames' stance weights); floor_stance (T, 4) the weights of the
    on-the-floor rows (None: ``stance``). Fewer than two frames: the input is returned.
    """
    p = np.asarray(pelvis_w, dtype=np.float64)
    c = np.asarray(cam_t, dtype=np.float64)
    T = len(p)
    seen = np.ones(T, bool) if valid is None else np.asarray(valid, bool).reshape(T)
    if T < 2 or seen.sum() < 2:
        return p.copy(), c.copy()
    ne = _NormalEquations(T, _N)
    Pp, Pc = _select(_P, T - 1), _select(_C, T - 1)
    ones3 = np.ones((T - 1, 3))

    dp, dc = np.diff(p, axis=0), np.diff(c, axis=0)
    w_prior = 1.0 / (PELVIS_STEP + PELVIS_STEP_SHARE * np.linalg.norm(dp, axis=-1)) ** 2
    ne.steps(-Pp, Pp, dp, w_prior[:, None] * ones3)
    # the step v_t = p_{t+1} - p_t, and its change (the pelvis's acceleration) small
    Pv = _select(_V, T - 1)
    ne.steps(-Pp - Pv, Pp, np.zeros((T - 1, 3)), np.full((T - 1, 3), _TIE**-2))
    # off the ground (no planted sole near a step) the body may push off, fly and land: looser
    planted = np.ones(T) if stance is None else np.clip(stance.max(1), 0.0, 1.0)
    near = np.minimum(planted[:-1], planted[1:])
    sig_a = ACCEL * near + ACCEL_FLIGHT * (1.0 - near)
    fall = np.zeros((T - 1, 3))
    fall[:, 1] = flight_steps(near) * (1.0 - near) * GRAVITY  # in the air the pelvis falls (W's Y is down)
    ne.steps(-Pv, Pv, fall, (sig_a**-2)[:, None] * np.ones(3))
    if stance is not None:
        s = np.minimum(stance[:-1], stance[1:]) if step_stance is None else step_stance
        move = offsets[1:] - offsets[:-1]  # (T-1, 4, 3)
        for k in range(move.shape[1]):  # (p_{t+1} + o_{t+1,k}) - (p_t + o_tk) = 0
            ne.steps(-Pp, Pp, -move[:, k], (s[:, k] / STANCE_STEP**2)[:, None] * ones3)

    sig_c = CAMERA_STEP + CAMERA_STEP_SHARE * np.linalg.norm(dc, axis=-1)
    if picture:  # without the picture rows the camera keeps the network's path
        still = camera_still(c, cue)
        dc = np.where(still[:, None], 0.0, dc)
        sig_c = np.where(still, CAMERA_STILL, sig_c)
    ne.steps(-Pc, Pc, dc, (1.0 / sig_c**2)[:, None] * ones3)

    if floor and stance is not None:  # planted soles on y = 0: p_y = -o_y
        wf = stance if floor_stance is None else floor_stance
        t, k = np.nonzero(wf > 0)
        ne.frames(t, _select(_P, len(t))[:, 1:2], -offsets[t, k, 1:2], (wf[t, k] / FLOOR**2)[:, None])
    # the camera's first centre pins the solution in W (through the picture rows, the body too;
    # without them the body's first position does); across the floor only when it fixes heights
    axes = [0, 2] if floor and stance is not None else [0, 1, 2]
    first = _select(_C if picture else _P, 1)[:, axes]
    ne.frames(np.zeros(1, int), first, (c if picture else p)[:1, axes], np.full((1, len(axes)), _ANCHOR**-2))
    if not picture:  # the camera's own rows alone: its first centre fixes it
        ne.frames(np.zeros(1, int), _select(_C, 1), c[:1], np.full((1, 3), _ANCHOR**-2))
    else:
        t, tc, w = picture_weights(transl_c, seen, DEPTH)
        Rt = np.swapaxes(np.asarray(R_cam, dtype=np.float64)[t], 1, 2)
        J = np.zeros((len(t), 3, _N))
        J[:, :, _P], J[:, :, _C] = Rt, -Rt
        ne.frames(t, J, tc, w**2)
    x = ne.solve()
    return x[:, _P], x[:, _C]


def solve_planted(
    pelvis_w: np.ndarray,
    cam_t: np.ndarray,
    R_cam: np.ndarray,
    transl_c: np.ndarray,
    offsets: np.ndarray,
    stance: np.ndarray,
    valid: np.ndarray | None,
    cue: np.ndarray | None,
    picture: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_ground` with the planted-sole rows reweighted ``STANCE_ITERATIONS`` times by
    how far each sole slides under the previous solution (:func:`robust_step_stance`), starting
    from the network's paths, the network's pelvis steps scaled to the legs' speed
    (:func:`scaled_prior`); no floor rows. -> (pelvis_w, cam_t, step weights (T-1, 4), the scaled
    prior path (T, 3)))."""
    p, c = pelvis_w, cam_t
    for _ in range(STANCE_ITERATIONS):
        step = robust_step_stance(stance, sole_slide(p, offsets))
        prior = scaled_prior(pelvis_w, offsets, step)
        p, c = solve_ground(prior, cam_t, R_cam, transl_c, offsets, stance, valid, cue, floor=False,
                            picture=picture, step_stance=step)  # fmt: skip
    return p, c, step, prior


def leg_steps(offsets: np.ndarray, step_stance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pelvis steps (T-1, 3) the planted soles imply, their total weight (T-1,)): each step the
    weighted mean of ``-(o_{t+1,k} - o_tk)`` over the sole points."""
    w = step_stance.sum(1)
    move = -(offsets[1:] - offsets[:-1])
    return (step_stance[..., None] * move).sum(1) / np.maximum(w, 1e-9)[:, None], w


def scaled_prior(pelvis_w: np.ndarray, offsets: np.ndarray, step_stance: np.ndarray) -> np.ndarray:
    """The network's pelvis path (T, 3) with its horizontal steps scaled by a running gain: the
    planted legs' horizontal speed over the network's, both weighted by the stance weights over
    ``GAIN_SECONDS`` (clip-wide where the window holds little stance), clipped to ``GAIN_RANGE``.

    The network's speeds are about half the truth while its directions hold; where a foot is
    planted the legs measure the speed, and the gain carries it over the steps where none is
    (toe-off, flight, frames the contacts miss)."""
    dp = np.diff(pelvis_w, axis=0)
    legs, w = leg_steps(offsets, step_stance)
    n = np.hypot(dp[:, 0], dp[:, 2])
    m = np.hypot(legs[:, 0], legs[:, 2])
    w = np.clip(w, 0.0, 1.0)
    if w.sum() < GAIN_MIN_WEIGHT:
        return pelvis_w
    sig = GAIN_SECONDS * 30.0
    num, den, mass = gaussian_smooth(w * m, sig), gaussian_smooth(w * n, sig), gaussian_smooth(w, sig)
    clip_gain = float((w * m).sum() / max((w * n).sum(), 1e-9))
    local = num / np.maximum(den, 1e-9)
    trust = np.clip(mass / GAIN_MIN_SHARE, 0.0, 1.0)
    gain = np.clip(trust * local + (1 - trust) * clip_gain, *GAIN_RANGE)
    out = dp.copy()
    out[:, [0, 2]] *= gain[:, None]
    return np.concatenate([pelvis_w[:1], pelvis_w[:1] + np.cumsum(out, axis=0)], axis=0)
