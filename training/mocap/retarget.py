"""Retarget source joint positions onto the SMPL-X body skeleton (joints 0..21) in W.

Per clip: the source joints are mapped to SMPL-X joints (:mod:`.joint_maps`; spine joints placed
along the source spine by arc length), the default skeleton gets one scale (least squares over
bone lengths), and the rotations are solved per frame, vectorised over frames, from the root
out: the pelvis from the hip/spine triangle (weighted Kabsch), each limb bone by the smallest
swing that aims it from where the retargeted joint *is* at the source's next joint (so errors do
not pile up along a chain), then a twist about the bone from hints: the knee and elbow hinge
planes (hip-knee-ankle, shoulder-elbow-wrist), the foot direction for a straight leg, the
shoulder line for the spine and chest, the eye line for neck and head, the middle finger and thumb for the
wrist. With no hint a joint keeps its parent's twist. The floor is found from the feet, the
result is put in W (Y down, floor y = 0) and resampled to 30 fps (slerp / linear).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.frames import B_TO_W
from watch_blender.core.geometry import axis_angle_to_matrix, resample_linear, resample_rotations
from watch_blender.core.rig_maps import strip_prefix
from watch_blender.core.skeleton import (
    JOINT_INDEX,
    NUM_BODY_JOINTS,
    PARENTS,
    forward_kinematics,
    local_from_global,
    rest_offsets,
)

from .clip import Clip
from .joint_maps import JointMap, detect_style
from .source import SourceMotion

NET_FPS = 30.0
J = NUM_BODY_JOINTS
_J = JOINT_INDEX
# Y-up file world -> W (Y down): a half turn about X (the body's forward +Z becomes W's -Z).
Y_UP_TO_W = np.diag([1.0, -1.0, -1.0])
FOOT_JOINTS = (_J["left_ankle"], _J["right_ankle"], _J["left_foot"], _J["right_foot"])
COLLARS = (_J["left_collar"], _J["right_collar"])
# Joint groups of the error table (collars have no source partner and are left out).
GROUPS: dict[str, tuple[str, ...]] = {
    "spine": ("spine1", "spine2", "spine3"),
    "neck_head": ("neck", "head"),
    "hips": ("left_hip", "right_hip"),
    "knees": ("left_knee", "right_knee"),
    "ankles_feet": ("left_ankle", "right_ankle", "left_foot", "right_foot"),
    "shoulders": ("left_shoulder", "right_shoulder"),
    "elbows": ("left_elbow", "right_elbow"),
    "wrists": ("left_wrist", "right_wrist"),
}
# Chains whose lengths fit the body scale, with weights: the legs dominate because a leg the
# scaled default cannot stretch to leaves the foot floating (the spine adds weight 1 below).
_SCALE_CHAINS = (
    (("left_hip", "left_knee", "left_ankle"), 2.0), (("right_hip", "right_knee", "right_ankle"), 2.0),
    (("left_shoulder", "left_elbow", "left_wrist"), 0.5), (("right_shoulder", "right_elbow", "right_wrist"), 0.5),
    (("left_hip", "right_hip"), 0.25), (("left_shoulder", "right_shoulder"), 0.5),
)  # fmt: skip
_SPINE_INNER = ("pelvis", "spine1", "spine2", "spine3", "neck")


@dataclass
class RetargetResult:
    """clip: the 30 fps Clip. joint_error (22,) mean distance (m) between retargeted FK and the
    source's matching joints at the source rate (NaN for collars); contact_height (T_src,): the
    lowest foot joint's height above its rest height over the fitted floor, and foot_still
    (T_src,) bool: that joint stands still (both at the source rate)."""

    clip: Clip
    joint_error: np.ndarray
    contact_height: np.ndarray
    foot_still: np.ndarray


# ---------------------------------------------------------------- small vector helpers


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R (T,3,3) times v (3,) or (T,3) -> (T,3)."""
    return np.einsum("tij,tj->ti", R, np.broadcast_to(v, R.shape[:-1]))


def _swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smallest rotations (T,3,3) taking unit vectors u (T,3) to unit vectors v (T,3)."""
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = _dot(u, v)
    # opposite vectors: any axis perpendicular to u
    e = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    perp = _unit(np.cross(u, e))
    axis = np.where((s > 1e-9)[:, None], axis / np.maximum(s, 1e-12)[:, None], perp)
    return axis_angle_to_matrix(axis * np.arctan2(s, c)[:, None])


def _kabsch(rest: np.ndarray, target: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rotations R (T,3,3) with R @ rest_k ~ target_k: rest (K,3), target (T,K,3), weights (K,)."""
    H = np.einsum("k,tki,kj->tij", w, _unit(target), _unit(rest))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[:, :, 2] *= d[:, None]
    return U @ Vt


def _aim(
    G_ref: np.ndarray,
    a_rest: np.ndarray,
    target: np.ndarray,
    hints: list[tuple[np.ndarray, np.ndarray, np.ndarray | float]] = (),
    prior: float = 0.05,
) -> np.ndarray:
    """Swing G_ref so its rest bone a_rest points along target (T,3), then twist about the bone.

    hints: (rest vector (3,), target vector (T,3), weight (T,) or float): the twist that best
    turns each rest vector toward its target around the bone; prior: weight of "no twist
    relative to G_ref" (keeps frames with weak hints stable).
    """
    b = _unit(target)
    G1 = _swing(_unit(_apply(G_ref, a_rest)), b) @ G_ref
    num = np.zeros(len(b))
    den = np.full(len(b), prior)
    for r, g, w in hints:
        h = _apply(G1, r)
        h_p = h - _dot(h, b)[:, None] * b
        g_p = _unit(g)
        g_p = g_p - _dot(g_p, b)[:, None] * b
        num += w * _dot(b, np.cross(h_p, g_p))
        den += w * _dot(h_p, g_p)
    theta = np.arctan2(num, den)
    return axis_angle_to_matrix(b * theta[:, None]) @ G1


# ---------------------------------------------------------------- source -> markers


def to_w(points: np.ndarray, up: str) -> np.ndarray:
    """Points (..., 3) in a Y-up or Z-up (Blender/AMASS) file world -> W (Y down)."""
    if up == "y":
        return points @ Y_UP_TO_W.T
    if up == "z":
        return points @ B_TO_W.T
    raise InputFormatError(f"Unknown up axis {up!r}; use 'y' or 'z'.")


def _spine_fractions(rest: np.ndarray) -> np.ndarray:
    """Arc-length fractions of pelvis, spine1..3, neck on the default polyline mid-hip -> ... -> head."""
    chain = [(rest[_J["left_hip"]] + rest[_J["right_hip"]]) / 2] + [
        rest[_J[n]] for n in _SPINE_INNER + ("head",)
    ]
    seg = np.linalg.norm(np.diff(np.array(chain), axis=0), axis=-1)
    cum = np.cumsum(seg)
    return cum[:-1] / cum[-1]


def _along(poly: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions of polylines: poly (T,K,3), fractions (F,) -> (T,F,3)."""
    seg = np.linalg.norm(np.diff(poly, axis=1), axis=-1)  # (T,K-1)
    cum = np.concatenate([np.zeros((len(poly), 1)), np.cumsum(seg, axis=1)], axis=1)
    out = np.empty((len(poly), len(fractions), 3))
    rows = np.arange(len(poly))
    for i, f in enumerate(fractions):
        s = f * cum[:, -1]
        k = np.clip((cum[:, 1:-1] < s[:, None]).sum(axis=1), 0, seg.shape[1] - 1)
        u = (s - cum[rows, k]) / np.maximum(seg[rows, k], 1e-12)
        out[:, i] = poly[rows, k] + u[:, None] * (poly[rows, k + 1] - poly[rows, k])
    return out


@dataclass
class Markers:
    """Source positions in W standing for SMPL-X joints: joints (T,22,3) (collars NaN) and the
    optional twist cues: hand (side -> (middle-finger vector, thumb vector)), eye_line (T,3)."""

    joints: np.ndarray
    hand: dict[str, tuple[np.ndarray, np.ndarray]]
    eye_line: np.ndarray | None
    spine_length: np.ndarray  # (T,) mid-hip -> head along the source spine


def source_markers(src: SourceMotion, jmap: JointMap, default_rest: np.ndarray) -> Markers:
    """Markers of ``src`` (converted to W) for the SMPL-X body joints."""
    idx = {strip_prefix(n): i for i, n in enumerate(src.names)}
    missing = sorted(n for n in set(jmap.direct.values()) | set(jmap.spine) if n not in idx)
    if missing:
        raise InputFormatError(f"Skeleton style {jmap.style}: the motion lacks joints {', '.join(missing)}.")
    P = to_w(src.positions, src.up)
    T = len(P)
    M = np.full((T, J, 3), np.nan)
    for name, s in jmap.direct.items():
        M[:, _J[name]] = P[:, idx[s]]
    mid_hip = (M[:, _J["left_hip"]] + M[:, _J["right_hip"]]) / 2
    poly = np.concatenate(
        [mid_hip[:, None], P[:, [idx[s] for s in jmap.spine]], M[:, None, _J["head"]]], axis=1
    )
    M[:, [_J[n] for n in _SPINE_INNER]] = _along(poly, _spine_fractions(default_rest))
    spine_len = np.linalg.norm(np.diff(poly, axis=1), axis=-1).sum(axis=1)
    hand = {}
    for side, (mid, thumb) in jmap.hand.items():
        if mid in idx and thumb in idx:
            w = P[:, idx[jmap.direct[f"{side}_wrist"]]]
            hand[side] = (P[:, idx[mid]] - w, P[:, idx[thumb]] - w)
    eye = None
    if jmap.eyes and all(e in idx for e in jmap.eyes):
        eye = P[:, idx[jmap.eyes[0]]] - P[:, idx[jmap.eyes[1]]]
    return Markers(M, hand, eye, spine_len)


def fit_body_scale(markers: Markers, default_rest: np.ndarray) -> float:
    """Least-squares scale of the default skeleton to the source's bone lengths (median over frames)."""
    M = markers.joints
    num = den = 0.0
    for chain, w in _SCALE_CHAINS:
        idx = [_J[n] for n in chain]
        ls = float(np.nanmedian(np.linalg.norm(np.diff(M[:, idx], axis=1), axis=-1).sum(axis=1)))
        ld = float(np.linalg.norm(np.diff(default_rest[idx], axis=0), axis=-1).sum())
        num, den = num + w * ls * ld, den + w * ld * ld
    mid = (default_rest[_J["left_hip"]] + default_rest[_J["right_hip"]]) / 2
    chain = np.array([mid] + [default_rest[_J[n]] for n in _SPINE_INNER + ("head",)])
    ld = float(np.linalg.norm(np.diff(chain, axis=0), axis=-1).sum())
    ls = float(np.median(markers.spine_length))
    num, den = num + 1.0 * ls * ld, den + 1.0 * ld * ld
    scale = num / den
    if not (0.3 < scale < 3.0):
        raise InputFormatError(
            f"The source skeleton is {scale:.2f} x the default size: wrong length unit? "
            "Pass the file's unit (m, cm, mm, inch, cmu) to the loader."
        )
    return scale


# ---------------------------------------------------------------- the solve


def _hinge(M: np.ndarray, a: str, b: str, c: str) -> tuple[np.ndarray, np.ndarray]:
    """Bend-plane normal (T,3) of a-b-c and its weight (T,): full from ~20 degrees of bend."""
    u = M[:, _J[b]] - M[:, _J[a]]
    v = M[:, _J[c]] - M[:, _J[b]]
    n = np.cross(u, v)
    sin = np.linalg.norm(n, axis=-1) / np.maximum(
        np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12
    )
    return n, np.clip(3.0 * sin, 0.0, 1.0)


def two_bone_middle(
    root: np.ndarray, target: np.ndarray, pole: np.ndarray, a: float, b: float, fallback: np.ndarray
) -> np.ndarray:
    """Where the middle joint (knee, elbow) goes so that bones of lengths a, b from ``root`` reach
    ``target`` (T,3), bending toward the ``pole`` point (T,3) (the source's own knee/elbow);
    ``fallback`` (T,3) is the bend direction when the pole lies on the root-target line.
    Out of reach, the chain points straight at the target (and falls short)."""
    u_vec = target - root
    d = np.linalg.norm(u_vec, axis=-1)
    u = u_vec / np.maximum(d, 1e-12)[:, None]
    d = np.clip(d, abs(a - b) + 1e-6, a + b - 1e-6)
    p = pole - root
    p = p - _dot(p, u)[:, None] * u
    fb = fallback - _dot(fallback, u)[:, None] * u
    weak = np.linalg.norm(p, axis=-1) < 1e-3
    p = _unit(np.where(weak[:, None], fb, p))
    cos = np.clip((a * a + d * d - b * b) / (2.0 * a * d), -1.0, 1.0)
    return root + a * (cos[:, None] * u + np.sqrt(1.0 - cos * cos)[:, None] * p)


def hand_rest_vectors(default_rest: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per side the rest wrist -> middle-finger-base and wrist -> thumb-tip vectors (55-joint skeleton)."""
    if default_rest.shape[0] < 55:
        return {}
    out = {}
    for side in ("left", "right"):
        w = default_rest[_J[f"{side}_wrist"]]
        out[side] = (default_rest[_J[f"{side}_middle1"]] - w, default_rest[_J[f"{side}_thumb3"]] - w)
    return out


def solve_rotations(
    markers: Markers, rest: np.ndarray, hand_rest: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (T,22,3,3) and FK positions (T,22,3) of ``rest`` (22,3, scaled) following
    the markers; the pelvis sits on its marker. hand_rest (:func:`hand_rest_vectors`) lets the
    wrists follow the source hands; without it the wrists keep the forearm's rotation."""
    hand_rest = hand_rest or {}
    M = markers.joints
    T = len(M)
    off = rest_offsets(rest, PARENTS[:J])
    G = np.empty((T, J, 3, 3))
    pos = np.empty((T, J, 3))
    ex = np.array([1.0, 0.0, 0.0])

    kids = [_J["left_hip"], _J["right_hip"], _J["spine1"]]
    pos[:, 0] = M[:, 0]
    G[:, 0] = _kabsch(off[kids], M[:, kids] - M[:, :1], np.ones(3))
    x_pelvis = G[:, 0, :, 0]
    x_shoulders = _unit(M[:, _J["left_shoulder"]] - M[:, _J["right_shoulder"]])

    def place(j: int) -> None:
        p = PARENTS[j]
        pos[:, j] = pos[:, p] + _apply(G[:, p], off[j])

    def aim(j: int, child: str, hints=(), goal: np.ndarray | None = None) -> None:
        c = _J[child]
        goal = M[:, c] if goal is None else goal
        G[:, j] = _aim(G[:, PARENTS[j]], off[c], goal - pos[:, j], list(hints))

    def ik_middle(j: int, mid: str, end: str, fallback: np.ndarray) -> np.ndarray:
        """Two-bone IK: the middle joint's goal so that the chain from the retargeted j reaches
        the source's end joint (ankle, wrist) exactly whenever the bones are long enough."""
        m, e = _J[mid], _J[end]
        a, b = float(np.linalg.norm(off[m])), float(np.linalg.norm(off[e]))
        return two_bone_middle(pos[:, j], M[:, e], M[:, m], a, b, fallback)

    legs = {}
    for side in ("left", "right"):
        n, w = _hinge(M, f"{side}_hip", f"{side}_knee", f"{side}_ankle")
        foot_rest = off[_J[f"{side}_foot"]]
        foot = M[:, _J[f"{side}_foot"]] - M[:, _J[f"{side}_ankle"]]
        legs[side] = [(ex, n, w), (foot_rest, foot, 0.3)]
    arms = {}
    for side, axis in (("left", [0.0, -1.0, 0.0]), ("right", [0.0, 1.0, 0.0])):
        n, w = _hinge(M, f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist")
        arms[side] = [(np.array(axis), n, w)]

    for j in range(1, J):
        place(j)
        name = list(_J)[j]
        side = name.split("_")[0]
        if name.endswith("_hip"):
            forward = _apply(G[:, 0], np.array([0.0, 0.0, 1.0]))  # a straight leg bends forward
            knee = ik_middle(j, f"{side}_knee", f"{side}_ankle", forward)
            aim(j, f"{side}_knee", legs[side], goal=knee)
        elif name.endswith("_knee"):
            aim(j, f"{side}_ankle", legs[side])
        elif name.endswith("_ankle"):
            aim(j, f"{side}_foot")
        elif name.endswith("_foot"):
            G[:, j] = G[:, PARENTS[j]]
        elif name in ("spine1", "spine2"):
            f = 1.0 / 3.0 if name == "spine1" else 2.0 / 3.0
            x_blend = (1 - f) * x_pelvis + f * x_shoulders
            aim(j, "spine2" if name == "spine1" else "spine3", [(ex, x_blend, 1.0)])
        elif name == "spine3":
            # aim at the neck, twist to the shoulder line (the collars move the shoulders a
            # little on their own, so they only set the twist)
            aim(j, "neck", [(rest[_J["left_shoulder"]] - rest[_J["right_shoulder"]], x_shoulders, 1.0)])
        elif name == "neck":
            hints = [] if markers.eye_line is None else [(ex, markers.eye_line, 1.0)]
            aim(j, "head", hints)
        elif name == "head":
            parent = G[:, PARENTS[j]]
            if markers.eye_line is None:
                G[:, j] = parent
            else:
                G[:, j] = _swing(parent[:, :, 0], _unit(markers.eye_line)) @ parent
        elif name.endswith("_collar"):
            aim(j, f"{side}_shoulder")
        elif name.endswith("_shoulder"):
            back = _apply(G[:, 9], np.array([0.0, 0.0, -1.0]))  # a straight arm bends its elbow back
            elbow = ik_middle(j, f"{side}_elbow", f"{side}_wrist", back)
            aim(j, f"{side}_elbow", arms[side], goal=elbow)
        elif name.endswith("_elbow"):
            aim(j, f"{side}_wrist", arms[side])
        elif name.endswith("_wrist"):
            parent = G[:, PARENTS[j]]
            if side in markers.hand and side in hand_rest:
                mid, thumb = markers.hand[side]
                r_mid, r_thumb = hand_rest[side]
                G[:, j] = _aim(parent, r_mid, mid, [(r_thumb, thumb, 1.0)])
            else:
                G[:, j] = parent
    return G, pos


def contact_heights(positions_w: np.ndarray, rest: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the lowest foot joint's height above its rest height (m; soles on y = 0 in S)
    and whether that joint stands still (under 0.25 m/s: a foot on the floor).
    positions_w (T,22,3) with any constant vertical offset -> ((T,), (T,) bool)."""
    feet = list(FOOT_JOINTS)
    h = -positions_w[:, feet, 1] - rest[feet, 1]
    low = h.argmin(axis=1)
    v = np.linalg.norm(np.gradient(positions_w[:, feet], axis=0), axis=-1) * fps
    rows = np.arange(len(h))
    return h[rows, low], v[rows, low] < 0.25


def _lowest_foot_xz(positions_w: np.ndarray, rest: np.ndarray) -> np.ndarray:
    feet = list(FOOT_JOINTS)
    low = (-positions_w[:, feet, 1] - rest[feet, 1]).argmin(axis=1)
    return positions_w[:, feet][np.arange(len(low)), low][:, [0, 2]]


def fit_floor(
    positions_w: np.ndarray, rest: np.ndarray, fps: float, max_slope_deg: float = 3.0
) -> np.ndarray:
    """Floor height (m, up = -y_W) under the pelvis for each frame: (T,).

    The floor is where the feet stand still: a plane h = a x + b z + c fitted (trimmed least
    squares) to the lowest foot joint at the frames where it does not move, so that a capture
    floor that is slightly tilted, or a converted file that drifts a few cm up over a walk
    (cgspeed's 07_07), keeps the feet on it. A tilt above ``max_slope_deg`` is not a floor
    (stairs, a climb): then the floor is flat at the contacts' 10th percentile. With too few still
    frames (airborne or climbing clips) it is the 5th percentile of all frames' lowest foot.
    """
    h, still = contact_heights(positions_w, rest, fps)
    pelvis_xz = positions_w[:, 0, [0, 2]]
    if still.sum() < max(10, 0.1 * len(h)):
        return np.full(len(h), float(np.percentile(h, 5)))
    x = _lowest_foot_xz(positions_w, rest)[still]
    x = x - x.mean(axis=0)
    y = h[still]
    A = np.column_stack([x, np.ones(len(x))])
    keep = np.ones(len(y), bool)
    for _ in range(3):
        # ridge on the slopes: a walk along one line says nothing about the tilt across it
        n = keep.sum()
        reg = np.diag([0.25 * n, 0.25 * n, 0.0])
        coef = np.linalg.solve(A[keep].T @ A[keep] + reg, A[keep].T @ y[keep])
        r = y - A @ coef
        keep = np.abs(r - np.median(r[keep])) < max(0.02, 2.0 * np.std(r[keep]))
    slope = np.degrees(np.arctan(np.hypot(coef[0], coef[1])))
    if slope > max_slope_deg or keep.sum() < 10:
        return np.full(len(h), float(np.percentile(y, 10)))
    centre = _lowest_foot_xz(positions_w, rest)[still].mean(axis=0)
    return (pelvis_xz - centre) @ coef[:2] + coef[2]


def retarget(
    src: SourceMotion,
    default_rest: np.ndarray | None = None,
    jmap: JointMap | None = None,
    fps_out: float = NET_FPS,
    body_scale: float | None = None,
) -> RetargetResult:
    """Retarget one source motion onto the scaled default skeleton; see the module docstring.

    default_rest (55,3) or (22,3) in S (default: core.default_body.default_rest_joints()); jmap:
    the joint map (default: detected from the names); body_scale: force a scale instead of fitting.
    """
    if default_rest is None:
        default_rest = default_rest_joints()
    default_rest = np.asarray(default_rest, dtype=np.float64)
    if default_rest.shape[0] < J:
        raise InputFormatError(f"default_rest has {default_rest.shape[0]} joints; need 22 or 55.")
    if src.num_frames < 2:
        raise InputFormatError(f"{src.meta.get('path', 'motion')}: needs at least 2 frames.")

    if src.native_local_rot is not None:
        scale = 1.0 if body_scale is None else float(body_scale)
        rest = default_rest[:J] * scale
        local = np.asarray(src.native_local_rot, dtype=np.float64)
        G = None
        pelvis = to_w(src.positions[:, 0], src.up)
        g_all, pos = forward_kinematics(local, rest, pelvis)
        err = np.zeros(J)
    else:
        jmap = jmap or detect_style(src.names)
        markers = source_markers(src, jmap, default_rest)
        scale = fit_body_scale(markers, default_rest) if body_scale is None else float(body_scale)
        rest = default_rest[:J] * scale
        G, pos = solve_rotations(markers, rest, hand_rest_vectors(default_rest))
        local = local_from_global(G, PARENTS[:J])
        err = np.linalg.norm(pos - markers.joints, axis=-1).mean(axis=0)
        err[list(COLLARS)] = np.nan

    floor = fit_floor(pos, rest, src.fps)
    pos = pos + floor[:, None, None] * np.array([0.0, 1.0, 0.0])  # floor to y = 0
    pos[..., [0, 2]] -= pos[0, 0, [0, 2]]  # first pelvis over the origin
    pelvis_w = pos[:, 0]
    foot_h, still = contact_heights(pos, rest, src.fps)

    t_src = np.arange(src.num_frames) / src.fps
    t_dst = np.arange(0.0, t_src[-1] + 1e-9, 1.0 / fps_out)
    local_out = resample_rotations(local, t_src, t_dst)
    pelvis_out = resample_linear(pelvis_w, t_src, t_dst)
    meta = {
        "fps_source": float(src.fps),
        "frames_source": int(src.num_frames),
        "style": "smplx" if src.native_local_rot is not None else jmap.style,
        "floor_height_source": float(np.mean(floor)),
        "floor_tilt_m": float(np.ptp(floor)),
        "mean_joint_error_m": float(np.nanmean(err)),
        **{k: v for k, v in src.meta.items() if isinstance(v, (str, int, float))},
    }
    clip = Clip(local_out, pelvis_out, rest.copy(), scale, fps_out, meta)
    return RetargetResult(clip, err, foot_h, still)
