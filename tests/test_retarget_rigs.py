"""core.rig_maps: built-in maps, rig detection and the retarget maths, on synthetic rigs (pure numpy).

The source is the WATCH SMPL-X armature's layout (core.blender_pose) posed by known motion and
evaluated with Blender's bone rule (rig_maps.blender_fk); targets are the same skeleton with
another rest (A-pose arms, other bone rolls, turned to face +Y, scaled), so every check has an
exact answer.
"""

import json
import os

import numpy as np
import pytest
from known_motion import known_motion

from watch_blender.core import blender_pose, errors, frames, geometry, rig_maps, skeleton
from watch_blender.core.default_body import default_rest_joints

J = skeleton.JOINT_INDEX
LIMBS = [("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
         ("left_ankle", "left_foot"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"), ("spine3", "neck"), ("neck", "head"),
         ("left_collar", "left_shoulder"), ("pelvis", "spine1")]  # fmt: skip
MAKEHUMAN_RIG = "/work/shared/data/makehuman/rig.default.json"


def source_pose(T=40, seed=0):
    """World (B) posed rotations (T,55,3,3), heads (T,55,3), rest mats and heads of the SMPL-X armature."""
    rest_joints = default_rest_joints()
    heads, _, mats = blender_pose.armature_layout(rest_joints)
    m = known_motion(T=T, seed=seed, joints=55)
    q = blender_pose.pose_bone_rotations(m["local_rot"], mats)
    loc = np.zeros((T, 55, 3))
    loc[:, 0] = blender_pose.pelvis_locations(m["pelvis_w"], heads[0], mats[0])
    posed, ph = rig_maps.blender_fk(q, loc, mats, heads, skeleton.PARENTS)
    return posed, ph, mats, heads


def target_rig(arm_drop_deg=0.0, turn_deg=0.0, scale=1.0, roll_seed=None):
    """The SMPL-X skeleton with another rest: arms lowered, turned about Z, scaled, bones rolled."""
    rest_joints = default_rest_joints()
    heads, _, _ = blender_pose.armature_layout(rest_joints)
    heads = heads.copy()
    for side, sign in (("left", 1.0), ("right", -1.0)):  # left arm is +X in B at rest
        pivot = heads[J[f"{side}_shoulder"]].copy()
        R = geometry.rot_y(sign * np.radians(arm_drop_deg))  # turn about the front axis: hand goes down
        for n in skeleton.JOINT_NAMES:
            if _below(n, f"{side}_shoulder"):
                heads[J[n]] = pivot + R @ (heads[J[n]] - pivot)
    turn = geometry.rot_z(np.radians(turn_deg))
    heads = scale * heads @ turn.T
    mats = _frames(heads, roll_seed)
    return heads, mats


def _below(n, root):
    j = J[n]
    while j >= 0:
        if j == J[root]:
            return True
        j = skeleton.PARENTS[j]
    return False


def _frames(heads, roll_seed):
    """Bone matrices with Y along the bone (to the preferred child) and, optionally, random rolls."""
    child = rig_maps._NEXT
    rng = np.random.default_rng(roll_seed) if roll_seed is not None else None
    out = []
    for n in skeleton.JOINT_NAMES:
        j = J[n]
        c = child.get(n)
        d = heads[J[c]] - heads[j] if c else heads[j] - heads[max(skeleton.PARENTS[j], 0)]
        if np.linalg.norm(d) < 1e-9:
            d = np.array([0.0, 0.0, 1.0])
        R = blender_pose.bone_rest_frame(d)
        if rng is not None:
            R = R @ geometry.rot_y(rng.uniform(-np.pi, np.pi))
        out.append(R)
    return np.array(out)


def retarget_to(t_heads, t_mats, posed, ph, s_mats, s_heads):
    index = np.arange(55)
    C = rig_maps.rest_alignment(s_heads, t_heads, skeleton.PARENTS, index)
    W = rig_maps.retarget_rotations(posed, s_mats, t_mats, index, C)
    q, posed_t = rig_maps.local_quaternions(W, t_mats, skeleton.PARENTS, index)
    rows = {n: i for i, n in enumerate(skeleton.JOINT_NAMES)}
    scale = rig_maps.leg_length(t_heads, rows) / rig_maps.leg_length(s_heads, rows)
    root_head = rig_maps.root_locations(
        rig_maps.hip_centre(ph, rows), rig_maps.hip_centre(s_heads, rows), rig_maps.hip_centre(t_heads, rows),
        scale, W[:, 0], t_mats[0], t_heads[0],
    )  # fmt: skip
    loc = np.zeros(ph.shape)
    loc[:, 0] = (root_head - t_heads[0]) @ t_mats[0]
    posed2, heads2 = rig_maps.blender_fk(q, loc, t_mats, t_heads, skeleton.PARENTS)
    return posed2, heads2, scale, q, posed_t


def angles(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


# --- maps and detection ----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(rig_maps.BUILTIN_MAPS))
def test_each_builtin_map_detects_itself(name):
    bones = list(rig_maps.BUILTIN_MAPS[name].values()) + ["some_extra_bone"]
    got, score = rig_maps.detect_rig(bones)
    assert (got, score) == (name, 1.0)


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1:", "mixamorig_", "mixamorig2_"])
def test_mixamo_prefixes(prefix):
    bones = [prefix + b for b in rig_maps.BUILTIN_MAPS["mixamo"].values()]
    name, score = rig_maps.detect_rig(bones)
    assert name == "mixamo" and score == 1.0
    resolved = rig_maps.resolve_map(rig_maps.BUILTIN_MAPS["mixamo"], bones)
    assert resolved["pelvis"] == prefix + "Hips" and resolved["left_wrist"] == prefix + "LeftHand"


def test_similar_skeletons_are_told_apart():
    cmu = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint", "RightUpLeg",
           "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
           "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
           "RightHand"]  # fmt: skip
    assert rig_maps.detect_rig(cmu) == ("cmu_bvh", 1.0)
    mixamo = [b for b in cmu if b not in ("LowerBack", "LHipJoint", "RHipJoint", "Neck1")] + ["Spine2"]
    assert rig_maps.detect_rig(mixamo)[0] == "mixamo"
    ue4 = list(rig_maps.BUILTIN_MAPS["unreal4"].values())
    assert rig_maps.detect_rig(ue4)[0] == "unreal4"
    assert rig_maps.detect_rig(["Bone", "Bone.001"]) == ("", 0.0)


@pytest.mark.skipif(not os.path.isfile(MAKEHUMAN_RIG), reason="MakeHuman data not present")
def test_makehuman_map_names_exist_in_the_real_rig():
    with open(MAKEHUMAN_RIG) as f:
        bones = list(json.load(f))
    assert rig_maps.detect_rig(bones) == ("makehuman", 1.0)
    assert set(rig_maps.BUILTIN_MAPS["makehuman"].values()) <= set(bones)


def test_map_errors_name_the_problem():
    with pytest.raises(errors.InputFormatError, match="pelvis"):
        rig_maps.check_map({"left_hip": "thigh"})
    with pytest.raises(errors.InputFormatError, match="two joints"):
        rig_maps.map_indices({"pelvis": "hips", "spine1": "hips"}, ["hips"])
    with pytest.raises(errors.InputFormatError, match="leg length"):
        rig_maps.leg_length(np.zeros((2, 3)), {"pelvis": 0})


# --- the maths -------------------------------------------------------------------------------


def test_same_rig_reproduces_the_source_exactly():
    posed, ph, s_mats, s_heads = source_pose()
    posed2, heads2, scale, _, _ = retarget_to(s_heads, s_mats, posed, ph, s_mats, s_heads)
    assert scale == pytest.approx(1.0)
    assert geometry.rotation_angle(np.swapaxes(posed2, -1, -2) @ posed).max() < 1e-9
    assert np.abs(heads2 - ph).max() < 1e-9


@pytest.mark.parametrize("drop, turn, scale", [(40.0, 0.0, 1.0), (45.0, 180.0, 1.3), (30.0, 90.0, 0.8)])
def test_a_pose_turned_scaled_target_follows_directions_and_scaled_positions(drop, turn, scale):
    posed, ph, s_mats, s_heads = source_pose()
    t_heads, t_mats = target_rig(drop, turn, scale, roll_seed=1)
    posed2, heads2, got_scale, q, posed_t = retarget_to(t_heads, t_mats, posed, ph, s_mats, s_heads)
    assert got_scale == pytest.approx(scale, rel=1e-9)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert geometry.rotation_angle(np.swapaxes(posed2, -1, -2) @ posed_t).max() < 1e-9  # FK agrees
    for a, b in LIMBS:
        err = angles(heads2[:, J[b]] - heads2[:, J[a]], ph[:, J[b]] - ph[:, J[a]])
        assert err.max() < 1e-4, (a, b, err.max())  # degrees; arccos resolves ~1e-6
    # identical proportions: every joint lands on the source's, scaled about the rest hip centres
    rows = {n: i for i, n in enumerate(skeleton.JOINT_NAMES)}
    hs, ht = rig_maps.hip_centre(s_heads, rows), rig_maps.hip_centre(t_heads, rows)
    assert np.abs(heads2 - (ht + scale * (ph - hs))).max() < 1e-9


def test_a_pose_target_at_source_rest_gets_t_pose_arms():
    _, _, s_mats, s_heads = source_pose(T=1)
    t_heads, t_mats = target_rig(45.0)
    posed = s_mats[None]  # the source at rest: T-pose, arms along +-X
    posed2, heads2, *_ = retarget_to(t_heads, t_mats, posed, s_heads[None], s_mats, s_heads)
    arm = heads2[0, J["left_elbow"]] - heads2[0, J["left_shoulder"]]
    assert angles(arm, np.array([1.0, 0.0, 0.0])) < 1e-6
    rest_arm = t_heads[J["left_elbow"]] - t_heads[J["left_shoulder"]]
    assert angles(rest_arm, np.array([1.0, 0.0, 0.0])) > 40.0  # the rig's own rest really is an A-pose


def test_unmapped_bones_stay_at_rest_and_skipped_joints_are_absorbed():
    posed, ph, s_mats, s_heads = source_pose()
    index = np.arange(55)
    index[[J["spine2"], J["left_collar"]]] = -1  # a rig without spine2 and left collar bones
    C = rig_maps.rest_alignment(s_heads, s_heads, skeleton.PARENTS, index)
    W = rig_maps.retarget_rotations(posed, s_mats, s_mats, index, C)
    q, posed_t = rig_maps.local_quaternions(W, s_mats, skeleton.PARENTS, index)
    assert np.allclose(q[:, J["spine2"]], [1, 0, 0, 0]) and np.allclose(q[:, J["left_collar"]], [1, 0, 0, 0])
    # children of the unmapped bones still get the source's world rotation
    for n in ("spine3", "left_shoulder", "left_wrist"):
        assert geometry.rotation_angle(np.swapaxes(posed_t[:, J[n]], -1, -2) @ posed[:, J[n]]).max() < 1e-9


def test_quaternions_are_continuous_in_time():
    posed, ph, s_mats, s_heads = source_pose(T=120)
    t_heads, t_mats = target_rig(30.0, 180.0, 1.1, roll_seed=3)
    *_, q, _ = retarget_to(t_heads, t_mats, posed, ph, s_mats, s_heads)
    assert np.sum(q[1:] * q[:-1], axis=-1).min() > 0.0


def test_foot_lock_pins_points_during_contact_and_never_jumps():
    rng = np.random.default_rng(0)
    T = 200
    t = np.arange(T)
    # two feet that slide 1 cm per frame forward, with noise; contacts alternate in spans
    pts = np.stack([np.stack([0.01 * t, 0.1 + 0.0 * t, 0.05 + 0.0 * t], -1)] * 2, axis=1)
    pts += rng.normal(0, 0.002, pts.shape)
    contact = np.zeros((T, 2), bool)
    contact[10:60, 0] = contact[50:110, 1] = contact[130:190, 0] = True
    off = rig_maps.foot_lock_offsets(pts, contact)
    fixed = pts + off[:, None]
    assert np.all(off[:, 2] == 0.0)
    for f, (a, b) in [(0, (10, 50)), (1, (60, 110)), (0, (130, 190))]:  # spans with one foot down
        assert np.abs(fixed[a:b, f, :2] - fixed[a, f, :2]).max() < 1e-12
    step = np.linalg.norm(np.diff(off, axis=0), axis=1)
    assert step.max() < 0.05  # no jump: at most the slide plus noise of one frame
    assert np.all(np.diff(off[110:130], axis=0) == 0.0)  # between spans the offset holds


def test_quat_to_euler_matches_blender_order_convention():
    rng = np.random.default_rng(0)
    R = geometry.random_rotations(50, rng)
    q = geometry.matrix_to_quat(R)
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        e = rig_maps.quat_to_euler(q, order)
        # Blender: X, Y, Z channels applied in `order` (first letter first)
        rot = {"X": geometry.rot_x, "Y": geometry.rot_y, "Z": geometry.rot_z}
        M = np.broadcast_to(np.eye(3), (50, 3, 3))
        for axis in order:
            M = rot[axis](e[:, "XYZ".index(axis)]) @ M
        assert np.abs(M - R).max() < 1e-9


def test_source_pose_agrees_with_core_fk():
    """The harness itself: Blender's bone rule on the WATCH layout is core's FK mapped to B."""
    m = known_motion(T=10, joints=55)
    posed, ph, _, _ = source_pose(T=10)
    _, pos = skeleton.forward_kinematics(m["local_rot"], default_rest_joints(), m["pelvis_w"])
    assert np.abs(ph - frames.points_w_to_b(pos)).max() < 1e-9
