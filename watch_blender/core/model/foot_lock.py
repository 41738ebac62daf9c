"""Foot lock: the post-process that keeps planted feet still, from the predicted contacts.

Two steps, both on the decoded 30 Hz motion:

1. ``lock_pelvis``: the part of each pelvis step that makes the contact joints slide on average is
   taken out (the whole body is moved, the pose is left alone);
2. ``pin_feet``: each foot's contact phases get one anchor in W, and a two-bone IK of the leg (hip
   and knee rotations; the foot keeps its predicted orientation, held still where it is flat) puts
   the ankle where the anchor says, on an ankle track smoothed so pins start and end without a jerk.
   Step 1 leaves what the pose itself moves (one foot planted, the other leg's pose noisy; a foot
   that rolls from heel to toe); step 2 removes most of it, at a price: where the network calls a
   moving foot planted, or its pose puts a planted foot far from its anchor, the leg is bent away
   from the predicted pose (on the rendered benchmark foot sliding 14 -> 6 mm, PA-MPJPE +15 mm;
   docs/BENCHMARK.md). So step 1 is the add-on's default and step 2 an option ("pin feet").

core.model.decoder runs them (with core.model.trajectory_fusion between the two).
"""

from __future__ import annotations

import numpy as np

from ..geometry import axis_angle_to_matrix, project_to_so3, turns_to_dot
from ..skeleton import forward_kinematics
from .output_layout import CONTACT_JOINTS
from .smoothing import gaussian_smooth

CONTACT_THRESHOLD = 0.5
PIN_SMOOTH_SIGMA = 1.5  # frames: the ankle targets are smoothed so a pin starts and ends without a jerk
RELEASE_THRESHOLD = 0.3  # a pinned foot stays pinned until P(static) falls below this
# metres per 30 Hz step: a planted foot that the pose moves further than this is a pose glitch (a
# leg flipped for a frame or two), not sliding, and is not passed on to the pelvis: the lock's
# correction fades from full at LOCK_MAX_STEP to none at twice it (the sample: a 31 cm pelvis jump)
LOCK_MAX_STEP = 0.05
EDGE_FRAMES = 2  # frames over which a pin fades in and out at the ends of a contact phase
# (hip, knee, ankle, toe) joints and their contact channels in CONTACT_JOINTS order
LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))
_EPS = 1e-9


def contact_weights(p: np.ndarray, threshold: float = CONTACT_THRESHOLD) -> np.ndarray:
    """Soft weights (...) from P(static) (...): 0 at ``threshold``, rising to 1 at P = 1."""
    return np.clip((np.asarray(p, dtype=np.float64) - threshold) / (1.0 - threshold), 0.0, 1.0)


def lock_pelvis(
    local_rot: np.ndarray,
    pelvis_w: np.ndarray,
    contact: np.ndarray,
    rest_joints: np.ndarray,
    threshold: float = CONTACT_THRESHOLD,
) -> np.ndarray:
    """Pelvis trajectory (T, 3) corrected so that joints with P(static) > threshold stand still.

    local_rot (T, 22, 3, 3) with joint 0 = R_hw, contact (T, 6). For each step t -> t+1 the
    displacement of the contact joints, averaged with weights that rise from 0 at ``threshold``
    to 1 at P = 1 (at both ends of the step), is taken out of the pelvis step; the corrected steps
    are integrated from the original frame-0 pelvis. Soft weights rather than an on/off switch:
    a switch makes the pelvis velocity jump whenever a contact starts or ends (jitter). A step
    whose contact joints move more than ``LOCK_MAX_STEP`` is corrected less, and not at all past
    twice it.
    """
    pelvis_w = np.asarray(pelvis_w, dtype=np.float64)
    if len(pelvis_w) < 2:
        return pelvis_w.copy()
    _, joints = forward_kinematics(local_rot, np.asarray(rest_joints)[:22], pelvis_w)
    feet = joints[:, list(CONTACT_JOINTS)]  # (T, 6, 3)
    w = contact_weights(np.minimum(contact[:-1], contact[1:]), threshold)  # (T-1, 6)
    disp = feet[1:] - feet[:-1]
    total = w.sum(-1, keepdims=True)
    mean_disp = (disp * w[..., None]).sum(1) / np.maximum(total, _EPS)
    size = np.linalg.norm(mean_disp, axis=-1, keepdims=True)
    trust = np.clip(2.0 - size / LOCK_MAX_STEP, 0.0, 1.0)
    corr = mean_disp * w.max(-1, keepdims=True) * trust
    steps = pelvis_w[1:] - pelvis_w[:-1] - corr
    return np.concatenate([pelvis_w[:1], pelvis_w[:1] + np.cumsum(steps, axis=0)], axis=0)


def contact_phases(
    p: np.ndarray, threshold: float = CONTACT_THRESHOLD, release: float = RELEASE_THRESHOLD
) -> list[tuple[int, int]]:
    """Contact phases of one joint from P(static) (T,) -> [(start, end)), in order.

    A phase is a run of frames with P above ``release`` that reaches ``threshold`` somewhere
    (hysteresis: a foot that the network is unsure about for a frame or two stays planted).
    """
    p = np.asarray(p)
    on = np.concatenate([[False], p > release, [False]])
    edges = np.flatnonzero(on[1:] != on[:-1])
    return [(a, b) for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()) if p[a:b].max() > threshold]


def pin_weights(start: int, end: int, T: int, edge: int = EDGE_FRAMES) -> np.ndarray:
    """(T,) weight of one contact phase's pin: 1 inside [start, end), fading over ``edge`` frames
    at both ends inside the phase (so a pin never pulls a foot that the network says moves); a
    phase that runs to the first or last frame does not fade there."""
    w = np.zeros(T)
    i = np.arange(start, end)
    up = np.inf if start == 0 else i - start + 1
    down = np.inf if end == T else end - i
    w[start:end] = np.minimum(np.minimum(up, down) / (edge + 1.0), 1.0)
    return w


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS), n[..., 0]


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotations (N, 3, 3) taking directions a (N, 3) onto b (N, 3)."""
    ua, _ = _unit(a)
    ub, _ = _unit(b)
    axis = np.cross(ua, ub)
    s = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(s, np.einsum("ni,ni->n", ua, ub))
    return axis_angle_to_matrix(axis / np.maximum(s, _EPS)[:, None] * angle[:, None])


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def two_bone_ik(
    hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray, bend_axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (N, 3, 3) for the thigh (about the hip) and for the shin (about the knee,
    applied before the thigh's) that put the ankle on ``target``; all inputs (N, 3) in W.

    The shin turns about ``bend_axis``, the knee's own flexion axis in W (its local X: a positive
    turn flexes), by the angle that makes the hip-ankle distance the target's (clamped into the
    leg's reach): of the two such angles, the smaller turn that does not bend the knee backwards
    past straight. Then the thigh turns the ankle onto the target's direction. Bending about the
    anatomical axis rather than in the plane of the leg keeps a nearly straight leg (at heel
    strike) from folding sideways or backwards.
    """
    u, v = knee - hip, ankle - knee
    n, _ = _unit(bend_axis)
    l1, l2 = np.linalg.norm(u, axis=-1), np.linalg.norm(v, axis=-1)
    d = np.clip(np.linalg.norm(target - hip, axis=-1), np.abs(l1 - l2) + 1e-4, (l1 + l2) * (1 - 1e-4))
    # |hip -> ankle|^2 = l1^2 + l2^2 + 2 u . v(phi): both turns of the shin that give distance d
    phi = _wrap(turns_to_dot(u, v, n, (d**2 - l1**2 - l2**2) / 2))  # (N, 2)
    flexion = np.arctan2(np.einsum("ni,ni->n", n, np.cross(u, v)), np.einsum("ni,ni->n", u, v))
    backwards = flexion[:, None] + phi < np.minimum(flexion, 0.0)[:, None] - 1e-6
    pick = np.argmin(np.abs(phi) + 10.0 * backwards, axis=-1)
    knee_rot = axis_angle_to_matrix(n * np.take_along_axis(phi, pick[:, None], -1))
    ankle_new = knee + np.einsum("nij,nj->ni", knee_rot, v)
    thigh_rot = rotation_between(ankle_new - hip, target - hip)
    return thigh_rot, knee_rot


def _mean_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to the mean of rotations R (N, 3, 3)."""
    return project_to_so3(R.mean(0))


def pin_feet(
    local_rot: np.ndarray,
    pelvis_w: np.ndarray,
    contact: np.ndarray,
    rest_joints: np.ndarray,
    threshold: float = CONTACT_THRESHOLD,
) -> np.ndarray:
    """Local rotations (T, 22, 3, 3) with the legs bent so that each planted foot stays on its anchor.

    For every contact phase of a foot (:func:`contact_phases` of its ankle's or toe's P(static))
    the anchor is the mean W position of the joint in contact over the phase: where the ankle is in
    contact its anchor is used, where only the toe is, the ankle goes where it puts the toe on the
    toe's anchor. Where both are (a flat foot), the foot's W orientation is held at its mean over
    those frames too, so the toe does not wobble about a pinned ankle. The ankle is moved onto its
    target with weight ``pin_weights``, the ankle's whole track (pinned or free) is smoothed over
    ``PIN_SMOOTH_SIGMA`` frames (a pin must not start or end with a jerk, and the free foot's
    per-frame noise is Jitter), and :func:`two_bone_ik` bends the leg
    onto it; the ankle's local rotation is then recomputed so the foot has the held (or else its
    predicted) orientation in W.
    """
    local = np.array(local_rot, dtype=np.float64, copy=True)
    T = len(local)
    if T < 2:
        return local
    rest = np.asarray(rest_joints)[:22]
    g_rot, pos = forward_kinematics(local, rest, pelvis_w)
    ch = {j: i for i, j in enumerate(CONTACT_JOINTS)}
    release = min(RELEASE_THRESHOLD, threshold)
    for hip, knee, ankle, toe in LEGS:
        p_ankle, p_toe = contact[:, ch[ankle]], contact[:, ch[toe]]
        target = pos[:, ankle].copy()
        foot_rot = g_rot[:, ankle].copy()
        for a, b in contact_phases(np.maximum(p_ankle, p_toe), threshold, release):
            w = pin_weights(a, b, T)[a:b, None]
            ankle_on = p_ankle[a:b] > release
            flat = ankle_on & (p_toe[a:b] > release)
            if flat.any():
                held = _mean_rotation(g_rot[a:b, ankle][flat])
                blend = project_to_so3(
                    w[flat, :, None] * held + (1 - w[flat, :, None]) * g_rot[a:b, ankle][flat]
                )
                foot_rot[a:b][flat] = blend
            tgt = np.empty((b - a, 3))
            if ankle_on.any():
                tgt[ankle_on] = pos[a:b, ankle][ankle_on].mean(0)
            if not ankle_on.all():  # on the toe only: the ankle where the foot puts the toe on its anchor
                toe_only = ~ankle_on
                toe_anchor = pos[a:b, toe][toe_only].mean(0)
                tgt[toe_only] = toe_anchor + (pos[a:b, ankle] - pos[a:b, toe])[toe_only]
            target[a:b] = w * tgt + (1 - w) * pos[a:b, ankle]
        target = gaussian_smooth(target, PIN_SMOOTH_SIGMA)
        on = np.linalg.norm(target - pos[:, ankle], axis=-1) > 1e-6
        if not on.any():
            continue
        bend = g_rot[on, knee][:, :, 0]  # the knee flexes about its local X axis
        thigh_rot, knee_rot = two_bone_ik(pos[on, hip], pos[on, knee], pos[on, ankle], target[on], bend)
        g_hip = thigh_rot @ g_rot[on, hip]
        g_knee = thigh_rot @ knee_rot @ g_rot[on, knee]
        local[on, hip] = np.swapaxes(g_rot[on, 0], -1, -2) @ g_hip
        local[on, knee] = np.swapaxes(g_hip, -1, -2) @ g_knee
        local[on, ankle] = np.swapaxes(g_knee, -1, -2) @ foot_rot[on]
    return local
