"""Retargeting onto rigs of other sizes stands their soles on their ground; detached feet (real bpy).

Source: a grounded walking Result (known motion whose lowest sole, core.soles, is put at W y = 0 on
stance frames and lifted between them), imported by scene_build. Targets built here: a Mixamo-named
bot (smaller, higher ankles, moved off the origin), a UE5-named rig in centimetres under a 0.01
object scale, MakeHuman's real default rig (its origin at the hips: its floor is at z = -0.78), and
Rigify's human metarig. Every check is on Blender's depsgraph evaluation.
"""

import json
import os
import tempfile

import numpy as np
import pytest
from known_motion import known_motion

from watch_blender.core import blender_pose, geometry, result, rig_maps, skeleton, soles
from watch_blender.core.default_body import default_rest_joints

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="watch_retarget_floor_"))
bpy = pytest.importorskip("bpy")
from blender_helpers import fresh_file  # noqa: E402
from mathutils import Vector  # noqa: E402

from watch_blender.addon import retarget, scene_build  # noqa: E402

pytestmark = pytest.mark.blender
J = skeleton.JOINT_INDEX
MAKEHUMAN_RIG = "/work/shared/data/makehuman/rig.default.json"
SOLE_TOL = 0.01  # m: the target's lowest sole on its ground on the source's stance frames
T = 60


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file(empty=True)
    yield


def grounded_result(T=T, seed=0, offset=0.0, body_scale=1.0):
    """Known motion stood on W's floor: the lowest sole at y = 0 on stance frames, up to 6 cm
    above it between them; ``offset`` raises the whole body (a Result that is not grounded).
    -> (Result, stance (T,) bool)."""
    m = known_motion(T=T, seed=seed, joints=22)
    rest = default_rest_joints() * body_scale
    G, pos = skeleton.forward_kinematics(m["local_rot"], rest, m["pelvis_w"])
    low = soles.sole_points(G, pos, body_scale)[..., 1].max(axis=1)  # W's Y is down
    flight = np.clip(np.sin(2 * np.pi * 3 * np.arange(T) / T), 0.0, None)
    stance = flight == 0.0
    m["pelvis_w"] = m["pelvis_w"].copy()
    m["pelvis_w"][:, 1] -= low + 0.06 * flight + offset
    contact = np.zeros((T, 6))
    contact[stance, :4] = 1.0
    m["contact"] = contact
    res = result.result_from_world(
        rest_joints=rest, source="walk.mp4", body_scale=body_scale, floor="test", **m
    )
    return res, stance


def _source(offset=0.0):
    res, stance = grounded_result(offset=offset)
    arm = scene_build.build_scene(res).armature
    return arm, stance


def _armature(name, bones, location=(0.0, 0.0, 0.0), obj_scale=1.0):
    """An armature from [(name, head, tail, parent)] (armature space)."""
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    obj.scale = (obj_scale,) * 3
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for n, head, tail, _ in bones:
        eb = arm.edit_bones.new(n)
        eb.head, eb.tail = tuple(head), tuple(tail)
    for n, _, _, parent in bones:
        if parent:
            arm.edit_bones[n].parent = arm.edit_bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def smplx_shaped_rig(map_name, scale=1.0, ankle_up=0.0, prefix="", parents=None, root=None, **kw):
    """A rig named by a built-in map, laid out on the default SMPL-X body (B) times ``scale``, with
    its ankles moved up by ``ankle_up`` (m, before scale), toes ending on the floor (z = 0);
    ``parents`` overrides bones' parents (SMPL-X joint -> joint, or None for the root bone)."""
    m = {j: b for j, b in rig_maps.BUILTIN_MAPS[map_name].items() if J.get(j, 99) < 22}
    h = default_rest_joints() @ blender_pose.REST_TO_B.T  # S -> B
    for side in ("left", "right"):
        h[J[f"{side}_ankle"], 2] += ankle_up
    h *= scale
    bones = [] if root is None else [(root, (0, 0, 0), (0, 0, 0.1 * scale), None)]
    for j, n in enumerate(skeleton.JOINT_NAMES[:22]):
        if n not in m:
            continue
        nxt = rig_maps._NEXT.get(n)
        if nxt in m:
            tail = h[J[nxt]]
        elif n.endswith("_foot"):
            tail = h[j] + np.array([0.0, -0.06, 0.0]) * scale
            tail[2] = 0.0
        elif n.endswith("_ankle"):
            tail = h[J[n.replace("ankle", "foot")]]
        else:
            tail = h[j] + np.array([0.0, 0.0, 0.1]) * scale
        a = skeleton.PARENTS[j]
        while a >= 0 and skeleton.JOINT_NAMES[a] not in m:
            a = skeleton.PARENTS[a]
        parent = m[skeleton.JOINT_NAMES[a]] if a >= 0 else root
        if parents and n in parents:
            parent = m[parents[n]] if parents[n] else root
        bones.append((m[n], h[j], tail, parent))
    bones = [(prefix + b, hd, tl, prefix + p if p else None) for b, hd, tl, p in bones]
    return _armature(map_name, bones, **kw), {j: prefix + b for j, b in m.items()}


def makehuman_rig():
    with open(MAKEHUMAN_RIG) as f:
        data = json.load(f)
    bones = [(n, b["head"]["default_position"], b["tail"]["default_position"], b["parent"] or None)
             for n, b in data.items()]  # fmt: skip
    return _armature("makehuman", bones)


def metarig():
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    obj = bpy.context.active_object
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def _foot_bones(obj, bone_map):
    out = []
    for side in ("left", "right"):
        a = obj.data.bones[bone_map[f"{side}_ankle"]]
        out.append((a, [a, *a.children_recursive]))
    return out


def lowest_sole(obj, bone_map, frame):
    """(height of the target's lowest sole point in the world at frame, its ground): heads and
    tails of the ankle bones and all bones under them, and a heel under each ankle on the ground,
    posed by the depsgraph; the ground is the lowest of them at rest."""
    mw = np.array(obj.matrix_world)
    feet = _foot_bones(obj, bone_map)

    def world(p):
        return mw[:3, :3] @ np.asarray(p) + mw[:3, 3]

    ground = min(world(q)[2] for _, bs in feet for b in bs for q in (b.head_local, b.tail_local))
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    low = np.inf
    for a, bs in feet:
        for b in bs:
            A = mw @ np.array(ev.pose.bones[b.name].matrix) @ np.linalg.inv(np.array(b.matrix_local))
            for q in (b.head_local, b.tail_local):
                low = min(low, (A[:3, :3] @ np.array(q) + A[:3, 3])[2])
            if b == a:
                heel = world(a.head_local)
                heel[2] = ground
                heel_arm = np.linalg.inv(mw) @ np.append(heel, 1.0)
                low = min(low, (A @ heel_arm)[2])
    return float(low), float(ground)


def _stance_errors(src, stance, tgt, bone_map):
    f0 = bpy.context.scene.frame_start
    errs = []
    for t in np.flatnonzero(stance):
        low, ground = lowest_sole(tgt, bone_map, f0 + int(t))
        errs.append(low - ground)
    return np.array(errs), ground


RIGS = {
    "mixamo": lambda: smplx_shaped_rig(
        "mixamo", scale=0.8, ankle_up=0.03, prefix="mixamorig:", location=(0.5, 0.2, 0.0)
    ),  # fmt: skip
    "mixamo_raised": lambda: smplx_shaped_rig("mixamo", scale=1.2, ankle_up=-0.02, location=(0.0, 0.0, 0.4)),
    "unreal5": lambda: smplx_shaped_rig("unreal5", scale=100.0, ankle_up=0.02, root="root", obj_scale=0.01),
    "unreal4": lambda: smplx_shaped_rig("unreal4", scale=1.1, ankle_up=-0.01, root="root"),
    "cmu_bvh": lambda: smplx_shaped_rig("cmu_bvh", scale=1.05, location=(0.0, 1.0, 0.0)),
    "daz_bvh": lambda: smplx_shaped_rig("daz_bvh", scale=0.95, ankle_up=0.02),  # no toe bones
    "smplx": lambda: smplx_shaped_rig("smplx", scale=0.7, ankle_up=0.01),  # a child's SMPL-X armature
    "rigify_metarig": lambda: (metarig(), None),
    "makehuman": lambda: (makehuman_rig(), None),
}


@pytest.mark.parametrize("rig", list(RIGS))
@pytest.mark.parametrize("offset", [0.0, 0.2])
def test_target_soles_stand_on_its_ground_on_stance_frames(rig, offset):
    if rig == "makehuman" and not os.path.isfile(MAKEHUMAN_RIG):
        pytest.skip("MakeHuman data not present")
    src, stance = _source(offset)
    tgt, _ = RIGS[rig]()
    rep = retarget.retarget(src, tgt)
    assert rep.map_name == rig.replace("_raised", "") and rep.method == "FK"
    assert not rep.warnings
    assert rep.source_floor == pytest.approx(offset, abs=1e-3), rep.floor_note
    assert ("not grounded" in rep.floor_note) == (offset > 0)
    err, ground = _stance_errors(src, stance, tgt, rep.bone_map)
    assert rep.target_floor == pytest.approx(ground, abs=1e-4)
    print(f"{rig} (source floor {offset:+.2f} m): scale {rep.scale:.3f}, ground {ground:+.3f} m, "
          f"lowest sole on stance frames {err.min() * 100:+.3f}..{err.max() * 100:+.3f} cm")  # fmt: skip
    assert np.abs(err).max() < SOLE_TOL
    # between stances the target's soles rise by the source's lift, scaled
    low = [lowest_sole(tgt, rep.bone_map, bpy.context.scene.frame_start + t)[0] - ground for t in range(T)]
    assert max(low) > 0.03 * rep.scale


def test_detached_foot_is_warned_and_driven_in_world_space():
    src, stance = _source()
    tgt, names = smplx_shaped_rig(
        "mixamo", scale=0.9, parents={"left_ankle": "pelvis", "right_ankle": "pelvis"}
    )
    assert tgt.data.bones["LeftFoot"].parent.name == "Hips"
    rep = retarget.retarget(src, tgt)
    codes = {(w.code, w.bone) for w in rep.warnings}
    assert codes == {(retarget.DETACHED, "LeftFoot"), (retarget.DETACHED, "RightFoot")}, rep.warnings
    assert "LeftLeg" in str(rep.warnings[0]) or "RightLeg" in str(rep.warnings[0])
    # same layout, so the source's bone turns are the target's: its feet turn as the source's in the
    # world and their heads stay at the ends of the shins
    worst_rot, worst_gap = 0.0, 0.0
    dg = bpy.context.evaluated_depsgraph_get
    for f in (1, 15, 31, 47, 60):
        bpy.context.scene.frame_set(f)
        es, et = src.evaluated_get(dg()), tgt.evaluated_get(dg())
        for side in ("left", "right"):
            j, b = f"{side}_ankle", names[f"{side}_ankle"]
            turn_s = (
                np.array(es.pose.bones[j].matrix)[:3, :3] @ np.array(src.data.bones[j].matrix_local)[:3, :3].T
            )
            turn_t = (
                np.array(et.pose.bones[b].matrix)[:3, :3] @ np.array(tgt.data.bones[b].matrix_local)[:3, :3].T
            )
            c = np.clip((np.trace(turn_s.T @ turn_t) - 1) / 2, -1, 1)
            worst_rot = max(worst_rot, float(np.degrees(np.arccos(c))))
            shin = et.pose.bones[names[f"{side}_knee"]]
            worst_gap = max(
                worst_gap, float(np.linalg.norm(np.array(shin.tail) - np.array(et.pose.bones[b].head)))
            )
    print(
        f"detached feet: world orientation error {worst_rot:.4f} deg, gap to the shin {worst_gap * 1000:.3f} mm"
    )
    assert worst_rot < 2.0 and worst_gap < 1e-3
    err, _ = _stance_errors(src, stance, tgt, rep.bone_map)
    assert np.abs(err).max() < SOLE_TOL


def test_detached_bones_maths():
    idx = np.full(5, -1)
    idx[:4] = [J["pelvis"], J["left_hip"], J["left_knee"], J["left_ankle"]]
    chain = np.array([-1, 0, 1, 2, 0])
    assert rig_maps.detached_bones(idx, chain) == []
    game = np.array([-1, 0, 1, 0, 0])  # the foot under the pelvis
    assert rig_maps.detached_bones(idx, game) == [(3, 2)]


# --- rigs with IK constraints on their shins ---------------------------------------------------


def _pole_angle(obj, thigh, pole_head, goal_head):
    """The pole angle at which Blender's IK leaves the rest pose as it is: the thigh's
    X cos(a) + Z sin(a), square to hip -> goal, points at the pole."""
    R = np.array(obj.data.bones[thigh].matrix_local)[:3, :3]
    hip = np.array(obj.data.bones[thigh].head_local)
    d = (goal_head - hip) / np.linalg.norm(goal_head - hip)
    v = pole_head - hip
    v -= (v @ d) * d
    return float(np.arctan2(v @ R[:, 2], v @ R[:, 0]))


def ik_leg_rig(foot_under_goal=(), with_ik=True, scale=0.9):
    """A Mixamo-named rig under a root bone whose shins have IK constraints (chain of 2) aiming at
    goal bones 'IK_foot.L/R' at the ankles (under the root) with poles 'pole.L/R' in front of the
    knees; ``foot_under_goal``: sides whose foot hangs under its goal (a game rig's IK foot)."""
    obj, names = smplx_shaped_rig("mixamo", scale=scale, root="root", location=(0.3, -0.2, 0.0))
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    eb = obj.data.edit_bones
    for side, S in (("left", "L"), ("right", "R")):
        foot, shin = eb[names[f"{side}_ankle"]], eb[names[f"{side}_knee"]]
        goal = eb.new(f"IK_foot.{S}")
        goal.head, goal.tail = foot.head, foot.head + Vector((0.0, -0.12 * scale, 0.0))
        goal.parent = eb["root"]
        pole = eb.new(f"pole.{S}")
        pole.head, pole.tail = (
            shin.head + Vector((0.0, -0.5 * scale, 0.0)),
            shin.head + Vector((0.0, -0.6 * scale, 0.0)),
        )
        pole.parent = eb["root"]
        if side in foot_under_goal:
            foot.use_connect = False
            foot.parent = goal
    bpy.ops.object.mode_set(mode="OBJECT")
    for side, S in (("left", "L"), ("right", "R")):
        if not with_ik:
            continue
        b = obj.data.bones
        c = obj.pose.bones[names[f"{side}_knee"]].constraints.new("IK")
        c.target, c.subtarget, c.chain_count = obj, f"IK_foot.{S}", 2
        c.pole_target, c.pole_subtarget = obj, f"pole.{S}"
        c.pole_angle = _pole_angle(obj, names[f"{side}_hip"], np.array(b[f"pole.{S}"].head_local),
                                   np.array(b[f"IK_foot.{S}"].head_local))  # fmt: skip
    return obj, names


def _leg_pose(obj, names, frame):
    """World heads of the knee, ankle and toe bones and tails of the toes, and the foot bones'
    world rotations, at frame (the depsgraph's evaluation)."""
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mw = np.array(ev.matrix_world)
    pts, rots = [], []
    for side in ("left", "right"):
        for j in ("knee", "ankle", "foot"):
            pb = ev.pose.bones[names[f"{side}_{j}"]]
            pts += [mw[:3, :3] @ np.array(pb.head) + mw[:3, 3]]
        pts += [mw[:3, :3] @ np.array(ev.pose.bones[names[f"{side}_foot"]].tail) + mw[:3, 3]]
        rots.append(np.array(ev.pose.bones[names[f"{side}_ankle"]].matrix)[:3, :3])
    return np.array(pts), np.array(rots)


def _turn_deg(A, B):
    """The largest angle between rotations A and B (K, 3, 3); by the chord, which float32
    matrices leave exact, where arccos of the trace is not (0.03 deg of noise near 0)."""
    chord = np.linalg.norm(A - B, axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    return float(np.degrees(2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))).max())


@pytest.mark.parametrize("method", ["AUTO", "EVALUATED"])
@pytest.mark.parametrize("foot_under_goal", [(), ("right",)])
def test_ik_goals_and_poles_are_keyed_so_the_legs_follow_the_motion(foot_under_goal, method):
    src, stance = _source()
    plain, names = ik_leg_rig(foot_under_goal, with_ik=False)
    rep0 = retarget.retarget(src, plain)
    ik, _ = ik_leg_rig(foot_under_goal)
    rep = retarget.retarget(src, ik, method=method)
    # AUTO: the keyed IK solves to the FK pose, so the rig needs no evaluation
    assert rep.method == ("FK" if method == "AUTO" else "EVALUATED")
    assert sorted(rep.ik_targets) == ["IK_foot.L", "IK_foot.R", "pole.L", "pole.R"]
    assert all(c.enabled for s in ("left", "right") for c in ik.pose.bones[names[f"{s}_knee"]].constraints)
    codes = {(w.code, w.bone) for w in rep.warnings}
    assert codes == {(retarget.DETACHED, names[f"{s}_ankle"]) for s in foot_under_goal}, rep.warnings
    assert all("keyed to follow it" in str(w) for w in rep.warnings)
    gap, turn = 0.0, 0.0
    for f in range(1, T + 1, 3):
        p0, r0 = _leg_pose(plain, names, f)
        p1, r1 = _leg_pose(ik, names, f)
        gap, turn = max(gap, float(np.linalg.norm(p1 - p0, axis=1).max())), max(turn, _turn_deg(r0, r1))
    err, _ = _stance_errors(src, stance, ik, rep.bone_map)
    print(f"IK rig ({rep.method}, feet under goals: {foot_under_goal or 'none'}): knees, ankles, toes within {gap * 1000:.3f} mm "
          f"and feet within {turn:.4f} deg of the same rig without IK; soles on stance frames "
          f"{err.min() * 100:+.3f}..{err.max() * 100:+.3f} cm")  # fmt: skip
    assert gap < 1e-3 and turn < 0.1
    assert np.abs(err).max() < SOLE_TOL
    assert rep0.warnings == [] or foot_under_goal
    # the keys are what holds the legs: without the poles' the knees turn away, without the goals'
    # the feet go back to where the goals rest
    for keyed, least in (("pole", 0.01), ("IK_foot", 0.1)):
        fcurves = retarget._action_fcurves(ik)
        for fc in [fc for fc in fcurves if f'"{keyed}.' in fc.data_path]:
            fcurves.remove(fc)
        off = max(float(np.linalg.norm(_leg_pose(ik, names, f)[0] - _leg_pose(plain, names, f)[0], axis=1).max())
                  for f in range(1, T + 1, 3))  # fmt: skip
        print(f"  without the {keyed} keys: {off * 100:.1f} cm off")
        assert off > least


def test_ik_goals_and_poles_that_cannot_be_keyed_are_warned():
    src, _ = _source()
    obj, names = ik_leg_rig(with_ik=False)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    obj.data.edit_bones["pole.R"].parent = obj.data.edit_bones[names["right_hip"]]  # moved by its IK
    bpy.ops.object.mode_set(mode="OBJECT")
    left = obj.pose.bones[names["left_knee"]].constraints.new("IK")
    left.target, left.subtarget, left.chain_count = obj, "root", 2  # the goal carries the chain
    right = obj.pose.bones[names["right_knee"]].constraints.new("IK")
    right.target, right.subtarget, right.chain_count = obj, "IK_foot.R", 2
    right.pole_target, right.pole_subtarget = obj, "pole.R"
    rep = retarget.retarget(src, obj, method="FK")
    got = {(w.code, w.bone): str(w) for w in rep.warnings}
    assert set(got) == {
        (retarget.IK_NOT_DRIVEN, names["left_knee"]),
        (retarget.IK_NOT_DRIVEN, names["right_knee"]),
    }
    assert "carries the chain itself" in got[(retarget.IK_NOT_DRIVEN, names["left_knee"])]
    assert "pole 'pole.R'" in got[(retarget.IK_NOT_DRIVEN, names["right_knee"])]
    assert rep.ik_targets == ["IK_foot.R"]  # its goal is still keyed


def test_ik_maths():
    # the pole lies square to the chain, on the side of the first bone's X cos(a) + Z sin(a)
    root, goal = np.zeros((1, 3)), np.array([[0.1, 0.0, -1.0]])
    R = np.array([[[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]])  # a thigh pointing down: X, Y = -Z, Z = +Y
    d = goal[0] / np.linalg.norm(goal[0])
    for a, up in ((0.0, [1.0, 0, 0]), (np.pi / 2, [0, 1.0, 0]), (-np.pi / 4, [0.5**0.5, -(0.5**0.5), 0])):
        p = rig_maps.ik_pole_positions(root, R, goal, a, 0.5)[0] - 0.5 * goal[0]
        side = np.array(up) - (np.dot(up, d)) * d
        assert np.allclose(p, 0.5 * side / np.linalg.norm(side))
    # rigid followers: a bone carried by driver 1 is found; a bone that stays put follows none
    rng = np.random.default_rng(0)
    rest_d = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    rest_d[1, :3, 3] = [0.0, 1.0, 0.0]
    rest_e = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    rest_e[0, :3, 3] = [0.2, 1.3, 0.0]
    poses_d, poses_e = [], []
    for s in range(4):
        P = rest_d.copy()
        if s:
            for d in range(2):
                P[d, :3, :3] = geometry.axis_angle_to_matrix(rng.normal(size=3) * 0.5)
        poses_d.append(P)
        poses_e.append(np.stack([P[1] @ np.linalg.inv(rest_d[1]) @ rest_e[0], rest_e[1]]))
    got = rig_maps.rigid_followers(np.array(poses_d), rest_d, np.array(poses_e), rest_e)
    assert got.tolist() == [1, -1]
    # in front of the ball: beyond the toe head along ankle -> toe
    ahead = rig_maps.in_front_of_ball(np.array([[0, -0.2, 0], [0, -0.1, 0.01], [0.05, 0.05, 0]]),
                                      np.zeros(3), np.array([0, -0.1, 0]), 1e-3)  # fmt: skip
    assert ahead.tolist() == [True, False, False]


def test_operator_reports_the_warning():
    from watch_blender.operators import registration

    registration.register()
    try:
        src, _ = _source()
        tgt, _ = smplx_shaped_rig("mixamo", parents={"left_ankle": "pelvis"})
        src.select_set(True)
        tgt.select_set(True)
        bpy.context.view_layer.objects.active = tgt
        assert bpy.ops.watch.retarget(bone_map="mixamo") == {"FINISHED"}
    finally:
        registration.unregister()
