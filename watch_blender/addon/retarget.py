"""Retarget an imported SMPL-X armature's motion onto another rig, baked into a new action on it.

Thin by design: the maths is core.rig_maps (numpy). This module reads the source's F-curves
(quaternion and location channels, evaluated with numpy where all keys are linear), reads both
rigs' rest bones, and writes the target's action with addon.animation_keys.ActionWriter.

Two bake paths:
- 'FK' (fast): the target's pose follows Blender's bone rule with no constraints; everything is
  numpy, ~1 s per 10,000 frames.
- 'EVALUATED' (exact for constrained rigs): per frame, the mapped bones are set level by level and
  the depsgraph evaluated between levels, so bones that hang under constraint-driven bones (a
  generated Rigify rig's FK controls) get the rotation that the evaluated parents need.
'AUTO' picks EVALUATED when a mapped bone or one of its ancestors has an active constraint.
An IK constraint on a mapped bone that aims at a bone of the rig itself does not count: its goal
is keyed to follow the bone at the chain's end and its pole where Blender's IK keeps the chain's
turn, so the IK solves to the baked pose (the bake mutes it while it evaluates the rig).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import blender_pose, errors, geometry, keypoint_layout, progress, rig_maps, skeleton, soles
from .animation_keys import ActionWriter

MAP_PROPERTY = "watch_retarget_map"  # JSON {"map": name, "bones": {smplx_joint: target_bone}} on the target
CONTACT_PROPS = ("watch_contact_left_ankle", "watch_contact_left_foot", "watch_contact_right_ankle",
                 "watch_contact_right_foot")  # fmt: skip
CONTACT_JOINTS = ("left_ankle", "left_foot", "right_ankle", "right_foot")
METHODS = ("AUTO", "FK", "EVALUATED")
SOLE_SIDES = (("left_ankle", "left_foot"), ("right_ankle", "right_foot"))
DETACHED = "DETACHED_BONE"  # RetargetWarning.code: a mapped bone not under its SMPL-X parent's bone
IK_NOT_DRIVEN = "IK_NOT_DRIVEN"  # RetargetWarning.code: an IK goal or pole that the bake cannot key


@dataclass
class RetargetWarning:
    """Something the retarget did differently from the plain bake, for the caller to report."""

    code: str  # DETACHED, ...
    bone: str
    message: str

    def __str__(self) -> str:
        return self.message


@dataclass
class RetargetReport:
    """What a retarget did."""

    action: bpy.types.Action
    map_name: str
    bone_map: dict[str, str]
    scale: float
    method: str
    frame_start: int
    frame_end: int
    unmapped_joints: list[str] = field(default_factory=list)
    rig_settings: list[str] = field(default_factory=list)  # 'bone["prop"]' set from RIG_SETTINGS
    # EVALUATED: the bone whose parent follows the mapped bones least rigidly, and by how much (deg)
    calibration: tuple[str, float] = ("", 0.0)
    warnings: list[RetargetWarning] = field(default_factory=list)
    source_floor: float = 0.0  # world Z of the source's floor (measured from its planted frames)
    target_floor: float = 0.0  # world Z of the target's ground (its feet's lowest point at rest)
    floor_note: str = ""  # how the source's floor was found
    ik_targets: list[str] = field(default_factory=list)  # IK goal and pole bones keyed to follow the bake


# --- reading armatures -----------------------------------------------------------------------


def _split_matrix(obj) -> tuple[np.ndarray, np.ndarray, float]:
    """The object's world matrix as (rotation (3,3), full 4x4, uniform scale); non-uniform scale is refused."""
    M = np.array(obj.matrix_world, dtype=np.float64)
    s = np.linalg.norm(M[:3, :3], axis=0)
    if np.ptp(s) > 1e-4 * s.max():
        raise errors.InputFormatError(
            f"'{obj.name}' has a non-uniform scale {tuple(np.round(s, 4))}; apply the scale "
            "(Object > Apply > Scale) before retargeting."
        )
    return M[:3, :3] / s, M, float(s.mean())


@dataclass
class _Rig:
    names: list[str]
    parents: np.ndarray  # (K,)
    rest: np.ndarray  # (K,3,3) armature space
    heads: np.ndarray  # (K,3) armature space
    rot_world: np.ndarray  # (3,3) object rotation
    matrix_world: np.ndarray  # (4,4)

    @property
    def rest_world(self) -> np.ndarray:
        return self.rot_world @ self.rest

    @property
    def heads_world(self) -> np.ndarray:
        return self.heads @ self.matrix_world[:3, :3].T + self.matrix_world[:3, 3]


def _read_rig(obj, names: list[str] | None = None) -> _Rig:
    bones = obj.data.bones
    names = list(names) if names is not None else [b.name for b in bones]
    index = {n: k for k, n in enumerate(names)}
    parents = np.array([index.get(bones[n].parent.name, -1) if bones[n].parent else -1 for n in names])
    rest = np.array([np.array(bones[n].matrix_local, dtype=np.float64)[:3, :3] for n in names])
    rest /= np.linalg.norm(rest, axis=1, keepdims=True)  # bones are unit frames; guard against scaled rests
    heads = np.array([np.array(bones[n].head_local, dtype=np.float64) for n in names])
    R, M, _ = _split_matrix(obj)
    return _Rig(names, parents, rest, heads, R, M)


def _needed_bones(obj, mapped: list[str]) -> list[str]:
    """The mapped bones and all their ancestors, in the armature's order (parents first)."""
    keep = set()
    for n in mapped:
        b = obj.data.bones[n]
        while b is not None and b.name not in keep:
            keep.add(b.name)
            b = b.parent
    return [b.name for b in obj.data.bones if b.name in keep]


def _action_fcurves(id_data):
    """The F-curves of the ID's active action for its slot (4.4+/5.0), or the legacy action.fcurves."""
    anim = id_data.animation_data
    action = anim.action if anim else None
    if action is None:
        return None
    if hasattr(action, "layers") and getattr(anim, "action_slot", None) is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, anim.action_slot)
        return bag.fcurves if bag is not None else []
    return getattr(action, "fcurves", [])


def _sample_fcurve(fc, frames: np.ndarray) -> np.ndarray:
    n = len(fc.keyframe_points)
    if n == 0:
        return np.full(len(frames), np.nan)
    co = np.empty(2 * n, dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    interp = np.empty(n, dtype=np.int32)
    fc.keyframe_points.foreach_get("interpolation", interp)
    linear = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    if (n == 1 or np.all(interp[:-1] == linear)) and not len(fc.modifiers):
        return np.interp(frames, co[0::2].astype(np.float64), co[1::2].astype(np.float64))
    return np.array([fc.evaluate(float(f)) for f in frames])


def _channels(obj) -> dict[tuple[str, int], np.ndarray]:
    fcs = _action_fcurves(obj)
    return {} if fcs is None else {(fc.data_path, fc.array_index): fc for fc in fcs}


def _channel(curves, path: str, index: int, frames: np.ndarray, default: float) -> np.ndarray:
    fc = curves.get((path, index))
    return np.full(len(frames), default) if fc is None else _sample_fcurve(fc, frames)


def _bone_path(name: str, prop: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(name)}"].{prop}'


def read_source_motion(source, frames: np.ndarray) -> tuple[_Rig, np.ndarray, np.ndarray]:
    """The source SMPL-X armature's posed bones in world: (rig, rotations (T,J,3,3), heads (T,J,3)).

    Rows follow core.skeleton.JOINT_NAMES. Reads the action's F-curves (quaternion rotation and
    location of every bone, 'root' included) and evaluates the pose with core.rig_maps.blender_fk.
    """
    missing = [n for n in skeleton.JOINT_NAMES[: skeleton.NUM_BODY_JOINTS] if n not in source.data.bones]
    if missing:
        raise errors.InputFormatError(
            f"'{source.name}' is not a SMPL-X armature (no bones {', '.join(missing[:4])}...); choose the "
            "armature that the WATCH import made as the source."
        )
    names = _needed_bones(source, [n for n in skeleton.JOINT_NAMES if n in source.data.bones])
    rig = _read_rig(source, names)
    curves = _channels(source)
    T, K = len(frames), len(names)
    quat = np.zeros((T, K, 4))
    loc = np.zeros((T, K, 3))
    for k, n in enumerate(names):
        pb = source.pose.bones[n]
        if pb.rotation_mode != "QUATERNION":
            raise errors.InputFormatError(
                f"Source bone '{n}' uses {pb.rotation_mode} rotation; the WATCH armature uses quaternions. "
                "Re-import the motion, or set the bone back to Quaternion."
            )
        cur_q, cur_l = tuple(pb.rotation_quaternion), tuple(pb.location)
        for i in range(4):
            quat[:, k, i] = _channel(curves, _bone_path(n, "rotation_quaternion"), i, frames, cur_q[i])
        for i in range(3):
            loc[:, k, i] = _channel(curves, _bone_path(n, "location"), i, frames, cur_l[i])
    posed, heads = rig_maps.blender_fk(quat, loc, rig.rest, rig.heads, rig.parents)
    rows = [names.index(n) for n in skeleton.JOINT_NAMES if n in names]
    M = rig.matrix_world
    posed_w = rig.rot_world @ posed[:, rows]
    heads_w = heads[:, rows] @ M[:3, :3].T + M[:3, 3]
    src = _read_rig(source, [n for n in skeleton.JOINT_NAMES if n in names])
    return src, posed_w, heads_w


def read_contacts(source, frames: np.ndarray) -> np.ndarray:
    """(T, 4) P(static) of left_ankle, left_foot, right_ankle, right_foot from the source's properties."""
    curves = _channels(source)
    out = []
    for prop in CONTACT_PROPS:
        fc = curves.get((f'["{prop}"]', 0))
        if fc is None:
            if prop not in source:
                raise errors.InputFormatError(
                    f"'{source.name}' has no '{prop}' property; foot locking needs the contact channels that "
                    "a WATCH import writes. Turn foot locking off, or retarget from a WATCH armature."
                )
            out.append(np.full(len(frames), float(source[prop])))
        else:
            out.append(_sample_fcurve(fc, frames))
    return np.stack(out, axis=-1)


# --- maps -------------------------------------------------------------------------------------


def stored_map(target) -> dict[str, str] | None:
    """The bone map stored on the target by an earlier retarget (or edited by the user), or None."""
    raw = target.get(MAP_PROPERTY)
    if raw is None:
        return None
    try:
        data = json.loads(raw)
        bones = data["bones"] if isinstance(data, dict) and "bones" in data else data
        return {str(k): str(v) for k, v in bones.items()}
    except (TypeError, ValueError, AttributeError, KeyError) as e:
        raise errors.InputFormatError(
            f"The '{MAP_PROPERTY}' property of '{target.name}' is not a JSON bone map ({e}); write it as "
            '{"bones": {"pelvis": "Hips", ...}} or delete it.'
        ) from e


def choose_map(target, bone_map: str | dict | None) -> tuple[str, dict[str, str]]:
    """(map name, resolved map) for 'AUTO'/None, a built-in name, 'STORED', or an explicit dict."""
    names = [b.name for b in target.data.bones]
    if isinstance(bone_map, dict):
        name, raw = "custom", bone_map
    elif bone_map in (None, "", "AUTO"):
        name, score = rig_maps.detect_rig(names)
        if score < 0.5:
            raise errors.InputFormatError(
                f"'{target.name}' does not look like any built-in rig (best: '{name or 'none'}', "
                f"{score:.0%} of the body bones found); pick a map, or store your own in the "
                f"'{MAP_PROPERTY}' property."
            )
        raw = rig_maps.BUILTIN_MAPS[name]
    elif bone_map == "STORED":
        raw = stored_map(target)
        if raw is None:
            raise errors.InputFormatError(
                f"'{target.name}' has no stored bone map ('{MAP_PROPERTY}'); retarget once with a built-in "
                "map (it stores what it used), edit that, then choose Stored."
            )
        name = "stored"
    elif bone_map in rig_maps.BUILTIN_MAPS:
        name, raw = bone_map, rig_maps.BUILTIN_MAPS[bone_map]
    else:
        raise errors.InputFormatError(
            f"Unknown bone map '{bone_map}'; use AUTO, STORED or one of {', '.join(rig_maps.BUILTIN_MAPS)}."
        )
    resolved = rig_maps.resolve_map(raw, names)
    rig_maps.check_map(resolved)
    return name, resolved


# --- baking -----------------------------------------------------------------------------------


def _has_constraints(obj, names: list[str], keyed: set[tuple[str, str]] = frozenset()) -> bool:
    """Whether a bone of names has an active constraint, other than the IK constraints in keyed
    ((bone, constraint name): their goals are keyed, so they solve to the FK pose)."""
    return any(
        c.enabled and c.influence > 0 and (n, c.name) not in keyed
        for n in names
        for c in obj.pose.bones[n].constraints
    )


# --- IK constraints ---------------------------------------------------------------------------


@dataclass
class _IKDrive:
    """An IK constraint on a mapped bone whose goal (and pole) bones the bake keys, so that Blender's
    IK solves the chain into the retargeted pose instead of pulling it to where the goal rests."""

    constraint: object  # the bpy IK constraint, muted while the bake evaluates the rig
    owner: str  # the bone with the constraint (a shin)
    goal: str  # its subtarget, keyed to move with `follow` as it sits at rest
    follow: str  # the mapped bone at the chain's end (the foot for a shin's IK; else the owner)
    pole: str  # its pole subtarget ('' without one, or where it cannot be keyed)
    top: str  # the chain's first bone, which the pole turns
    pole_angle: float
    use_tail: bool


def _ik_drives(target, resolved: dict[str, str]) -> tuple[list[_IKDrive], list[RetargetWarning]]:
    """The IK constraints on mapped bones that aim at a bone of the target itself, with the bones
    the bake keys for them; IK_NOT_DRIVEN warnings where a goal or pole cannot be keyed."""
    joint_of = {b: j for j, b in resolved.items() if j != rig_maps.ROOT_MOTION_KEY}
    bones = target.data.bones
    drives, warns, taken = [], [], set()
    for owner, joint in joint_of.items():
        for c in target.pose.bones[owner].constraints:
            if not (c.type == "IK" and c.enabled and c.influence > 0 and c.target == target):
                continue
            goal = c.subtarget
            if goal not in bones or goal in joint_of:
                continue  # no bone, or a mapped one: the bake already puts it where the chain ends
            above = {owner, *(b.name for b in bones[owner].parent_recursive)}
            chain = _ik_chain(bones[owner], c.chain_count)
            why = _unkeyable(bones, goal, joint_of, above, chain, taken)
            if why:
                warns.append(RetargetWarning(IK_NOT_DRIVEN, owner, (
                    f"The IK constraint '{c.name}' of '{owner}' aims at '{goal}', but {why}; it is not keyed, "
                    f"so the IK may pull the chain off the motion: mute the constraint or key '{goal}'.")))  # fmt: skip
                continue
            pole = c.pole_subtarget if c.pole_target == target and c.pole_subtarget in bones else ""
            why = _unkeyable(bones, pole, joint_of, above, chain, taken | {goal}) if pole else ""
            if why:
                warns.append(RetargetWarning(IK_NOT_DRIVEN, owner, (
                    f"The pole '{pole}' of the IK constraint '{c.name}' of '{owner}' is not keyed ({why}): "
                    "the chain may turn about its axis.")))  # fmt: skip
                pole = ""
            end = rig_maps.segment_end(joint, joint_of.values())
            follow = resolved[end] if end is not None else owner
            top = chain[-1]
            drives.append(_IKDrive(c, owner, goal, follow, pole, top, float(c.pole_angle), bool(c.use_tail)))
            taken.update(n for n in (goal, pole) if n)
    return drives, warns


def _unkeyable(bones, name: str, joint_of, above: set[str], chain: list[str], taken: set[str]) -> str:
    """Why the bake cannot key bone name as an IK goal or pole ('' when it can): it is mapped,
    carries the chain, hangs under the chain the IK moves, is keyed for another IK, or is connected."""
    b = bones[name]
    if name in joint_of:
        return "it is a mapped bone"
    if name in above:
        return "it carries the chain itself"
    if set(chain) & {p.name for p in b.parent_recursive}:
        return "it hangs under the chain that the IK moves"
    if name in taken:
        return "another IK aims at it too"
    if b.use_connect:
        return f"it is connected to '{b.parent.name}', so its location cannot be keyed"
    return ""


def _ik_chain(bone, chain_count: int) -> list[str]:
    """The bones an IK of chain_count bones on bone moves (0: up to the root), bone first."""
    out = [bone.name]
    while bone.parent is not None and (chain_count == 0 or len(out) < chain_count):
        bone = bone.parent
        out.append(bone.name)
    return out


def _drive_goal_rotations(rig, W_arm: np.ndarray, mapped: np.ndarray, drives: list[_IKDrive]) -> np.ndarray:
    """Give each IK goal the world rotation (in W_arm, in place) of the bone it follows, held as
    at rest: ``W_goal = W_follow R_follow^T R_goal``. -> (K,) bool: the bones whose rotation is keyed."""
    index = {n: k for k, n in enumerate(rig.names)}
    driven = mapped.copy()
    for d in drives:
        g, f = index[d.goal], index[d.follow]
        W_arm[:, g] = W_arm[:, f] @ (rig.rest[f].T @ rig.rest[g])
        driven[g] = True
    return driven


def _follow_place(rig, k: int, m: int):
    """A placement: bone k's head goes where bone m carries the point at k's rest head."""
    off = rig.rest[m].T @ (rig.heads[k] - rig.heads[m])
    return lambda posed, heads: heads[:, m] + posed[:, m] @ off


def _ik_placements(target, rig, drives: list[_IKDrive]) -> list:
    """[(bone, placement)]: every keyed IK goal follows its bone; every keyed pole goes where
    Blender's IK turns the chain as the FK pose has it (core.rig_maps.ik_pole_positions)."""
    index = {n: k for k, n in enumerate(rig.names)}
    out = [(index[d.goal], _follow_place(rig, index[d.goal], index[d.follow])) for d in drives]
    for d in drives:
        if d.pole:
            out.append((index[d.pole], _pole_place(target, rig, d, index)))
    return out


def _pole_place(target, rig, d: _IKDrive, index: dict[str, int]):
    top, owner, pole = index[d.top], index[d.owner], index[d.pole]
    end = np.array([0.0, target.data.bones[d.owner].length if d.use_tail else 0.0, 0.0])
    mid = 0.5 * (rig.heads[top] + rig.heads[owner] + rig.rest[owner] @ end)
    distance = float(np.linalg.norm(rig.heads[pole] - mid)) or float(np.linalg.norm(rig.heads[owner] - mid))

    def place(posed, heads):
        goal = heads[:, owner] + posed[:, owner] @ end
        return rig_maps.ik_pole_positions(heads[:, top], posed[:, top], goal, d.pole_angle, distance)

    return place


def _apply_rig_settings(target) -> dict[tuple[str, str], float]:
    """Set core.rig_maps.RIG_SETTINGS where the rig has them (Rigify limbs follow their IK chains by
    default; the FK controls we bake drive them at IK_FK = 1). -> {(bone, prop): previous value}."""
    changed = {}
    for pb in target.pose.bones:
        for prop, value in rig_maps.RIG_SETTINGS.items():
            if prop in pb.keys() and pb[prop] != value:
                changed[(pb.name, prop)] = float(pb[prop])
                pb[prop] = value
    return changed


_CALIBRATION_POSES = 3  # random poses (besides rest) at which a constrained rig's response is measured
_CALIBRATION_ANGLE = 0.6  # radians: the largest turn of a mapped bone in a calibration pose


def _calibrate(target, rig, mapped: np.ndarray, motion_k: int, extra=(), seed: int = 0):
    """How each mapped bone's parent moves with the mapped bones, measured on Blender's evaluation.

    In a constrained rig a control's parent may not follow the nearest mapped ancestor (a Rigify
    arm control hangs under a bone that copies the shoulder control). For every mapped bone k this
    finds the mapped bone m (or the motion bone, or nothing: -1) to which k's parent is rigidly
    attached, ``rot(P_parent_k) = rot(P_m) X_k``, from the rest pose and a few random poses.
    -> (effective parent (K,), X (K,3,3), residual (K,) radians: how far from rigid the fit is,
    (pose matrices of the rig's bones (S,K,4,4) and of the bones named in extra (S,E,4,4)) in the
    sampled poses).
    """
    rng = np.random.default_rng(seed)
    K = len(rig.names)
    pbs = [target.pose.bones[n] for n in rig.names]
    cand = [k for k in range(K) if mapped[k] or k == motion_k]
    poses = [np.tile([1.0, 0.0, 0.0, 0.0], (K, 1))]
    for _ in range(_CALIBRATION_POSES):
        aa = rng.normal(size=(K, 3))
        aa *= (rng.uniform(0.2, 1.0, (K, 1)) * _CALIBRATION_ANGLE) / np.linalg.norm(aa, axis=1, keepdims=True)
        poses.append(geometry.matrix_to_quat(geometry.axis_angle_to_matrix(aa)))
    own, par, own4, extra4 = [], [], [], []
    extra_pbs = [target.pose.bones[n] for n in extra]
    for q in poses:
        for k in range(K):
            _set_rotation(pbs[k], q[k] if mapped[k] else np.array([1.0, 0.0, 0.0, 0.0]))
            pbs[k].location = (0.0, 0.0, 0.0)
        bpy.context.view_layer.update()
        own.append([_rotation(pbs[k].matrix) for k in range(K)])
        par.append([_rotation(pbs[k].parent.matrix) if pbs[k].parent else np.eye(3) for k in range(K)])
        own4.append([np.array(pb.matrix, dtype=np.float64) for pb in pbs])
        extra4.append([np.array(pb.matrix, dtype=np.float64) for pb in extra_pbs] or np.zeros((0, 4, 4)))
    own, par = np.array(own), np.array(par)  # (S, K, 3, 3)
    eff = np.full(K, -1, dtype=np.int64)
    X = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    resid = np.zeros(K)
    for k in np.flatnonzero(mapped):
        if pbs[k].parent is None:
            continue
        best = (np.inf, -1, np.eye(3))
        for m in [-1, *[c for c in cand if c != k]]:
            rel = par[:, k] if m < 0 else np.swapaxes(own[:, m], -1, -2) @ par[:, k]
            r = float(geometry.rotation_angle(np.swapaxes(rel[0], -1, -2) @ rel).max())
            if r < best[0] - 1e-6:
                best = (r, m, rel[0])
        resid[k], eff[k], X[k] = best
    for k in range(K):
        _set_rotation(pbs[k], np.array([1.0, 0.0, 0.0, 0.0]))
        pbs[k].location = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    return eff, X, resid, (np.array(own4), np.array(extra4))


def _foot_region(target, rig, joint_rows) -> list[str]:
    """The armature's bones with a head within half a leg of an ankle bone's head (at rest)."""
    reach = 0.5 * rig_maps.leg_length(rig.heads, joint_rows)
    ankles = [rig.heads[joint_rows[a]] for a, _ in SOLE_SIDES if a in joint_rows]
    return [
        b.name
        for b in target.data.bones
        if any(np.linalg.norm(np.array(b.head_local) - h) <= reach for h in ankles)
    ]


def _foot_followers(target, rig, joint_rows, own4, region: list[str], region4) -> dict[str, int]:
    """{bone: rig row}: the bones of region that the calibration saw move rigidly with an ankle or
    toe bone (core.rig_maps.rigid_followers), each with the bone it moves with."""
    drivers = [joint_rows[j] for j in CONTACT_JOINTS if j in joint_rows]
    if not drivers or not region:
        return {}

    def rest(names):
        return np.array([np.array(target.data.bones[n].matrix_local, dtype=np.float64) for n in names])

    tol = 1e-4 * rig_maps.leg_length(rig.heads, joint_rows)
    best = rig_maps.rigid_followers(
        own4[:, drivers], rest([rig.names[k] for k in drivers]), region4, rest(region), tol_pos=tol
    )
    return {n: drivers[i] for n, i in zip(region, best, strict=True) if i >= 0}


def _set_rotation(pb, q: np.ndarray) -> None:
    """Pose a bone by a w-first quaternion in whatever rotation mode it uses."""
    from mathutils import Quaternion

    if pb.rotation_mode == "QUATERNION":
        pb.rotation_quaternion = q.tolist()
    elif pb.rotation_mode == "AXIS_ANGLE":
        axis, angle = Quaternion(q.tolist()).to_axis_angle()
        pb.rotation_axis_angle = (angle, *axis)
    else:
        pb.rotation_euler = Quaternion(q.tolist()).to_euler(pb.rotation_mode)


def _rotation(matrix) -> np.ndarray:
    M = np.array(matrix, dtype=np.float64)[:3, :3]
    return M / np.linalg.norm(M, axis=0)


def _calibrated_quaternions(target, rig, W_arm, mapped, motion_k, eff, X) -> np.ndarray:
    """Pose quaternions (T,K,4) from the calibrated parents: ``rot(P_parent_k) = W_m X_k``."""
    T, K = W_arm.shape[:2]
    q = np.zeros((T, K, 4))
    q[..., 0] = 1.0
    for k in np.flatnonzero(mapped):
        pb = target.pose.bones[rig.names[k]]
        if pb.parent is None:
            base = np.broadcast_to(rig.rest[k], (T, 3, 3))
        else:
            Rp = _rotation(target.data.bones[pb.parent.name].matrix_local)
            m = eff[k]
            parent_rot = (
                X[k] if m < 0 else (rig.rest[m] if m == motion_k and not mapped[m] else W_arm[:, m]) @ X[k]
            )
            base = parent_rot @ (Rp.T @ rig.rest[k])
        q[:, k] = geometry.matrix_to_quat(np.swapaxes(base, -1, -2) @ W_arm[:, k])
    return geometry.quat_continuous(q, axis=0)


def _location_channel(head_arm: np.ndarray, rig, k: int, parent_pose: np.ndarray | None) -> np.ndarray:
    """Bone k's location (T,3) that puts its head on head_arm (T,3) (armature space).

    ``head = P_p Rest_p^-1 (h + R loc)``; parent_pose is the parent's pose matrix, (4,4) when the
    bake holds it still or (T,4,4) per frame (None: the parent at rest, or no parent).
    """
    h, R = rig.heads[k], rig.rest[k]
    p = rig.parents[k]
    if p < 0 or parent_pose is None:
        return (head_arm - h) @ R
    Rest_p = np.eye(4)
    Rest_p[:3, :3], Rest_p[:3, 3] = rig.rest[p], rig.heads[p]
    A = Rest_p @ np.linalg.inv(parent_pose)
    local = np.einsum("...ab,...b->...a", A[..., :3, :3], head_arm) + A[..., :3, 3]
    return (local - h) @ R


def _fk_pose(rig, quats, motion_head_arm, motion_k, motion_parent, placed, passes: int = 1):
    """The target posed by the FK model: (locations (T,K,3), rotations (T,K,3,3), heads (T,K,3)).

    The motion bone's head goes to motion_head_arm (T,3); each placed bone k gets the location
    that puts its head at ``place(posed, heads)`` (T,3): a detached bone (hung elsewhere than under
    m, its SMPL-X parent's bone) where m's chain carries it, ``head_m + rot(P_m) R_m^T (h_k -
    h_m)``, so it is driven in the world; an IK goal with its foot, a pole beside its chain.
    Placements can move each other (a goal that carries the foot it follows): ``passes`` rounds.
    """
    T, K = quats.shape[:2]
    locs = np.zeros((T, K, 3))
    locs[:, motion_k] = _location_channel(motion_head_arm, rig, motion_k, motion_parent)
    posed, heads = rig_maps.blender_fk(quats, locs, rig.rest, rig.heads, rig.parents)
    for _ in range(passes):
        before = locs.copy()
        for k, place in placed:
            p = rig.parents[k]
            P = None
            if p >= 0:
                P = np.broadcast_to(np.eye(4), (T, 4, 4)).copy()
                P[:, :3, :3], P[:, :3, 3] = posed[:, p], heads[:, p]
            locs[:, k] = _location_channel(place(posed, heads), rig, k, P)
            posed, heads = rig_maps.blender_fk(quats, locs, rig.rest, rig.heads, rig.parents)
        if np.abs(locs - before).max(initial=0.0) < 1e-9:
            break
    return locs, posed, heads


def _detached_warning(target, rig, source_index, k, m, keyed_goals: set[str]) -> RetargetWarning:
    joint, parent_joint = skeleton.JOINT_NAMES[source_index[k]], skeleton.JOINT_NAMES[source_index[m]]
    bone = target.data.bones[rig.names[k]]
    parent = bone.parent.name if bone.parent else "no parent"
    msg = (
        f"'{bone.name}' ({joint}) is not under '{rig.names[m]}' ({parent_joint}) but under '{parent}'; "
        "it is driven in world space (its location keyed to follow the chain)"
    )
    ik = _ik_target(target, rig.names[m])
    if ik == bone.name:
        msg += f"; the IK of '{rig.names[m]}' aims at it, so it reaches it there"
    elif ik:
        msg += f"; the rig's IK target '{ik}' is {'keyed to follow it' if ik in keyed_goals else 'not keyed'}"
    if bone.use_connect:
        msg += f", but it is connected to '{parent}' so it cannot move: disconnect it"
    return RetargetWarning(DETACHED, bone.name, msg + ".")


def _ik_target(target, bone_name: str) -> str:
    """The subtarget bone of an IK constraint on the bone (or '')."""
    for c in target.pose.bones[bone_name].constraints:
        if c.type == "IK" and c.target == target and c.subtarget:
            return c.subtarget
    return ""


def _lowest_world_z(rig, posed, heads, points, bones) -> np.ndarray:
    """(T,) the lowest world height of the points (P,3 armature space) attached to bones (P,)."""
    p = rig_maps.attached_points(posed, heads, rig.rest, rig.heads, points, bones)
    M = rig.matrix_world
    return (p @ M[2, :3] + M[2, 3]).min(axis=1)


def _source_lowest_sole(source, rot55, heads55, rest55, rhead55) -> np.ndarray:
    """(T,) the world height of the source's lowest sole point (core.soles: heels and toes, the
    keypoints lowered by their rest height above the sole), as the WATCH floor is defined."""
    M = np.array(source.matrix_world, dtype=np.float64)
    sigma = float(np.linalg.norm(M[:3, 0]))
    R_s = M[:3, :3] / sigma
    body = float(source.get("watch_body_scale", 1.0))
    kp = np.asarray(soles.SOLE_KEYPOINTS)
    par = keypoint_layout.KEYPOINT_PARENT[kp]
    off = keypoint_layout.KEYPOINT_OFFSET[kp]  # S, at rest
    rel = sigma * body * off @ (R_s @ blender_pose.REST_TO_B).T  # (4,3) world, at rest
    D = rot55[:, par] @ np.swapaxes(rest55[par], -1, -2)  # (T,4,3,3) world turn from rest
    pts = heads55[:, par] + np.einsum("tpab,pb->tpa", D, rel)
    drop = sigma * body * soles.rest_sole_heights() * R_s[2, 2]
    return (pts[..., 2] - drop).min(axis=1)


def _planted_frames(source, frames: np.ndarray) -> np.ndarray | None:
    """(T,) bool: a foot of the source in contact (watch_contact_* > 0.5), or None without them."""
    try:
        return (read_contacts(source, frames) > 0.5).any(axis=1)
    except errors.InputFormatError:
        return None


def _foot_descendants(target, rig, joint_rows) -> dict[str, int]:
    """{bone: row}: the ankle and toe bones and the bones under them near the foot, each with its
    nearest bone in the bake."""
    index = {n: k for k, n in enumerate(rig.names)}
    reach = 0.5 * rig_maps.leg_length(rig.heads, joint_rows)
    out = {}
    for ankle, toe in SOLE_SIDES:
        if ankle not in joint_rows:
            continue
        a = target.data.bones[rig.names[joint_rows[ankle]]]
        h0 = np.array(a.head_local)
        tops = [a] + ([target.data.bones[rig.names[joint_rows[toe]]]] if toe in joint_rows else [])
        for b in (b for top in tops for b in [top, *top.children_recursive]):
            if b.name in out or np.linalg.norm(np.array(b.head_local) - h0) > reach:
                continue
            anc = b
            while anc.name not in index:
                anc = anc.parent
            out[b.name] = index[anc.name]
    return out


def _target_sole_points(target, rig, joint_rows, followers: dict[str, int] | None = None):
    """The target's sole points: the heads and tails of the bones that make its feet, and a heel
    under each ankle on the ground, each attached to the bone of the bake that carries it;
    -> (points (P,3) armature space, bones (P,), ground: world Z of the lowest at rest).

    followers {bone: row}: for a constrained rig, the bones near the feet that the calibration saw
    move rigidly with the ankle and toe bones (a generated Rigify rig's ORG foot, toe and heel: the
    FK controls alone lack the heel); None: the ankle and toe bones and the bones under them."""
    attach = _foot_descendants(target, rig, joint_rows) if followers is None else followers
    M = rig.matrix_world
    pts, bones = [], []
    for n, k in attach.items():
        b = target.data.bones[n]
        for q in (b.head_local, b.tail_local):
            pts.append(np.array(q, dtype=np.float64))
            bones.append(k)
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), float(M[2, 3])
    pts, bones = np.array(pts), np.array(bones, dtype=np.int64)
    margin = 1e-3 * rig_maps.leg_length(rig.heads, joint_rows)
    for ankle, toe in SOLE_SIDES:  # what lies in front of the ball of the foot bends with the toes
        if ankle in joint_rows and toe in joint_rows:
            a, t = joint_rows[ankle], joint_rows[toe]
            ahead = (bones == a) & rig_maps.in_front_of_ball(pts, rig.heads[a], rig.heads[t], margin)
            bones[ahead] = t
    world = pts @ M[:3, :3].T + M[:3, 3]
    ground = float(world[:, 2].min())
    M_inv = np.linalg.inv(M)
    heels, heel_bones = [], []
    for ankle, _ in SOLE_SIDES:
        if ankle in joint_rows:
            k = joint_rows[ankle]
            w = rig.heads_world[k].copy()
            w[2] = ground
            heels.append(w @ M_inv[:3, :3].T + M_inv[:3, 3])
            heel_bones.append(k)
    return np.vstack([pts, heels]), np.concatenate([bones, heel_bones]).astype(np.int64), ground


def retarget(
    source,
    target,
    *,
    bone_map: str | dict | None = "AUTO",
    frame_start: int | None = None,
    frame_end: int | None = None,
    foot_lock: bool = False,
    method: str = "AUTO",
    action_name: str | None = None,
    legacy_actions: bool | None = None,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
) -> RetargetReport:
    """Bake the source SMPL-X armature's motion onto ``target`` as a new action (assigned to it).

    bone_map: 'AUTO' (detect), a key of core.rig_maps.BUILTIN_MAPS, 'STORED' (the target's
    ``watch_retarget_map`` property) or a dict {smplx_joint: bone}. The frame range defaults to the
    scene's. foot_lock pins ankles and toes during the source's contact spans (watch_contact_*).
    method: 'AUTO', 'FK' or 'EVALUATED' (module docstring). The map used is stored on the target
    as JSON. On any error the target keeps its previous action and pose.
    """
    check = cancel.check if cancel is not None else (lambda: None)
    if source is None or target is None or source.type != "ARMATURE" or target.type != "ARMATURE":
        raise errors.InputFormatError("Retargeting needs a source and a target armature object.")
    if source == target:
        raise errors.InputFormatError("The source and the target are the same armature; pick another target.")
    if method not in METHODS:
        raise errors.InputFormatError(f"Unknown method '{method}'; use one of {', '.join(METHODS)}.")
    scene = bpy.context.scene
    f0 = scene.frame_start if frame_start is None else int(frame_start)
    f1 = scene.frame_end if frame_end is None else int(frame_end)
    if f1 < f0:
        raise errors.InputFormatError(f"The frame range {f0}..{f1} is empty; give frame_end >= frame_start.")
    frames = np.arange(f0, f1 + 1, dtype=np.float64)
    progress_fn("retarget", 0.0)

    map_name, resolved = choose_map(target, bone_map)
    src, src_rot, src_heads = read_source_motion(source, frames)
    contacts = read_contacts(source, frames) if foot_lock else None
    check()
    progress_fn("retarget", 0.1)

    drives, ik_warnings = _ik_drives(target, resolved)
    ik_bones = [n for d in drives for n in (d.goal, d.pole) if n]
    rig = _read_rig(target, _needed_bones(target, list(resolved.values()) + ik_bones))
    source_index = rig_maps.map_indices(resolved, rig.names)
    mapped = source_index >= 0
    lacking = [j for j in resolved if j != rig_maps.ROOT_MOTION_KEY and j not in src.names]
    if lacking:
        raise errors.InputFormatError(
            f"The source armature lacks the joints {lacking} that the bone map names."
        )
    rot55, heads55, rest55, rhead55 = _scatter_source(src, src_rot, src_heads)

    C = rig_maps.rest_alignment(rhead55, rig.heads_world, rig.parents, source_index)
    W_world = rig_maps.retarget_rotations(rot55, rest55, rig.rest_world, source_index, C)
    W_arm = rig.rot_world.T @ W_world
    # IK goals turn with the bones they follow; `driven` = the bones whose rotation the bake keys
    driven = _drive_goal_rotations(rig, W_arm, mapped, drives)
    check()

    pelvis_k = int(np.flatnonzero(source_index == skeleton.JOINT_INDEX["pelvis"])[0])
    motion_k = rig.names.index(resolved.get(rig_maps.ROOT_MOTION_KEY, rig.names[pelvis_k]))
    if not _is_ancestor(rig.parents, motion_k, pelvis_k) or (motion_k != pelvis_k and mapped[motion_k]):
        raise errors.InputFormatError(
            f"The root-motion bone '{rig.names[motion_k]}' must be the pelvis bone '{rig.names[pelvis_k]}' "
            "or an unmapped ancestor of it; fix the map's 'root_motion' entry."
        )
    joint_rows = {skeleton.JOINT_NAMES[j]: k for k, j in enumerate(source_index) if j >= 0}
    scale = rig_maps.leg_length(rig.heads_world, joint_rows) / rig_maps.leg_length(
        rhead55, skeleton.JOINT_INDEX
    )
    # the source's floor, measured over its planted frames (the target's comes from its feet at rest)
    source_low = _source_lowest_sole(source, rot55, heads55, rest55, rhead55)
    planted = _planted_frames(source, frames)
    g_s, floor_note = rig_maps.measure_floor(source_low, planted, snap_to=float(src.matrix_world[2, 3]))

    def root_heads(lift=None):
        return rig_maps.root_locations(
            rig_maps.hip_centre(heads55, skeleton.JOINT_INDEX),
            rig_maps.hip_centre(rhead55, skeleton.JOINT_INDEX),
            rig_maps.hip_centre(rig.heads_world, joint_rows),
            scale,
            W_world[:, pelvis_k],
            rig.rest_world[pelvis_k],
            rig.heads_world[pelvis_k],
            motion_bone_head=rig.heads_world[motion_k] if motion_k != pelvis_k else None,
            floors=(g_s, g_t),  # g_t: the target's ground, found in the bake below
            lift=lift,
        )

    M_inv = np.linalg.inv(rig.matrix_world)

    def to_arm(p):
        return p @ M_inv[:3, :3].T + M_inv[:3, 3]

    keyed_ik = {(d.owner, d.constraint.name) for d in drives}
    use_eval = method == "EVALUATED" or (method == "AUTO" and _has_constraints(target, rig.names, keyed_ik))
    detached = rig_maps.detached_bones(source_index, rig.parents)
    # the bake's world rotations as plain FK channels: positions of the feet, detached bones, soles
    quats_fk, _ = rig_maps.local_quaternions(W_arm, rig.rest, rig.parents, np.where(driven, 1, -1))
    anim = target.animation_data
    old_action = anim.action if anim else None
    saved_pose = {pb.name: _pose_of(pb) for pb in target.pose.bones}
    writer = None
    switched: dict[tuple[str, str], float] = {}
    calibration = ("", 0.0)
    followers = None
    try:
        # the keyed goals make each IK solve to the FK pose, so the bake models the rig without them
        for d in drives:
            d.constraint.enabled = False
        switched = _apply_rig_settings(target) if use_eval else {}
        for n in rig.names:
            pb = target.pose.bones[n]
            if pb.rotation_mode == "AXIS_ANGLE":
                pb.rotation_mode = "QUATERNION"
        if anim is not None:
            anim.action = None  # the bake reads the bare pose, not the old action
        motion_parent = None
        if use_eval:
            region = _foot_region(target, rig, joint_rows)
            eff, X, resid, (own4, region4) = _calibrate(target, rig, driven, motion_k, region)
            quats = _calibrated_quaternions(target, rig, W_arm, driven, motion_k, eff, X)
            # a constrained rig's soles: the bones that move rigidly with its feet (Rigify's ORG heel)
            followers = _foot_followers(target, rig, joint_rows, own4, region, region4)
            worst = int(np.argmax(resid))
            # a constrained rig hangs controls under helper bones that follow the right control
            detached = [(k, m) for k, m in detached if eff[k] != m]
            calibration = (rig.names[worst], float(np.degrees(resid[worst])))
            pb_m = target.pose.bones[rig.names[motion_k]]
            if pb_m.parent is not None:  # above every mapped bone, so it holds still during the bake
                motion_parent = np.array(pb_m.parent.matrix, dtype=np.float64)
        else:
            quats = quats_fk
        placed = [(k, _follow_place(rig, k, m)) for k, m in detached] + _ik_placements(target, rig, drives)
        passes = 4 if drives else 1  # a goal that carries its foot and follows it: a fixed point in 2

        def pose(head_world):
            return _fk_pose(rig, quats_fk, to_arm(head_world), motion_k, motion_parent, placed, passes)

        sole_pts, sole_bones, g_t = _target_sole_points(target, rig, joint_rows, followers)
        head_world = root_heads()
        locs, posed, heads = pose(head_world)
        # scaled about the floors; then the target's lowest sole is stood where the source's is
        target_low = _lowest_world_z(rig, posed, heads, sole_pts, sole_bones)
        head_world = root_heads(rig_maps.sole_lift(source_low, target_low, (g_s, g_t), scale))
        locs, posed, heads = pose(head_world)
        if foot_lock:
            points, cols = _contact_points(target, rig, quats, locs, heads, joint_rows, use_eval)
            if cols:
                points_w = points @ rig.matrix_world[:3, :3].T + rig.matrix_world[:3, 3]
                offset = rig_maps.foot_lock_offsets(points_w, rig_maps.contact_spans(contacts[:, cols]))
                locs, posed, heads = pose(head_world + offset)
        check()
        progress_fn("retarget", 0.85)
        writer = ActionWriter(
            target, action_name or f"{target.name} from {source.name}", legacy=legacy_actions
        )
        loc_bones = {motion_k, *(k for k, _ in placed)}
        _write_channels(writer, target, rig, driven, quats, locs, loc_bones, frames)
    except BaseException:
        if writer is not None:
            bpy.data.actions.remove(writer.action)
        if target.animation_data is not None:
            target.animation_data.action = old_action
        for n, pose in saved_pose.items():
            _set_pose(target.pose.bones[n], pose)
        for (n, prop), v in switched.items():
            target.pose.bones[n][prop] = v
        raise
    finally:
        for d in drives:
            d.constraint.enabled = True
    for n in rig.names:  # the new action drives these; leave no stray pose behind
        pb = target.pose.bones[n]
        pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    target[MAP_PROPERTY] = json.dumps({"map": map_name, "bones": resolved}, indent=1)
    keyed = {d.goal for d in drives}
    warnings = [_detached_warning(target, rig, source_index, k, m, keyed) for k, m in detached] + ik_warnings
    scene.frame_set(scene.frame_current)
    progress_fn("retarget", 1.0)
    unmapped = [n for n in skeleton.JOINT_NAMES[: skeleton.NUM_BODY_JOINTS] if n not in resolved]
    return RetargetReport(writer.action, map_name, resolved, float(scale), "EVALUATED" if use_eval else "FK",
                          f0, f1, unmapped, sorted(f'{n}["{p}"]' for n, p in switched), calibration,
                          warnings, float(g_s), float(g_t), floor_note, ik_bones)  # fmt: skip


def _scatter_source(src, src_rot, src_heads):
    """Source rows -> SMPL-X-indexed arrays (core.rig_maps indexes source joints by JOINT_INDEX)."""
    J, T = skeleton.NUM_JOINTS, src_rot.shape[0]
    rot = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    heads = np.zeros((T, J, 3))
    rest = np.broadcast_to(np.eye(3), (J, 3, 3)).copy()
    rhead = np.zeros((J, 3))
    rows = [skeleton.JOINT_INDEX[n] for n in src.names]
    rot[:, rows], heads[:, rows], rest[rows], rhead[rows] = (
        src_rot,
        src_heads,
        src.rest_world,
        src.heads_world,
    )
    return rot, heads, rest, rhead


def _is_ancestor(parents: np.ndarray, a: int, k: int) -> bool:
    while k >= 0:
        if k == a:
            return True
        k = parents[k]
    return False


def _pose_of(pb) -> tuple:
    return (pb.rotation_mode, tuple(pb.rotation_quaternion), tuple(pb.rotation_euler), tuple(pb.location))


def _set_pose(pb, pose: tuple) -> None:
    pb.rotation_mode, pb.rotation_quaternion, pb.rotation_euler, pb.location = pose


def _write_channels(writer, target, rig, mapped, quats, locs, loc_bones, frames) -> None:
    for k, n in enumerate(rig.names):
        pb = target.pose.bones[n]
        if mapped[k]:
            if pb.rotation_mode == "QUATERNION":
                writer.write_array(_bone_path(n, "rotation_quaternion"), frames, quats[:, k], group=n)
            else:
                euler = rig_maps.quat_to_euler(quats[:, k], pb.rotation_mode)
                writer.write_array(_bone_path(n, "rotation_euler"), frames, euler, group=n)
        elif _posed(pb):  # an unmapped bone that the maths takes at rest: key it there so the bake holds
            writer.write_array(
                _bone_path(n, "rotation_quaternion"), frames[:1], np.array([[1.0, 0, 0, 0]]), group=n
            )
            writer.write_array(_bone_path(n, "rotation_euler"), frames[:1], np.zeros((1, 3)), group=n)
        if k in loc_bones:
            writer.write_array(_bone_path(n, "location"), frames, locs[:, k], group=n)
        elif not mapped[k] and any(abs(v) > 1e-9 for v in pb.location):
            writer.write_array(_bone_path(n, "location"), frames[:1], np.zeros((1, 3)), group=n)


def _posed(pb) -> bool:
    q = np.array(pb.rotation_quaternion)
    return bool(
        np.abs(q - [1.0, 0.0, 0.0, 0.0]).max() > 1e-9 or np.abs(np.array(pb.rotation_euler)).max() > 1e-9
    )


def _contact_points(target, rig, quats, locs, heads, joint_rows, use_eval):
    """Armature-space positions (T, F, 3) of the bones mapped to the ankles and toes, and which of
    CONTACT_JOINTS they are (column indices; the rig may lack toes). heads (T, K, 3): the FK
    model's posed heads (used as they are for an FK rig)."""
    cols = [f for f, j in enumerate(CONTACT_JOINTS) if j in joint_rows]
    rows = [joint_rows[CONTACT_JOINTS[f]] for f in cols]
    T, K = quats.shape[:2]
    if not cols:
        return np.zeros((T, 0, 3)), cols
    if use_eval:
        # an evaluated rig: sample the bones' heads from the depsgraph with the baked channels set
        out = np.zeros((T, len(rows), 3))
        pbs = [target.pose.bones[n] for n in rig.names]
        for t in range(T):
            for k in range(K):
                _set_rotation(pbs[k], quats[t, k])
                pbs[k].location = locs[t, k].tolist()
            bpy.context.view_layer.update()
            out[t] = [np.array(pbs[r].head) for r in rows]
        return out, cols
    return heads[:, rows], cols
