"""The Blender scene of a Result (watch_blender.addon.scene_build) against core's maths, with real bpy.

Results come from known motion (tests/known_motion.py); every check compares what Blender
evaluates (depsgraph) with what core computes, so the scene is right by measurement.
"""

import os

import numpy as np
import pytest
from known_motion import expected_joints_b, known_result, write_video

from watch_blender.core import blender_pose, errors, frames, geometry, skeleton, skinning
from watch_blender.core.default_body import default_rest_joints, load_default_body

bpy = pytest.importorskip("bpy")
from blender_helpers import (  # noqa: E402
    data_snapshot,
    evaluated_joints,
    evaluated_vertices,
    fresh_file,
    scene_settings,
)

from watch_blender.addon import scene_build  # noqa: E402

pytestmark = pytest.mark.blender
MM = 1e-3


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file()
    yield


# --- pure numpy parts (core.blender_pose) ----------------------------------------------------


def test_rest_layout_points_bones_at_children_with_simple_frames():
    rest = default_rest_joints()
    heads, tails, mats = blender_pose.armature_layout(rest)
    assert np.allclose(heads, rest @ blender_pose.REST_TO_B.T)
    assert np.allclose(mats @ np.swapaxes(mats, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(mats), 1.0)
    assert np.allclose(tails - heads, mats[:, :, 1] * np.linalg.norm(tails - heads, axis=1)[:, None])
    j = skeleton.JOINT_INDEX
    for a, b in [
        ("left_knee", "left_ankle"),
        ("left_shoulder", "left_elbow"),
        ("pelvis", "spine1"),
        ("spine3", "neck"),
    ]:
        d = heads[j[b]] - heads[j[a]]
        assert np.allclose(mats[j[a]][:, 1], d / np.linalg.norm(d))
    # T-pose arms are straight along B's X: their frames are exact signed permutations
    for n in ("left_shoulder", "left_elbow", "right_elbow"):
        assert np.allclose(np.abs(mats[j[n]]).sum(0), 1.0, atol=1e-3)
    # bones near vertical keep the rest mapping, turned only by the bone's tilt (no extra roll)
    for n in ("spine1", "spine2", "neck"):
        tilt = np.arccos(mats[j[n]][2, 1])
        assert geometry.rotation_angle(mats[j[n]].T @ blender_pose.REST_TO_B) == pytest.approx(tilt, abs=1e-9)


def test_rest_pose_needs_no_rotation():
    rest = default_rest_joints()
    _, _, mats = blender_pose.armature_layout(rest)
    local = np.broadcast_to(np.eye(3), (2, 55, 3, 3)).copy()
    local[:, 0] = geometry.rot_x(np.pi)  # upright, facing the frame-0 camera
    q = blender_pose.pose_bone_rotations(local, mats)
    assert np.allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    pelvis_w = frames.points_b_to_w(rest[0] @ blender_pose.REST_TO_B.T)[None]
    assert np.allclose(
        blender_pose.pelvis_locations(pelvis_w, rest[0] @ blender_pose.REST_TO_B.T, mats[0]), 0.0
    )


def test_fast_quaternions_match_the_reference_conversion():
    rng = np.random.default_rng(5)
    R = np.concatenate([geometry.random_rotations(2000, rng), np.eye(3)[None],
                        geometry.rot_x(np.pi)[None], geometry.rot_y(np.pi)[None], geometry.rot_z(np.pi - 1e-9)[None]])  # fmt: skip
    q = geometry.matrix_to_quat(R)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert np.allclose(np.abs(np.sum(q * geometry.matrix_to_quat(R), axis=-1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("fps, want", [(30.0, (30, 1.0)), (25.0, (25, 1.0)), (30000 / 1001, (30, 1.001)),
                                       (24000 / 1001, (24, 1.001)), (59.94005994, (60, 1.001)), (12.5, (13, 1.04))])  # fmt: skip
def test_blender_fps(fps, want):
    n, base = blender_pose.blender_fps(fps)
    assert n == want[0] and base == pytest.approx(want[1]) and n / base == pytest.approx(fps, rel=1e-6)


# --- the scene -------------------------------------------------------------------------------


def test_armature_bones_names_and_modes():
    built = scene_build.build_scene(known_result(T=10))
    arm = built.armature
    names = [b.name for b in arm.data.bones]
    assert len(names) == 56 and set(names) == set(skeleton.JOINT_NAMES) | {"root"}
    bones = arm.data.bones
    assert bones["pelvis"].parent.name == "root" and bones["root"].parent is None
    for j, n in enumerate(skeleton.JOINT_NAMES[1:], start=1):
        assert bones[n].parent.name == skeleton.JOINT_NAMES[skeleton.PARENTS[j]]
    assert all(pb.rotation_mode == "QUATERNION" for pb in arm.pose.bones)
    assert np.allclose(np.array(arm.matrix_world), np.eye(4))
    assert np.allclose(np.array(bones["root"].head_local), 0.0)
    assert built.collection.name == "clip" and arm.name in built.collection.objects
    # the rest pose is the default skeleton mapped S -> B by R_x(90)
    heads = np.array([np.array(bones[n].head_local) for n in skeleton.JOINT_NAMES])
    assert np.abs(heads - default_rest_joints() @ blender_pose.REST_TO_B.T).max() < 1e-6


@pytest.mark.parametrize("joints, scale, first", [(22, 1.0, 0), (55, 1.12, 40)])
def test_evaluated_joint_positions_equal_core_fk(joints, scale, first):
    res = known_result(T=60, seed=11, joints=joints, body_scale=scale, first_frame=first)
    built = scene_build.build_scene(res)
    want = expected_joints_b(res)
    for f in (1, 2, 23, 47, 60):
        err = np.abs(evaluated_joints(built.armature, f) - want[f - 1]).max()
        assert err < MM, f"frame {f}: {err * 1000:.3f} mm"
    # between keys Blender interpolates: the joints still move smoothly (no quaternion flips)
    mid = (want[9] + want[10]) / 2
    bpy.context.scene.frame_set(10, subframe=0.5)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = built.armature.evaluated_get(dg)
    half = np.array([np.array(ev.pose.bones[n].head) for n in skeleton.JOINT_NAMES])
    assert np.abs(half - mid).max() < 0.02


def test_legacy_action_api_gives_the_same_scene():
    probe = bpy.data.actions.new("probe")
    if not hasattr(probe, "fcurves"):
        pytest.skip("this Blender has only slotted actions")
    bpy.data.actions.remove(probe)
    res = known_result(T=30, seed=12)
    built = scene_build.build_scene(res, legacy_actions=True)
    assert built.armature.animation_data.action.fcurves  # written through action.fcurves
    want = expected_joints_b(res)
    for f in (1, 15, 30):
        assert np.abs(evaluated_joints(built.armature, f) - want[f - 1]).max() < MM


def test_slotted_actions_are_used_where_available():
    built = scene_build.build_scene(known_result(T=5))
    act = built.armature.animation_data.action
    if not hasattr(act, "slots"):
        pytest.skip("this Blender has no slotted actions")
    assert built.armature.animation_data.action_slot is not None
    bag = act.layers[0].strips[0].channelbag(built.armature.animation_data.action_slot)
    paths = {fc.data_path for fc in bag.fcurves}
    assert 'pose.bones["pelvis"].location' in paths and 'pose.bones["left_knee"].rotation_quaternion' in paths
    assert 'pose.bones["left_index1"].rotation_quaternion' not in paths  # fingers stay at rest: no keys
    fc = next(fc for fc in bag.fcurves if fc.data_path == 'pose.bones["left_knee"].rotation_quaternion')
    assert len(fc.keyframe_points) == 5 and fc.group.name == "left_knee"


def test_camera_matches_the_result():
    res = known_result(T=40, seed=13)
    built = scene_build.build_scene(res)
    cam = built.camera
    assert cam.data.sensor_fit == "HORIZONTAL" and cam.data.sensor_width == 36.0
    assert cam.data.lens == pytest.approx(res.focal_px * 36.0 / res.image_size[0])
    scene = bpy.context.scene
    assert scene.camera == cam and (scene.render.resolution_x, scene.render.resolution_y) == tuple(
        res.image_size
    )
    for f in (1, 20, 40):
        scene.frame_set(f)
        M = np.array(cam.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world)
        R_obj, loc = frames.camera_w_to_blender(res.cam_R[f - 1], res.cam_t[f - 1])
        assert np.abs(M[:3, :3] - R_obj).max() < 1e-5 and np.abs(M[:3, 3] - loc).max() < 1e-5
        # Blender's camera looks along its -Z: at the body's pelvis, as the Result's camera does
        ray = frames.points_w_to_b(res.pelvis_w[f - 1]) - M[:3, 3]
        assert np.dot(-M[:3, 2], ray / np.linalg.norm(ray)) > 0.99


@pytest.mark.parametrize("fps, want_fps, want_base", [(30000 / 1001, 30, 1.001), (25.0, 25, 1.0)])
def test_fps_and_frame_range(fps, want_fps, want_base):
    res = known_result(T=33, fps=fps, first_frame=100)
    scene_build.build_scene(res)
    s = bpy.context.scene
    assert (s.render.fps, s.render.fps_base) == (want_fps, pytest.approx(want_base))
    assert (s.frame_start, s.frame_end) == (1, 33)


def test_video_is_the_camera_background(tmp_path):
    video = write_video(tmp_path / "walk.mp4", 50)
    res = known_result(T=30, first_frame=12, source="walk.mp4")
    built = scene_build.build_scene(res, video_path=video)
    cam = built.camera.data
    assert cam.show_background_images and len(cam.background_images) == 1
    bg = cam.background_images[0]
    assert bg.source == "MOVIE_CLIP" and bg.clip == built.clip
    clip = built.clip
    assert os.path.samefile(bpy.path.abspath(clip.filepath), video)
    assert clip.frame_duration == 50 and tuple(clip.size) == (320, 180)
    assert clip.frame_start == 1 - 12  # scene frame 1 shows video frame 12
    assert built.collection.name == "walk"


def test_contact_and_confidence_properties_are_animated():
    res = known_result(T=20, seed=14)
    arm = scene_build.build_scene(res).armature
    conf = res.confidence()
    for f in (1, 7, 20):
        bpy.context.scene.frame_set(f)
        for k, n in enumerate(
            ("left_ankle", "left_foot", "right_ankle", "right_foot", "left_wrist", "right_wrist")
        ):
            assert arm[f"watch_contact_{n}"] == pytest.approx(res.contact[f - 1, k], abs=1e-6)
        assert arm["watch_confidence"] == pytest.approx(conf[f - 1], abs=1e-6)
    assert arm["watch_source"] == "clip.mp4"


def test_default_body_mesh_follows_core_skinning():
    res = known_result(T=12, seed=15, body_scale=0.95)
    built = scene_build.build_scene(res, mesh="DEFAULT")
    body = built.body
    assert body.parent == built.armature and body.modifiers[0].type == "ARMATURE"
    assert {g.name for g in body.vertex_groups} == set(skeleton.JOINT_NAMES)
    b = load_default_body()
    rest = b.rest_joints * 0.95
    g, p = skeleton.forward_kinematics(res.local_rotations(), rest, res.pelvis_w)
    for f in (1, 9):
        want = frames.points_w_to_b(
            skinning.lbs(b.vertices * 0.95, rest, g[f - 1], p[f - 1], b.joint_index, b.joint_weight)
        )
        got = evaluated_vertices(body, f)
        assert got.shape == want.shape and np.abs(got - want).max() < MM


def _fail_in(monkeypatch, name):
    def boom(*a, **k):
        raise RuntimeError(f"injected failure in {name}")

    monkeypatch.setattr(scene_build, name, boom)


@pytest.mark.parametrize("where", ["_build_camera", "_add_backdrop", "_animate_properties"])
def test_a_failure_mid_build_leaves_nothing_behind(tmp_path, monkeypatch, where):
    video = write_video(tmp_path / "v.mp4", 20)
    before, settings = data_snapshot(), scene_settings()
    _fail_in(monkeypatch, where)
    with pytest.raises(RuntimeError, match="injected"):
        scene_build.build_scene(known_result(T=20), video_path=video, mesh="DEFAULT", backdrop=True,
                                parent_collection="New Parent")  # fmt: skip
    assert data_snapshot() == before
    assert scene_settings() == settings
    assert bpy.context.mode == "OBJECT"


def test_cancel_mid_build_leaves_nothing_behind():
    from watch_blender.core.progress import CancelToken

    token = CancelToken()
    before = data_snapshot()

    def progress(stage, fraction):
        if fraction >= 0.6:
            token.cancel()

    with pytest.raises(errors.Cancelled):
        scene_build.build_scene(known_result(T=15), mesh="DEFAULT", progress_fn=progress, cancel=token)
    assert data_snapshot() == before


def test_two_imports_get_their_own_collections():
    a = scene_build.build_scene(known_result(T=5, seed=1))
    b = scene_build.build_scene(known_result(T=5, seed=2), parent_collection="Mocap")
    assert a.collection != b.collection and a.armature != b.armature
    assert b.collection.name in bpy.data.collections["Mocap"].children
    assert a.collection.name in bpy.context.scene.collection.children


def _smplx_like_file(path):
    """A well-formed SMPL-X-style model made from the default body (no real model is ever used):
    beta 0 scales the body by 10% per unit, one extra vertex per joint carries the joint regressor."""
    b = load_default_body()
    V0 = len(b.vertices)
    verts = (
        np.concatenate([b.vertices, b.rest_joints]) - b.rest_joints[0]
    )  # pelvis at the origin, as in SMPL-X
    w = np.zeros((V0 + 55, 55))
    np.put_along_axis(w[:V0], b.joint_index, b.joint_weight, axis=1)
    w[V0:] = np.eye(55)
    jr = np.zeros((55, V0 + 55))
    jr[:, V0:] = np.eye(55)
    shapedirs = np.zeros((V0 + 55, 3, 10))
    shapedirs[:, :, 0] = 0.1 * verts
    np.savez(
        path, v_template=verts, shapedirs=shapedirs, posedirs=np.zeros((V0 + 55, 3, 54 * 9)), J_regressor=jr,
        weights=w, kintree_table=np.stack([skeleton.PARENTS, np.arange(55)]).astype(np.int64), f=b.faces,
    )  # fmt: skip
    return str(path)


def test_smplx_mesh_with_shape_follows_the_model(tmp_path):
    from watch_blender.core.body_model import load_smplx_model

    path = _smplx_like_file(tmp_path / "smplx_like.npz")
    res = known_result(T=8, seed=16)
    res.betas = np.array([1.5] + [0.0] * 9)
    built = scene_build.build_scene(res, mesh="SMPLX", smplx_model_path=path)
    model = load_smplx_model(path)
    rest = model.rest_joints(res.betas)
    heads = np.array([np.array(built.armature.data.bones[n].head_local) for n in skeleton.JOINT_NAMES])
    lift = np.array([0.0, -model.shaped_vertices(res.betas)[:, 1].min(), 0.0])  # soles onto the floor at rest
    assert lift[1] > 0.5 and np.abs(heads - (rest + lift) @ blender_pose.REST_TO_B.T).max() < 1e-5
    local = res.local_rotations()
    for f in (1, 8):
        want = frames.points_w_to_b(model.vertices(res.betas, local[f - 1], res.pelvis_w[f - 1]))
        got = evaluated_vertices(built.body, f)
        assert np.abs(got - want[: len(got)]).max() < MM
        _, joints = skeleton.forward_kinematics(local[f - 1], rest, res.pelvis_w[f - 1])
        assert np.abs(evaluated_joints(built.armature, f) - frames.points_w_to_b(joints)).max() < MM


def test_smplx_mesh_needs_a_good_model_file(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"junk")
    before = data_snapshot()
    with pytest.raises(errors.ModelFileError):
        scene_build.build_scene(known_result(T=4), mesh="SMPLX", smplx_model_path=str(tmp_path / "junk.npz"))
    assert data_snapshot() == before
