"""Retargeting SMPL-X motion onto other rigs: built-in bone maps, rig detection and the maths (pure numpy).

A *map* says which target bone carries each SMPL-X joint's rotation: ``{smplx_joint: target_bone}``.
Target bones that no joint maps to stay at rest (identity basis) and are carried by their parents.

The maths works in one world space (Blender's B, metres) on rest and posed *bone matrices* (the
columns of a (3, 3) are the bone's X, Y (head -> tail), Z axes):

1. Rest alignment (:func:`rest_alignment`). A target whose rest differs from the source's (an A-pose
   rig, a rig facing +Y) gets per-bone world corrections ``C_k`` so that ``C_k @ target_rest_k``
   points its segment (head -> the head of the next mapped bone down the chain) along the source's
   rest segment, with roll fixed at the pelvis and chest by the left/right hip and collar vectors.
2. Rotations (:func:`retarget_rotations`): world-space rotation offsets per bone,
   ``target_world_k(t) = source_world_j(t) @ source_rest_j^-1 @ C_k @ target_rest_k``: the target bone
   turns in the world exactly as the source bone turned from its rest.
3. Pose-bone channels (:func:`local_quaternions`): Blender's pose rule for a bone with parent p,
   ``rot(P_k) = rot(P_p) R_p^T R_k q_k``, inverted bone by bone; unmapped bones get ``q = 1``.
4. Root motion (:func:`root_locations`): the target's hip centre follows the source's hip centre,
   displacements scaled by the leg-length ratio (target hip->knee->ankle over the source's).
5. Optional foot locking (:func:`foot_lock_offsets`): during contact spans a horizontal root offset
   pins each contact point where it was when its span began (IK-free; see docs/RETARGETING.md).
6. The target's own IK (:func:`ik_pole_positions`): a keyed goal follows the chain's end bone and a
   pole is put where Blender's IK solver keeps the retargeted chain as it is; the soles of a
   constrained rig are the bones that move rigidly with its feet (:func:`rigid_followers`).

Blender's pose rule is applied as for bones with inherited rotation, local location and no
constraints; rigs whose controls sit under constraint-driven bones (a generated Rigify rig) are
baked by evaluating Blender's depsgraph instead (addon.retarget).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import numpy as np

from . import geometry
from .errors import InputFormatError
from .skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

# --- built-in maps ---------------------------------------------------------------------------

ROOT_MOTION_KEY = "root_motion"  # optional map entry: the bone that carries translation, if not the pelvis's
_SIDES = (("left", "L", "Left", "l"), ("right", "R", "Right", "r"))
_SMPLX_FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def _sided(table: dict[str, str]) -> dict[str, str]:
    """Expand ``{joint_suffix: pattern}`` with {L}/{Side}/{s} placeholders for both sides."""
    out = {}
    for side, L, Side, s in _SIDES:
        for joint, pattern in table.items():
            out[f"{side}_{joint}"] = pattern.format(L=L, Side=Side, s=s, Sd=Side[0])
    return out


def _fingers(pattern: str, names: Mapping[str, str], first: int = 1) -> dict[str, str]:
    """Finger chains: pattern with {finger} and {k}, e.g. 'f_{finger}.0{k}.{L}'; k counts from first."""
    out = {}
    for finger in _SMPLX_FINGERS:
        for k in (1, 2, 3):
            out[f"{finger}{k}"] = pattern.format(
                finger=names[finger], k=k - 1 + first, L="{L}", Side="{Side}"
            )
    return out


_MIXAMO = {
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
    **_sided({"hip": "{Side}UpLeg", "knee": "{Side}Leg", "ankle": "{Side}Foot", "foot": "{Side}ToeBase",
              "collar": "{Side}Shoulder", "shoulder": "{Side}Arm", "elbow": "{Side}ForeArm", "wrist": "{Side}Hand",
              **_fingers("{Side}Hand{finger}{k}", {f: f.capitalize() for f in _SMPLX_FINGERS})}),
}  # fmt: skip

_CMU_BVH = {  # the cgspeed "MotionBuilder-friendly" CMU conversion (Hips, LHipJoint, LowerBack, ...)
    "pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
    **_sided({"hip": "{Side}UpLeg", "knee": "{Side}Leg", "ankle": "{Side}Foot", "foot": "{Side}ToeBase",
              "collar": "{Side}Shoulder", "shoulder": "{Side}Arm", "elbow": "{Side}ForeArm", "wrist": "{Side}Hand"}),
}  # fmt: skip

_DAZ_BVH = {  # the cgspeed "Daz-friendly" CMU conversion (hip, abdomen, chest, lThigh, ...)
    "pelvis": "hip", "spine1": "abdomen", "spine3": "chest", "neck": "neck", "head": "head",
    **_sided({"hip": "{s}Thigh", "knee": "{s}Shin", "ankle": "{s}Foot", "collar": "{s}Collar",
              "shoulder": "{s}Shldr", "elbow": "{s}ForeArm", "wrist": "{s}Hand"}),
}  # fmt: skip

_RIGIFY_FINGERS = {
    "thumb": "thumb",
    "index": "f_index",
    "middle": "f_middle",
    "ring": "f_ring",
    "pinky": "f_pinky",
}

_RIGIFY_METARIG = {  # the human metarig (Add > Armature > Human) and rigs applied to its deform-style bones
    "pelvis": "spine", "spine1": "spine.001", "spine2": "spine.002", "spine3": "spine.003", "neck": "spine.004",
    "head": "spine.006",
    **_sided({"hip": "thigh.{L}", "knee": "shin.{L}", "ankle": "foot.{L}", "foot": "toe.{L}",
              "collar": "shoulder.{L}", "shoulder": "upper_arm.{L}", "elbow": "forearm.{L}", "wrist": "hand.{L}",
              **_fingers("{finger}.0{k}.{L}", _RIGIFY_FINGERS)}),
}  # fmt: skip

_RIGIFY_GENERATED = {  # the FK controls of a rig generated from the human metarig (limbs switched to FK)
    # torso carries the pelvis; Rigify's lower-spine FK runs downwards from its pivot (turning it moves
    # the legs), so spine1 has no control of its own and the chest's FK bones take spine2 and spine3
    "pelvis": "torso", "spine2": "spine_fk.002", "spine3": "spine_fk.003", "neck": "neck", "head": "head",
    **_sided({"hip": "thigh_fk.{L}", "knee": "shin_fk.{L}", "ankle": "foot_fk.{L}", "foot": "toe_fk.{L}",
              "collar": "shoulder.{L}", "shoulder": "upper_arm_fk.{L}", "elbow": "forearm_fk.{L}",
              "wrist": "hand_fk.{L}", **_fingers("{finger}.0{k}.{L}", _RIGIFY_FINGERS)}),
}  # fmt: skip
# Rig properties a constrained bake sets so that every control's parent follows the controls rigidly
# (Rigify: limbs in FK, the neck not half-following the torso). Restored when a bake fails.
RIG_SETTINGS = {"IK_FK": 1.0, "neck_follow": 0.0}

_MH_FINGERS = {"thumb": "1", "index": "2", "middle": "3", "ring": "4", "pinky": "5"}

_MAKEHUMAN = {  # MakeHuman's default rig (rig.default.json); twist bones (upperarm02, ...) stay at rest
    "pelvis": "root", "spine1": "spine03", "spine2": "spine02", "spine3": "spine01", "neck": "neck01",
    "head": "head", "jaw": "jaw",
    **_sided({"hip": "upperleg01.{L}", "knee": "lowerleg01.{L}", "ankle": "foot.{L}", "collar": "clavicle.{L}",
              "shoulder": "upperarm01.{L}", "elbow": "lowerarm01.{L}", "wrist": "wrist.{L}", "eye_smplhf": "eye.{L}",
              **_fingers("finger{finger}-{k}.{L}", _MH_FINGERS)}),
}  # fmt: skip

_UE_FINGERS = {"thumb": "thumb", "index": "index", "middle": "middle", "ring": "ring", "pinky": "pinky"}
_UE_LIMBS = {
    "hip": "thigh_{s}",
    "knee": "calf_{s}",
    "ankle": "foot_{s}",
    "foot": "ball_{s}",
    "collar": "clavicle_{s}",
    "shoulder": "upperarm_{s}",
    "elbow": "lowerarm_{s}",
    "wrist": "hand_{s}",
}
_UE_FINGER_MAP = {
    f"{f}{k}": f"{_UE_FINGERS[f]}_0{k}_{{s}}" for f in _SMPLX_FINGERS for k in (1, 2, 3)
}  # fmt: skip

_UNREAL5 = {  # UE5 Manny / Quinn: spine_01..spine_05, neck_01, neck_02
    "pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_03", "spine3": "spine_05", "neck": "neck_01",
    "head": "head", **_sided({**_UE_LIMBS, **_UE_FINGER_MAP}),
}  # fmt: skip

_UNREAL4 = {  # UE4 mannequin: spine_01..spine_03, neck_01
    "pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03", "neck": "neck_01",
    "head": "head", **_sided({**_UE_LIMBS, **_UE_FINGER_MAP}),
}  # fmt: skip

_SMPLX = {n: n for n in JOINT_NAMES}  # another SMPL-X armature (other proportions, the SMPL-X add-on's)

# Order breaks ties in detect_rig: a more specific map comes before a map whose bones it contains.
BUILTIN_MAPS: dict[str, dict[str, str]] = {
    "smplx": _SMPLX,
    "mixamo": _MIXAMO,
    "cmu_bvh": _CMU_BVH,
    "daz_bvh": _DAZ_BVH,
    "rigify_generated": _RIGIFY_GENERATED,
    "rigify_metarig": _RIGIFY_METARIG,
    "makehuman": _MAKEHUMAN,
    "unreal5": _UNREAL5,
    "unreal4": _UNREAL4,
}
MAP_LABELS: dict[str, str] = {
    "smplx": "SMPL-X armature",
    "mixamo": "Mixamo (mixamorig:Hips, ...)",
    "cmu_bvh": "CMU / MotionBuilder BVH (Hips, LowerBack, LeftUpLeg, ...)",
    "daz_bvh": "CMU Daz-friendly BVH (hip, abdomen, lThigh, ...)",
    "rigify_generated": "Rigify generated rig (FK controls)",
    "rigify_metarig": "Rigify human metarig",
    "makehuman": "MakeHuman default rig",
    "unreal5": "Unreal mannequin UE5 (spine_01..05)",
    "unreal4": "Unreal mannequin UE4 (spine_01..03)",
}

# Namespace prefixes that exporters put in front of bone names: 'mixamorig:', 'mixamorig1:',
# 'mixamorig_' (FBX re-exports), 'Armature|', 'Character1:' ...
_PREFIX = re.compile(r"^(?:.*[:|])|^mixamorig\d*_")


def strip_prefix(bone_name: str) -> str:
    """The bone name without a namespace prefix ('mixamorig:Hips' -> 'Hips')."""
    return _PREFIX.sub("", bone_name)


def resolve_map(bone_map: Mapping[str, str], bone_names: Iterable[str]) -> dict[str, str]:
    """Map entries whose target exists in the rig, with the rig's own spelling of each name.

    bone_map {smplx_joint: bone} (names with or without a prefix); bone_names the rig's bones.
    An exact name wins; otherwise names are compared without their prefixes (case-sensitive, as
    Blender's are). Keys that are neither SMPL-X joint names nor ROOT_MOTION_KEY are ignored.
    """
    names = list(bone_names)
    exact = set(names)
    bare: dict[str, str] = {}
    for n in names:
        bare.setdefault(strip_prefix(n), n)
    out = {}
    for joint, bone in bone_map.items():
        if (joint not in JOINT_INDEX and joint != ROOT_MOTION_KEY) or not bone:
            continue
        hit = bone if bone in exact else bare.get(strip_prefix(bone))
        if hit is not None:
            out[joint] = hit
    return out


def detect_rig(bone_names: Iterable[str]) -> tuple[str, float]:
    """(map_name, score) of the built-in map that fits the rig best.

    score = the fraction of the map's body joints (0-21, the ones the motion animates) found in
    the rig; ties go to the map listed first in BUILTIN_MAPS. ('', 0.0) when nothing matches.
    """
    names = list(bone_names)
    best, best_score = "", 0.0
    for name, m in BUILTIN_MAPS.items():
        body = {j: b for j, b in m.items() if JOINT_INDEX.get(j, 99) < 22}
        score = len(resolve_map(body, names)) / len(body)
        if score > best_score + 1e-9:
            best, best_score = name, score
    return best, best_score


def map_indices(bone_map: Mapping[str, str], target_names: list[str]) -> np.ndarray:
    """(K,) int: the SMPL-X joint index each target bone takes, -1 for unmapped bones.

    bone_map must be resolved (:func:`resolve_map`); a bone named by two joints is an error.
    """
    index = {n: k for k, n in enumerate(target_names)}
    out = np.full(len(target_names), -1, dtype=np.int64)
    for joint, bone in bone_map.items():
        if joint == ROOT_MOTION_KEY:
            continue
        k = index.get(bone)
        if k is None:
            raise InputFormatError(
                f"The bone map names '{bone}' for '{joint}', but the rig has no such bone."
            )
        if out[k] >= 0:
            raise InputFormatError(
                f"The bone map gives bone '{bone}' two joints ('{JOINT_NAMES[out[k]]}' and '{joint}'); "
                "map each target bone at most once."
            )
        out[k] = JOINT_INDEX[joint]
    return out


def check_map(bone_map: Mapping[str, str]) -> None:
    """Raise InputFormatError unless the map can drive a body: it must map the pelvis."""
    if "pelvis" not in bone_map:
        raise InputFormatError(
            "The bone map has no bone for 'pelvis' (the root of the motion); choose the rig's hips bone "
            "for it, or pick another map."
        )


# --- rest alignment --------------------------------------------------------------------------

# The chain each joint's segment runs along (SMPL-X's own preferred child, as in core.blender_pose).
_NEXT = {"pelvis": "spine1", "spine1": "spine2", "spine2": "spine3", "spine3": "neck", "neck": "head"}
for _side in ("left", "right"):
    for _a, _b in (("hip", "knee"), ("knee", "ankle"), ("ankle", "foot"), ("collar", "shoulder"),
                   ("shoulder", "elbow"), ("elbow", "wrist"), ("wrist", "middle1")):  # fmt: skip
        _NEXT[f"{_side}_{_a}"] = f"{_side}_{_b}"
    for _f in _SMPLX_FINGERS:
        _NEXT[f"{_side}_{_f}1"], _NEXT[f"{_side}_{_f}2"] = f"{_side}_{_f}2", f"{_side}_{_f}3"
# Bones whose roll the left/right pair of their children fixes (pelvis: hips; chest: collars).
_ROLL_PAIR = {"pelvis": ("left_hip", "right_hip"), "spine3": ("left_collar", "right_collar"),
              "spine2": ("left_collar", "right_collar"), "spine1": ("left_hip", "right_hip")}  # fmt: skip


def _min_rotation(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction u to direction v (3,) -> (3, 3)."""
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s, c = float(np.linalg.norm(axis)), float(np.dot(u, v))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        perp = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        return geometry.axis_angle_to_matrix(perp / np.linalg.norm(perp) * np.pi)
    return geometry.axis_angle_to_matrix(axis / s * np.arctan2(s, c))


def _frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """An orthonormal frame (3, 3) with X along primary and Y in the primary-secondary plane."""
    x = primary / np.linalg.norm(primary)
    y = secondary - np.dot(secondary, x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def segment_end(joint: str, mapped: Iterable[str]) -> str | None:
    """The first mapped joint down this joint's chain (skipping joints the rig lacks): the knee's
    is the ankle, the shoulder's the elbow; None at the chain's end."""
    mapped = set(mapped)
    j = _NEXT.get(joint)
    while j is not None and j not in mapped:
        j = _NEXT.get(j)
    return j


def rest_alignment(
    source_rest_heads: np.ndarray,
    target_rest_heads: np.ndarray,
    target_parents: np.ndarray,
    source_index: np.ndarray,
) -> np.ndarray:
    """Per-bone world corrections C (K, 3, 3) that bring the target's rest onto the source's.

    source_rest_heads (J, 3) world positions of the SMPL-X joints at rest; target_rest_heads (K, 3)
    the target bones' rest heads in the same world; target_parents (K,) (-1 for roots);
    source_index (K,) from :func:`map_indices`.

    A mapped bone's segment runs from its head to the head of the target bone of the next mapped
    joint down the SMPL-X chain (pelvis -> spine1, shoulder -> elbow, ...). Its C turns that segment
    onto the source's; where a left/right child pair exists (pelvis: hips, chest: collars) the pair
    vector fixes the roll as well, otherwise the bone first inherits its nearest mapped ancestor's C
    (so the whole rig turns to face the source's way) and then turns by the smallest rotation.
    Bones without a segment (hands without fingers, the head) and unmapped bones take their
    nearest mapped ancestor's C. Identity everywhere when the two rests agree in pose.
    """
    src = np.asarray(source_rest_heads, dtype=np.float64)
    tgt = np.asarray(target_rest_heads, dtype=np.float64)
    par = np.asarray(target_parents)
    K = len(tgt)
    bone_of = {JOINT_NAMES[j]: k for k, j in enumerate(source_index) if j >= 0}
    mapped = set(bone_of)
    C = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    for k in _topological_order(par):
        inherited = C[par[k]] if par[k] >= 0 else _facing_alignment(src, tgt, bone_of)
        C[k] = inherited
        if source_index[k] < 0:
            continue
        joint = JOINT_NAMES[source_index[k]]
        end = segment_end(joint, mapped)
        if end is None:
            continue
        s_seg = src[JOINT_INDEX[end]] - src[JOINT_INDEX[joint]]
        t_seg = tgt[bone_of[end]] - tgt[k]
        if np.linalg.norm(s_seg) < 1e-6 or np.linalg.norm(t_seg) < 1e-6:
            continue
        pair = _ROLL_PAIR.get(joint)
        if pair and pair[0] in mapped and pair[1] in mapped:
            s_pair = src[JOINT_INDEX[pair[0]]] - src[JOINT_INDEX[pair[1]]]
            t_pair = tgt[bone_of[pair[0]]] - tgt[bone_of[pair[1]]]
            if (
                np.linalg.norm(np.cross(s_seg, s_pair)) > 1e-6
                and np.linalg.norm(np.cross(t_seg, t_pair)) > 1e-6
            ):
                C[k] = _frame(s_seg, s_pair) @ _frame(t_seg, t_pair).T
                continue
        C[k] = _min_rotation(inherited @ t_seg, s_seg) @ inherited
    return C


def _facing_alignment(src: np.ndarray, tgt: np.ndarray, bone_of: dict[str, int]) -> np.ndarray:
    """A turn about the world's up axis (Z) taking the target's left-right hip vector onto the source's."""
    if "left_hip" not in bone_of or "right_hip" not in bone_of:
        return np.eye(3)
    s = src[JOINT_INDEX["left_hip"]] - src[JOINT_INDEX["right_hip"]]
    t = tgt[bone_of["left_hip"]] - tgt[bone_of["right_hip"]]
    s[2] = t[2] = 0.0
    if np.linalg.norm(s) < 1e-6 or np.linalg.norm(t) < 1e-6:
        return np.eye(3)
    return _min_rotation(t, s)


def _topological_order(parents: np.ndarray) -> list[int]:
    """Bone indices with every parent before its children."""
    parents = np.asarray(parents)
    children: dict[int, list[int]] = {}
    for k, p in enumerate(parents):
        children.setdefault(int(p), []).append(k)
    order, stack = [], list(reversed(children.get(-1, [])))
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend(reversed(children.get(k, [])))
    if len(order) != len(parents):
        raise InputFormatError("The target armature's bone parents form a cycle or point outside the rig.")
    return order


# --- rotations -------------------------------------------------------------------------------


def retarget_rotations(
    source_world_rot: np.ndarray,
    source_rest_world: np.ndarray,
    target_rest_world: np.ndarray,
    mapping: np.ndarray,
    alignment: np.ndarray | None = None,
) -> np.ndarray:
    """World rotations of the target's bones (T, K, 3, 3) by world-space rotation offsets.

    source_world_rot (T, J, 3, 3) posed source bone matrices in world; source_rest_world (J, 3, 3)
    their rest; target_rest_world (K, 3, 3) the target's rest bone matrices in the same world;
    mapping (K,) the source joint of each target bone (-1: unmapped, returned at its aligned rest,
    which :func:`local_quaternions` ignores); alignment (K, 3, 3) from :func:`rest_alignment`
    (identity when None). target_world_k = source_world_j @ source_rest_j^T @ C_k @ target_rest_k.
    """
    src = np.asarray(source_world_rot, dtype=np.float64)
    mapping = np.asarray(mapping)
    K = len(mapping)
    C = (
        np.broadcast_to(np.eye(3), (K, 3, 3))
        if alignment is None
        else np.asarray(alignment, dtype=np.float64)
    )
    aligned_rest = C @ np.asarray(target_rest_world, dtype=np.float64)
    out = np.broadcast_to(aligned_rest, (src.shape[0], K, 3, 3)).copy()
    m = np.flatnonzero(mapping >= 0)
    j = mapping[m]
    offset = (
        np.swapaxes(np.asarray(source_rest_world, dtype=np.float64)[j], -1, -2) @ aligned_rest[m]
    )  # (M,3,3)
    out[:, m] = src[:, j] @ offset
    return out


def local_quaternions(
    target_world: np.ndarray,
    target_rest: np.ndarray,
    target_parents: np.ndarray,
    mapping: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose-bone quaternions (T, K, 4) w-first, hemisphere-continuous, and the posed world rotations.

    target_world (T, K, 3, 3) wanted world (armature-space) rotations of the mapped bones;
    target_rest (K, 3, 3) rest bone matrices in the same space; target_parents (K,); mapping (K,).
    Blender's rule ``rot(P_k) = rot(P_p) R_p^T R_k q_k`` gives ``q_k = R_k^T R_p rot(P_p)^T W_k``;
    unmapped bones get q = 1 and follow their parents. -> (quats (T,K,4), posed (T,K,3,3)).
    """
    W = np.asarray(target_world, dtype=np.float64)
    R = np.asarray(target_rest, dtype=np.float64)
    par = np.asarray(target_parents)
    T, K = W.shape[:2]
    posed = np.empty_like(W)
    q = np.zeros((T, K, 4))
    q[..., 0] = 1.0
    for k in _topological_order(par):
        p = par[k]
        base = R[k] if p < 0 else posed[:, p] @ (R[p].T @ R[k])  # rot(P_k) with q_k = 1
        if mapping[k] < 0:
            posed[:, k] = base
            continue
        posed[:, k] = W[:, k]
        q[:, k] = geometry.matrix_to_quat(np.swapaxes(base, -1, -2) @ W[:, k])
    return geometry.quat_continuous(q, axis=0), posed


def pose_heads(
    posed: np.ndarray,
    rest: np.ndarray,
    rest_heads: np.ndarray,
    parents: np.ndarray,
    root_heads: np.ndarray,
) -> np.ndarray:
    """Posed bone heads (T, K, 3): ``head_k = head_p + rot(P_p) R_p^T (h_k - h_p)``.

    posed (T, K, 3, 3) posed bone matrices, rest (K, 3, 3), rest_heads (K, 3), parents (K,);
    root_heads (T, R, 3) the heads of the root bones (parents == -1) in bone order. Locations of
    non-root bones are taken as zero (the retargeted bones carry only rotation).
    """
    par = np.asarray(parents)
    h = np.asarray(rest_heads, dtype=np.float64)
    out = np.empty(posed.shape[:2] + (3,))
    roots = iter(range(root_heads.shape[1]))
    for k in _topological_order(par):
        p = par[k]
        if p < 0:
            out[:, k] = root_heads[:, next(roots)]
        else:
            out[:, k] = out[:, p] + np.einsum("tab,b->ta", posed[:, p], rest[p].T @ (h[k] - h[p]))
    return out


def blender_fk(
    local_quat: np.ndarray,
    location: np.ndarray,
    rest: np.ndarray,
    rest_heads: np.ndarray,
    parents: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Blender's pose evaluation without constraints: (posed rotations (T,K,3,3), heads (T,K,3)).

    local_quat (T, K, 4) w-first basis rotations, location (T, K, 3) basis locations (local
    location), rest (K, 3, 3), rest_heads (K, 3), parents (K,). All in armature space:
    ``rot(P_k) = rot(P_p) R_p^T R_k q_k`` and ``head_k = head_p + rot(P_p) R_p^T (h_k + R_k l_k - h_p)``.
    """
    Q = geometry.quat_to_matrix(local_quat)
    loc = np.asarray(location, dtype=np.float64)
    R = np.asarray(rest, dtype=np.float64)
    h = np.asarray(rest_heads, dtype=np.float64)
    par = np.asarray(parents)
    posed = np.empty_like(Q)
    heads = np.empty(Q.shape[:2] + (3,))
    for k in _topological_order(par):
        p = par[k]
        rest_head = (
            h[k] + loc[:, k] @ R[k].T
        )  # (T,3): the head moved by the location in the bone's rest frame
        if p < 0:
            posed[:, k] = R[k] @ Q[:, k]
            heads[:, k] = rest_head
        else:
            rel = R[p].T @ R[k]
            posed[:, k] = posed[:, p] @ rel @ Q[:, k]
            heads[:, k] = heads[:, p] + np.einsum("tab,tb->ta", posed[:, p] @ R[p].T, rest_head - h[p])
    return posed, heads


# --- root motion and foot locking ------------------------------------------------------------


def leg_length(heads: np.ndarray, index: Mapping[str, int]) -> float:
    """Mean hip -> knee -> ankle chain length of the two legs (metres); heads (N, 3), index joint -> row.

    Raises InputFormatError when neither leg is fully present.
    """
    lengths = []
    for side in ("left", "right"):
        names = [f"{side}_hip", f"{side}_knee", f"{side}_ankle"]
        if all(n in index for n in names):
            p = np.asarray(heads)[[index[n] for n in names]]
            lengths.append(float(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1])))
    if not lengths or max(lengths) < 1e-6:
        raise InputFormatError(
            "Cannot measure the leg length: map the hip, knee and ankle bones of at least one leg, "
            "or give the root-motion scale yourself."
        )
    return float(np.mean(lengths))


def hip_centre(heads: np.ndarray, index: Mapping[str, int]) -> np.ndarray:
    """Midpoint of the two hip joints, or the pelvis joint when a hip is missing; heads (..., N, 3)."""
    heads = np.asarray(heads, dtype=np.float64)
    if "left_hip" in index and "right_hip" in index:
        return 0.5 * (heads[..., index["left_hip"], :] + heads[..., index["right_hip"], :])
    return heads[..., index["pelvis"], :]


def root_locations(
    source_hips: np.ndarray,
    source_hips_rest: np.ndarray,
    target_hips_rest: np.ndarray,
    scale: float,
    target_root_world: np.ndarray,
    target_root_rest: np.ndarray,
    target_root_head: np.ndarray,
    motion_bone_head: np.ndarray | None = None,
    floors: tuple[float, float] | None = None,
    lift: np.ndarray | None = None,
) -> np.ndarray:
    """World head positions (T, 3) of the target's root-motion bone.

    The target's hip centre follows the source's: ``hips_t(t) = target_hips_rest + scale *
    (source_hips(t) - source_hips_rest)``; the root bone's head sits at its rest offset from the
    hip centre, turned with the bone: ``head(t) = hips_t(t) - W(t) R^T (hips_rest - h)``.
    source_hips (T, 3), source_hips_rest and target_hips_rest (3,), target_root_world (T, 3, 3)
    the pelvis bone's posed world rotation, target_root_rest (3, 3) and target_root_head (3,) its rest.
    motion_bone_head (3,): the rest head of a separate bone that carries the translation (an
    ancestor of the pelvis bone whose chain down to it stays at rest, e.g. Rigify's torso); its
    head is returned instead, at its rest offset from the pelvis bone's head.
    floors (source_floor, target_floor): world heights (Z) of the two grounds; the height is then
    scaled about the floors instead of the rest hips: ``z_t(t) = target_floor + scale * (z_s(t) -
    source_floor)`` (horizontal motion stays scaled about the rest hip centres). lift (T,): metres
    added to the height (:func:`sole_lift`).
    """
    hips_t = np.asarray(target_hips_rest) + scale * (np.asarray(source_hips) - np.asarray(source_hips_rest))
    if floors is not None:
        hips_t[..., 2] = floors[1] + scale * (np.asarray(source_hips)[..., 2] - floors[0])
    if lift is not None:
        hips_t[..., 2] += np.asarray(lift, dtype=np.float64)
    off = np.asarray(target_root_rest).T @ (np.asarray(target_hips_rest) - np.asarray(target_root_head))
    head = hips_t - np.einsum("tab,b->ta", target_root_world, off)
    if motion_bone_head is not None:
        head = head - (np.asarray(target_root_head) - np.asarray(motion_bone_head))
    return head


def attached_points(
    posed: np.ndarray,
    heads: np.ndarray,
    rest: np.ndarray,
    rest_heads: np.ndarray,
    points_rest: np.ndarray,
    bones: np.ndarray,
) -> np.ndarray:
    """Points rigidly attached to bones, posed: (T, P, 3) ``head_b + rot(P_b) R_b^T (p - h_b)``.

    posed (T, K, 3, 3), heads (T, K, 3) posed bones; rest (K, 3, 3), rest_heads (K, 3);
    points_rest (P, 3) the points at rest and bones (P,) the bone each hangs from (same space).
    """
    b = np.asarray(bones)
    rel = np.einsum("pba,pb->pa", np.asarray(rest)[b], np.asarray(points_rest) - np.asarray(rest_heads)[b])
    return heads[:, b] + np.einsum("tpab,pb->tpa", posed[:, b], rel)


def sole_lift(
    source_low: np.ndarray, target_low: np.ndarray, floors: tuple[float, float], scale: float
) -> np.ndarray:
    """(T,) height correction that stands the target's lowest sole where the source's is, scaled
    about the floors: ``target_floor + scale * (source_low - source_floor) - target_low``.

    source_low, target_low (T,) the lowest sole point's height of each body per frame (the
    target's before the correction). On the source's stance frames (its lowest sole on its floor)
    the target's lowest sole is then on the target's ground, whatever the proportions of its feet.
    """
    return floors[1] + scale * (np.asarray(source_low) - floors[0]) - np.asarray(target_low)


def measure_floor(
    lowest: np.ndarray, planted: np.ndarray | None, snap_to: float = 0.0, snap: float = 0.01
) -> tuple[float, str]:
    """The height of the floor that a body stands on, from its lowest sole point per frame.

    lowest (T,) heights; planted (T,) bool (a foot in contact) or None. The median of the lowest
    sole over the planted frames (the 5th percentile over all frames when fewer than 3 are planted);
    within ``snap`` of ``snap_to`` (a grounded WATCH Result: its floor is z = 0) it is snap_to.
    -> (height, how it was found).
    """
    low = np.asarray(lowest, dtype=np.float64)
    on = np.zeros(len(low), bool) if planted is None else np.asarray(planted, dtype=bool)
    if on.sum() >= 3:
        h, how = float(np.median(low[on])), f"median lowest sole over {int(on.sum())} planted frames"
    else:
        h, how = float(np.percentile(low, 5)), "5th percentile of the lowest sole (no planted frames)"
    if abs(h - snap_to) <= snap:
        return float(snap_to), f"grounded (lowest sole {h - snap_to:+.3f} m from z = {snap_to:.3f})"
    return h, f"not grounded: {how}, {h:+.3f} m"


def detached_bones(source_index: np.ndarray, parents: np.ndarray) -> list[tuple[int, int]]:
    """Mapped bones that do not hang under the bone of their SMPL-X parent joint (a foot parented
    to the pelvis or the rig's root instead of the shin, as in many game rigs).

    -> [(k, m)]: bone k, and m, the bone of k's nearest mapped SMPL-X ancestor joint, which is not
    an ancestor of k in the rig; in SMPL-X joint order (parents first).
    """
    idx = np.asarray(source_index)
    bone_of = {int(j): k for k, j in enumerate(idx) if j >= 0}
    out = []
    for j in sorted(bone_of):
        a = PARENTS[j]
        while a >= 0 and a not in bone_of:
            a = PARENTS[a]
        if a < 0:
            continue
        k, m = bone_of[j], bone_of[a]
        p = int(parents[k])
        while p >= 0 and p != m:
            p = int(parents[p])
        if p != m:
            out.append((k, m))
    return out


def rigid_followers(
    driver_pose: np.ndarray,
    driver_rest: np.ndarray,
    pose: np.ndarray,
    rest: np.ndarray,
    tol_rot: float = 1e-4,
    tol_pos: float = 1e-4,
) -> np.ndarray:
    """Which driver bone each bone moves with rigidly, held as it is at rest.

    driver_pose (S, D, 4, 4) and pose (S, E, 4, 4): the drivers' and the bones' evaluated pose
    matrices in S sampled poses (armature space); driver_rest (D, 4, 4), rest (E, 4, 4) their rest
    matrices. Bone e follows driver d when ``inv(P_d) P_e = inv(R_d) R_e`` in every sample (rotation
    entries within tol_rot, translation within tol_pos, armature units): a point of e at rest can
    then be carried by d's rest geometry. -> (E,) the best such driver, -1 where none is rigid.
    """
    Pd, Pe = np.asarray(driver_pose, np.float64), np.asarray(pose, np.float64)
    rel = np.linalg.inv(Pd)[:, :, None] @ Pe[:, None, :]  # (S, D, E, 4, 4)
    rel0 = np.linalg.inv(np.asarray(driver_rest, np.float64))[:, None] @ np.asarray(rest, np.float64)[None]
    diff = np.abs(rel - rel0).max(axis=0)  # (D, E, 4, 4)
    rot_err, pos_err = diff[..., :3, :3].max(axis=(-2, -1)), diff[..., :3, 3].max(axis=-1)
    ok = (rot_err < tol_rot) & (pos_err < tol_pos)
    score = np.where(ok, rot_err / tol_rot + pos_err / tol_pos, np.inf)
    best = np.argmin(score, axis=0)
    return np.where(ok.any(axis=0), best, -1)


def in_front_of_ball(
    points: np.ndarray, ankle_head: np.ndarray, toe_head: np.ndarray, margin: float
) -> np.ndarray:
    """(P,) bool: the points (P, 3) that lie in front of the ball of the foot, more than ``margin``
    beyond the toe bone's head along ankle head -> toe head (all at rest, one space).

    The toes carry everything there; a helper bone that moves with the ankle bone but reaches into
    the toes (a generated Rigify rig's MCH-toe_fk) would otherwise stay flat while the toes bend.
    """
    axis = np.asarray(toe_head, np.float64) - np.asarray(ankle_head, np.float64)
    axis /= np.linalg.norm(axis)
    return (np.asarray(points, np.float64) - toe_head) @ axis > margin


def ik_pole_positions(
    root_heads: np.ndarray,
    root_rot: np.ndarray,
    goals: np.ndarray,
    pole_angle: float,
    distance: float,
) -> np.ndarray:
    """(T, 3) positions of an IK constraint's pole target at which Blender's IK keeps the chain's
    first bone turned as given, so the solved chain is the retargeted FK one.

    Blender's IK solver (intern/iksolver, ConstrainPoleVector) turns the chain about the
    root -> goal axis until ``up = X cos(pole_angle) + Z sin(pole_angle)`` of the chain's first
    bone and the pole, both taken square to that axis, point the same way. root_heads (T, 3) the
    first bone's posed head, root_rot (T, 3, 3) its posed rotation (columns X, Y, Z), goals (T, 3)
    where the chain ends; the pole is put ``distance`` off the chain's midpoint along that ``up``.
    """
    root = np.asarray(root_heads, np.float64)
    R = np.asarray(root_rot, np.float64)
    axis = np.asarray(goals, np.float64) - root
    d = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    up = R[..., :, 0] * np.cos(pole_angle) + R[..., :, 2] * np.sin(pole_angle)
    side = up - np.sum(up * d, axis=-1, keepdims=True) * d
    side /= np.linalg.norm(side, axis=-1, keepdims=True)
    return root + 0.5 * axis + distance * side


def contact_spans(contact: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """(T, F) probabilities of contact -> (T, F) bool (P > threshold)."""
    return np.asarray(contact, dtype=np.float64) > threshold


def foot_lock_offsets(points: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Horizontal root offsets (T, 3) that pin contact points during their contact spans.

    points (T, F, 3) world positions of the contact points (ankles, toes) after retargeting,
    contact (T, F) bool. When a span of point f begins, f's corrected position is frozen; while it
    lasts the offset moves the root so that f stays there (the mean over the points in contact);
    between spans the offset holds its last value, so it never jumps. Z (up) is left alone: the
    retargeted height already follows the source's, and pinning it would fight the legs.
    """
    pts = np.asarray(points, dtype=np.float64)
    on = np.asarray(contact, dtype=bool)
    T, F = on.shape
    out = np.zeros((T, 3))
    pins: list[np.ndarray | None] = [None] * F
    prev = np.zeros(3)
    for t in range(T):
        corr = []
        for f in range(F):
            if not on[t, f]:
                pins[f] = None
                continue
            if pins[f] is None:
                pins[f] = pts[t, f] + prev
            corr.append(pins[f] - pts[t, f])
        if corr:
            prev = np.mean(corr, axis=0)
            prev[2] = 0.0
        out[t] = prev
    return out


# --- Euler channels for rigs that use them ---------------------------------------------------


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """(T, 4) w-first quaternions -> (T, 3) Blender Euler angles (X, Y, Z channels) in ``order``.

    Blender's 'XYZ' applies X first (R = Rz Ry Rx). Closed form for the six Tait-Bryan orders
    (no scipy at run time). Angles are unwrapped over time so F-curves do not jump by 2 pi.
    """
    R = geometry.quat_to_matrix(np.asarray(q, dtype=np.float64))
    i, j, k = ("XYZ".index(a) for a in order.upper())
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # even permutation of XYZ
    b = np.arcsin(np.clip(-s * R[:, k, i], -1.0, 1.0))
    a = np.arctan2(s * R[:, k, j], R[:, k, k])
    c = np.arctan2(s * R[:, j, i], R[:, i, i])
    out = np.empty((len(R), 3))
    out[:, i], out[:, j], out[:, k] = a, b, c
    return np.unwrap(out, axis=0)


def smplx_parent_names() -> dict[str, str | None]:
    """SMPL-X joint -> parent joint name (None for the pelvis); handy for map editors."""
    return {n: (JOINT_NAMES[p] if p >= 0 else None) for n, p in zip(JOINT_NAMES, PARENTS, strict=True)}
