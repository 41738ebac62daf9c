"""Retargeting with real bpy (watch_blender.addon.retarget) onto real rigs built in the test.

Source: the WATCH SMPL-X armature that scene_build makes from known motion. Targets: Rigify's
human metarig (A-pose arms, other proportions), an armature imported by Blender's own BVH importer
from a CMU-named BVH written here (A-pose, Euler bones), and, in a subprocess (Blender hangs at exit
after rigify_generate), a generated Rigify rig. Everything is compared on the depsgraph's evaluation.
"""

import json
import os
import subprocess
import sys
import tempfile
import textwrap

import numpy as np
import pytest
from known_motion import known_result

from watch_blender.core import errors, geometry, skeleton
from watch_blender.core.default_body import default_rest_joints

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="watch_retarget_"))
bpy = pytest.importorskip("bpy")
from blender_helpers import data_snapshot, fresh_file  # noqa: E402

from watch_blender.addon import retarget, scene_build  # noqa: E402

pytestmark = pytest.mark.blender
J = skeleton.JOINT_INDEX
LIMBS = [("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"), ("spine3", "neck"),
         ("left_collar", "left_shoulder")]  # fmt: skip
END_EFFECTORS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle", "head")
DIRECTION_TOL_DEG = 0.5  # limb segments, FK rigs: the maths is exact, this is float32 storage
POSITION_TOL = 0.12  # end effectors relative to the hips, in hip heights: proportions differ
SOLE_TOL = 0.01  # m: the lowest sole on the ground on stance frames (as tests/test_retarget_floor.py)


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file(empty=True)
    yield


def _source(T=40, seed=0):
    return scene_build.build_scene(known_result(T=T, seed=seed)).armature


def _heads(obj, names, frame):
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mw = np.array(ev.matrix_world)
    return np.array([mw[:3, :3] @ np.array(ev.pose.bones[n].head) + mw[:3, 3] for n in names])


def _angle(u, v):
    return float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))))


def _compare(src, tgt, bone_map, frames):
    """Max limb-direction error (deg) and end-effector position error (hip heights) over frames."""
    joints = [j for j in skeleton.JOINT_NAMES if j in bone_map]
    worst_dir, worst_pos = 0.0, 0.0
    for f in frames:
        s = dict(zip(skeleton.JOINT_NAMES, _heads(src, skeleton.JOINT_NAMES, f), strict=True))
        t = dict(zip(joints, _heads(tgt, [bone_map[j] for j in joints], f), strict=True))
        for a, b in LIMBS:
            if a in t and b in t:
                worst_dir = max(worst_dir, _angle(s[b] - s[a], t[b] - t[a]))
        hs, ht = 0.5 * (s["left_hip"] + s["right_hip"]), 0.5 * (t["left_hip"] + t["right_hip"])
        Hs = _leg(s)
        Ht = _leg(t)
        for e in END_EFFECTORS:
            if e in t:
                worst_pos = max(worst_pos, float(np.linalg.norm((t[e] - ht) / Ht - (s[e] - hs) / Hs)))
    return worst_dir, worst_pos


def _leg(p):
    return np.mean([np.linalg.norm(p[f"{s}_knee"] - p[f"{s}_hip"]) + np.linalg.norm(p[f"{s}_ankle"] - p[f"{s}_knee"])
                    for s in ("left", "right")])  # fmt: skip


def _metarig():
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    obj = bpy.context.active_object
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


# --- Rigify metarig --------------------------------------------------------------------------


def test_metarig_follows_source_and_gets_t_pose_arms():
    src = _source()
    meta = _metarig()
    arm = [np.array(meta.data.bones[n].head_local) for n in ("upper_arm.L", "forearm.L")]
    assert _angle(arm[1] - arm[0], np.array([1.0, 0, 0])) > 20.0  # the metarig's rest is an A-pose
    rep = retarget.retarget(src, meta)
    assert rep.map_name == "rigify_metarig" and rep.method == "FK"
    assert rep.scale == pytest.approx(
        _leg_rest(meta, rep.bone_map) / _leg_rest(src, {n: n for n in J}), rel=1e-6
    )
    d, p = _compare(src, meta, rep.bone_map, (1, 13, 27, 40))
    print(f"metarig: direction error {d:.4f} deg, end-effector error {p:.4f} hip heights")
    assert d < DIRECTION_TOL_DEG and p < POSITION_TOL
    # the bake is a new action on the target, and the map it used is stored as editable JSON
    assert meta.animation_data.action is rep.action and rep.action.name in bpy.data.actions
    assert json.loads(meta[retarget.MAP_PROPERTY])["bones"]["left_hip"] == "thigh.L"


def _leg_rest(obj, bone_map):
    b = obj.data.bones
    return _leg({j: np.array(b[bone_map[j]].head_local) for j in ("left_hip", "left_knee", "left_ankle",
                 "right_hip", "right_knee", "right_ankle")})  # fmt: skip


def test_source_at_rest_gives_the_a_pose_rig_horizontal_arms():
    src = _source(T=3)
    src.animation_data.action = None  # the source stands in its rest (T) pose
    for pb in src.pose.bones:
        pb.rotation_quaternion, pb.location = (1, 0, 0, 0), (0, 0, 0)
    meta = _metarig()
    retarget.retarget(src, meta, frame_start=1, frame_end=3)
    h = _heads(meta, ["upper_arm.L", "forearm.L", "hand.L", "upper_arm.R", "forearm.R"], 2)
    assert _angle(h[1] - h[0], np.array([1.0, 0, 0])) < DIRECTION_TOL_DEG
    assert _angle(h[2] - h[1], np.array([1.0, 0, 0])) < DIRECTION_TOL_DEG
    assert _angle(h[4] - h[3], np.array([-1.0, 0, 0])) < DIRECTION_TOL_DEG


def test_stored_map_edit_and_errors_leave_the_scene_as_it_was():
    src = _source(T=10)
    meta = _metarig()
    retarget.retarget(src, meta)
    data = json.loads(meta[retarget.MAP_PROPERTY])
    del data["bones"]["left_collar"]  # the user edits the stored map
    meta[retarget.MAP_PROPERTY] = json.dumps(data)
    rep = retarget.retarget(src, meta, bone_map="STORED")
    assert "left_collar" not in rep.bone_map and rep.map_name == "stored"
    before = data_snapshot()
    action = meta.animation_data.action
    with pytest.raises(errors.InputFormatError, match="pelvis"):
        retarget.retarget(src, meta, bone_map={"left_hip": "thigh.L"})
    with pytest.raises(errors.InputFormatError, match="built-in rig"):
        cube_arm = bpy.data.objects.new("Plain", bpy.data.armatures.new("Plain"))
        bpy.context.scene.collection.objects.link(cube_arm)
        retarget.retarget(src, cube_arm)
    with pytest.raises(errors.InputFormatError, match="SMPL-X"):
        retarget.retarget(meta, src)
    after = data_snapshot()
    after["objects"].discard("Plain"), after["armatures"].discard("Plain")
    assert after == before and meta.animation_data.action is action


def test_operator_runs_on_the_selection():
    from watch_blender.operators import registration

    registration.register()
    try:
        src = _source(T=8)
        meta = _metarig()
        src.select_set(True)
        meta.select_set(True)
        bpy.context.view_layer.objects.active = meta
        assert bpy.ops.watch.retarget(bone_map="rigify_metarig") == {"FINISHED"}
        assert meta.animation_data.action is not None and retarget.MAP_PROPERTY in meta
    finally:
        registration.unregister()


def test_foot_lock_reduces_sliding_during_contact():
    src = _source(T=60, seed=2)
    meta = _metarig()
    # contact spans: the left ankle is down on frames 10-29, the right on 35-54
    for prop in retarget.CONTACT_PROPS:
        fc = (
            src.animation_data.action.layers[0]
            .strips[0]
            .channelbag(src.animation_data.action_slot)
            .fcurves.find(f'["{prop}"]')
        )
        values = np.zeros(60)
        if prop.endswith("left_ankle"):
            values[9:29] = 1.0
        if prop.endswith("right_ankle"):
            values[34:54] = 1.0
        fc.keyframe_points.foreach_set(
            "co", np.stack([np.arange(1, 61), values], -1).ravel().astype(np.float32)
        )
        fc.update()

    def slide(bone, a, b):
        h = np.array([_heads(meta, [bone], f)[0] for f in range(a, b + 1)])
        return float(np.linalg.norm(h[:, :2] - h[0, :2], axis=1).max())

    retarget.retarget(src, meta, foot_lock=False)
    free = slide("foot.L", 10, 29), slide("foot.R", 35, 54)
    retarget.retarget(src, meta, foot_lock=True)
    locked = slide("foot.L", 10, 29), slide("foot.R", 35, 54)
    print(f"foot slide during contact (m): free {free}, locked {locked}")
    assert max(locked) < 1e-3 < min(free)


# --- a BVH rig through Blender's importer -----------------------------------------------------

_BVH_CHAINS = [  # (name, SMPL-X joint or (joint_a, joint_b) for a midpoint, parent)
    ("Hips", "pelvis", None), ("LHipJoint", ("pelvis", "left_hip"), "Hips"), ("LeftUpLeg", "left_hip", "LHipJoint"),
    ("LeftLeg", "left_knee", "LeftUpLeg"), ("LeftFoot", "left_ankle", "LeftLeg"), ("LeftToeBase", "left_foot", "LeftFoot"),
    ("RHipJoint", ("pelvis", "right_hip"), "Hips"), ("RightUpLeg", "right_hip", "RHipJoint"),
    ("RightLeg", "right_knee", "RightUpLeg"), ("RightFoot", "right_ankle", "RightLeg"),
    ("RightToeBase", "right_foot", "RightFoot"), ("LowerBack", "spine1", "Hips"), ("Spine", "spine2", "LowerBack"),
    ("Spine1", "spine3", "Spine"), ("Neck", "neck", "Spine1"), ("Neck1", ("neck", "head"), "Neck"),
    ("Head", "head", "Neck1"), ("LeftShoulder", "left_collar", "Spine1"), ("LeftArm", "left_shoulder", "LeftShoulder"),
    ("LeftForeArm", "left_elbow", "LeftArm"), ("LeftHand", "left_wrist", "LeftForeArm"),
    ("RightShoulder", "right_collar", "Spine1"), ("RightArm", "right_shoulder", "RightShoulder"),
    ("RightForeArm", "right_elbow", "RightArm"), ("RightHand", "right_wrist", "RightForeArm"),
]  # fmt: skip


def write_cmu_bvh(path, scale=1.1, arm_drop_deg=40.0, frames=3):
    """A CMU/MotionBuilder-named BVH (Y up, Z forward, X to the left: SMPL-X's S) in an A-pose."""
    rest = default_rest_joints() * scale
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pivot = rest[J[f"{side}_shoulder"]].copy()
        R = geometry.rot_z(-sign * np.radians(arm_drop_deg))  # about S's forward axis: hands go down
        for n in ("elbow", "wrist"):
            rest[J[f"{side}_{n}"]] = pivot + R @ (rest[J[f"{side}_{n}"]] - pivot)
    pos = {}
    for name, src, _ in _BVH_CHAINS:
        pos[name] = rest[J[src]] if isinstance(src, str) else 0.5 * (rest[J[src[0]]] + rest[J[src[1]]])
    children = {}
    for name, _, parent in _BVH_CHAINS:
        children.setdefault(parent, []).append(name)
    lines = ["HIERARCHY"]

    def emit(name, parent, depth):
        pad = "  " * depth
        off = pos[name] - (pos[parent] if parent else 0.0)
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        ch = (
            "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            if parent is None
            else "3 Zrotation Xrotation Yrotation"
        )
        lines.append(f"{pad}  CHANNELS {ch}")
        kids = children.get(name, [])
        for k in kids:
            emit(k, name, depth + 1)
        if not kids:
            end = ["  End Site", "  {", "    OFFSET 0.000000 0.050000 0.000000", "  }"]
            lines.extend(pad + e for e in end)
        lines.append(pad + "}")

    emit("Hips", None, 0)
    n_ch = 6 + 3 * (len(_BVH_CHAINS) - 1)
    p = pos["Hips"]
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    lines += [" ".join([f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"] + ["0.0"] * (n_ch - 3))] * frames
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


def test_bvh_imported_rig_follows_source(tmp_path):
    src = _source()
    path = write_cmu_bvh(tmp_path / "cmu_names.bvh")
    bpy.ops.import_anim.bvh(filepath=str(path), global_scale=1.0)
    bvh = bpy.context.active_object
    assert bvh.type == "ARMATURE" and bvh.animation_data.action is not None
    assert bvh.pose.bones["LeftArm"].rotation_mode != "QUATERNION"  # the importer's Euler bones
    rep = retarget.retarget(src, bvh, frame_start=1, frame_end=40)
    assert rep.map_name == "cmu_bvh" and rep.scale == pytest.approx(1.1, rel=1e-3)
    d, p = _compare(src, bvh, rep.bone_map, (1, 13, 27, 40))
    print(f"BVH rig: direction error {d:.4f} deg, end-effector error {p:.4f} hip heights")
    assert d < DIRECTION_TOL_DEG and p < POSITION_TOL


# --- a generated Rigify rig (subprocess) ------------------------------------------------------

_RIGIFY_SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    sys.path[:0] = [{repo!r}, {tests!r}]
    os.environ["BLENDER_USER_RESOURCES"] = {res!r}
    import bpy, addon_utils, numpy as np
    import test_blender_retarget as t
    from watch_blender.addon import retarget
    from watch_blender.core import rig_maps
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    src = t._source(T=24)
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    bpy.ops.pose.rigify_generate()
    bpy.ops.object.mode_set(mode="OBJECT")
    rig = bpy.data.objects["rig"]
    rep = retarget.retarget(src, rig)
    org = {{j: "ORG-" + b for j, b in rig_maps.BUILTIN_MAPS["rigify_metarig"].items()}}
    d, p = t._compare(src, rig, org, (1, 12, 24))
    import test_retarget_floor as tf
    soles = {{}}
    for offset in (0.0, 0.2):  # a grounded source and one standing 20 cm above its floor
        src2, stance = tf._source(offset)
        rep2 = retarget.retarget(src2, rig)
        sole, _ = tf._stance_errors(src2, stance, rig, org)
        soles[offset] = dict(range=[float(sole.min()), float(sole.max())], source_floor=rep2.source_floor,
                             floors=[rep2.target_floor, tf.lowest_sole(rig, org, 1)[1]])
    print("RESULT " + json.dumps(dict(map=rep.map_name, method=rep.method, d=d, p=p, calib=rep.calibration[1],
                                      settings=rep.rig_settings, warnings=[str(w) for w in rep.warnings],
                                      soles=soles)), flush=True)
    os._exit(0)  # Blender hangs at interpreter exit after rigify_generate
    """
)


def test_generated_rigify_rig_deform_chain_follows_source(tmp_path):
    here = os.path.dirname(os.path.abspath(__file__))
    script = tmp_path / "rigify_check.py"
    script.write_text(
        _RIGIFY_SCRIPT.format(repo=os.path.dirname(here), tests=here, res=str(tmp_path / "res"))
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    line = next((x for x in out.stdout.splitlines() if x.startswith("RESULT ")), None)
    assert line is not None, out.stdout[-2000:] + out.stderr[-2000:]
    res = json.loads(line[7:])
    print(f"generated Rigify rig: {res}")
    assert res["map"] == "rigify_generated" and res["method"] == "EVALUATED"
    assert res["calib"] < 0.01  # every control's parent follows the mapped controls rigidly
    assert res["d"] < DIRECTION_TOL_DEG and res["p"] < POSITION_TOL
    assert any("IK_FK" in s for s in res["settings"])
    assert res["warnings"] == []  # every control hangs under its parent joint's control
    # a walk: the lowest sole of the ORG feet (heel bone included) on the ground at stance frames.
    # The retarget stands on the bones the calibration sees move rigidly with the FK foot controls
    # (ORG foot, toe and heel among them), so its ground is the ORG feet's
    for offset, s in res["soles"].items():
        assert s["floors"][0] == pytest.approx(s["floors"][1], abs=1e-4), s
        assert s["source_floor"] == pytest.approx(float(offset), abs=1e-3)
        assert max(abs(e) for e in s["range"]) < SOLE_TOL, s
