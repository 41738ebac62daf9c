"""Preferences, the sidebar panel, the import summary and the export (BVH / FBX / Result .npz).

Exports are checked by re-importing them with Blender's own importers: same bone names, joint
positions through the depsgraph within 1 cm of the imported armature on sampled frames.
"""

import inspect
import os
from types import SimpleNamespace

import numpy as np
import pytest
from known_motion import expected_joints_b, known_result, write_video

from watch_blender.core import errors
from watch_blender.core.import_options import ImportOptions
from watch_blender.core.result import load_result, save_result

bpy = pytest.importorskip("bpy")
from blender_helpers import data_snapshot, evaluated_joints, fresh_file, registered_addon  # noqa: E402

from watch_blender.addon import api, cli, export, import_summary, panel, preferences  # noqa: E402

pytestmark = pytest.mark.blender
SAMPLED = (1, 9, 23, 40)
TOL_M = 0.01


@pytest.fixture(scope="module", autouse=True)
def registered():
    with registered_addon("exptest", preferences=True):
        yield


@pytest.fixture(autouse=True)
def _fresh():
    fresh_file()


@pytest.fixture
def imported(tmp_path):
    res = known_result(T=40, seed=5, source="walk.mp4")
    video = write_video(tmp_path / "walk.mp4", 40)
    info = api.import_result(res, video_path=video, mesh="DEFAULT")
    return res, info, bpy.data.objects[info["armature"]]


def _new_objects(before: set[str]) -> list:
    return [o for o in bpy.data.objects if o.name not in before]


def _joint_error(a, b, frames=SAMPLED) -> float:
    return max(np.abs(evaluated_joints(a, f) - evaluated_joints(b, f)).max() for f in frames)


# --- preferences -------------------------------------------------------------------------------


def test_preferences_check_the_smplx_file_when_it_is_chosen(tmp_path):
    from test_body_model import synthetic_arrays

    prefs = preferences.get()
    assert prefs is not None
    prefs.smplx_model_path = str(tmp_path / "missing.npz")
    assert "not found" in prefs.smplx_status and not prefs.smplx_status.startswith(preferences.OK_PREFIX)
    (tmp_path / "notes.npz").write_text("not an archive")
    prefs.smplx_model_path = str(tmp_path / "notes.npz")
    assert "not a usable SMPL-X model" in prefs.smplx_status
    smpl = synthetic_arrays()
    smpl["kintree_table"] = smpl["kintree_table"][:, :24]  # an SMPL (24-joint) file, not SMPL-X
    np.savez(tmp_path / "smpl.npz", **smpl)
    prefs.smplx_model_path = str(tmp_path / "smpl.npz")
    assert "kintree_table has 24 joints" in prefs.smplx_status
    np.savez(tmp_path / "smplx.npz", **synthetic_arrays())
    prefs.smplx_model_path = str(tmp_path / "smplx.npz")
    assert prefs.smplx_status.startswith(preferences.OK_PREFIX)
    assert preferences.smplx_model_path() == str(tmp_path / "smplx.npz")
    prefs.smplx_model_path = ""
    assert prefs.smplx_status == ""


def test_the_default_mesh_is_the_cc0_body_everywhere():
    """One default (core.import_options.ImportOptions.mesh), read by the preferences, both operators'
    properties, the CLI and the API: the bundled CC0 body."""
    assert ImportOptions().mesh == preferences.DEFAULT_MESH == "DEFAULT"
    assert preferences.get().default_mesh == preferences.default_mesh() == "DEFAULT"
    for op in (bpy.ops.import_scene.watch_video, bpy.ops.import_scene.watch_result):
        assert op.get_rna_type().properties["mesh"].default == "DEFAULT", op
    parser = cli.build_parser()
    for argv in (["import", "clip.mp4", "--out", "clip.blend"], ["import-result", "r.npz"]):
        assert cli.MESH_CHOICES[parser.parse_args(argv).mesh] == "DEFAULT", argv
    assert inspect.signature(api.import_result).parameters["mesh"].default == "DEFAULT"


def test_the_import_switches_default_to_core_s_options_everywhere():
    """Foot locking, leg IK, camera fusion and the camera source: one default each
    (core.import_options.ImportOptions), read by the preferences, the operator and the CLI."""
    opts = ImportOptions()
    props = bpy.ops.import_scene.watch_video.get_rna_type().properties
    pref_props = preferences.get().bl_rna.properties
    for name in ("foot_lock", "pin_feet", "camera_fusion", "camera_motion"):
        want = getattr(opts, name)
        assert props[name].default == want and pref_props[f"default_{name}"].default == want, name
        assert getattr(preferences, f"default_{name}")() == want, name
    a = cli.build_parser().parse_args(["import", "clip.mp4", "--out", "clip.blend"])
    assert (a.foot_lock, a.pin_feet, a.camera_fusion) == (opts.foot_lock, opts.pin_feet, opts.camera_fusion)
    assert cli.CAMERA_CHOICES[a.camera] == opts.camera_motion
    a = cli.build_parser().parse_args(["import", "c.mp4", "--out", "c.blend", "--no-foot-lock", "--pin-feet",
                                       "--no-camera-fusion"])  # fmt: skip
    assert (a.foot_lock, a.pin_feet, a.camera_fusion) == (False, True, False)


def test_preference_defaults_reach_the_operator_and_the_api(tmp_path, monkeypatch):
    prefs = preferences.get()
    prefs.default_camera_motion, prefs.default_mesh, prefs.threads = "STATIC", "NONE", 1
    assert preferences.default_pin_feet() is False and preferences.default_camera_fusion() is True
    prefs.default_pin_feet, prefs.default_camera_fusion = True, False
    try:
        assert (preferences.default_camera_motion(), preferences.default_mesh(), preferences.threads()) == (
            "STATIC", "NONE", 1,
        )  # fmt: skip
        assert preferences.default_pin_feet() is True and preferences.default_camera_fusion() is False
        seen = {}

        def fake(path, options, progress_fn, cancel, info=None):
            seen["threads"] = options.threads
            return known_result(T=8, source=os.path.basename(path))

        from watch_blender.addon import job_runner

        monkeypatch.setattr(job_runner, "run_pipeline", fake)
        api.import_video(write_video(tmp_path / "t.mp4", 8), camera_motion="STATIC")
        assert seen["threads"] == 1
    finally:
        prefs.default_camera_motion, prefs.threads = "ESTIMATE", 0
        prefs.default_mesh = preferences.DEFAULT_MESH
        prefs.default_pin_feet, prefs.default_camera_fusion = False, True


def test_first_run_checks_name_what_is_missing(monkeypatch, tmp_path):
    from watch_blender.core.model import model_file

    monkeypatch.setattr(model_file, "DEFAULT_MODEL", tmp_path / "watch_small.onnx")
    checks = dict((text, ok) for ok, text in preferences.first_run_checks())
    assert checks["The bundled WATCH network is missing (watch_small.onnx): reinstall the add-on"] is False


# --- the summary and the sidebar panel ------------------------------------------------------


def test_summary_is_stored_on_the_collection_and_survives_saving(imported, tmp_path):
    res, info, arm = imported
    coll = bpy.data.collections[info["collection"]]
    s = import_summary.read(coll)
    assert s["frames"] == 40 and s["fps"] == 30.0 and s["camera_source"] == "RESULT"
    assert s["person_ratio"] == pytest.approx(res.valid.mean())
    assert s["camera_motion"] == "moving" and s["seconds"] > 0  # the known camera walks
    fov = np.degrees(2 * np.arctan(res.image_size[0] / (2 * res.focal_px)))
    assert s["focal_px"] == pytest.approx(res.focal_px) and s["fov_deg"] == pytest.approx(fov)
    assert f"Lens: {fov:.0f} deg horizontal ({res.focal_px:.0f} px)" in import_summary.summary_lines(s)
    assert import_summary.last_import() == coll and import_summary.armature_of(coll) == arm
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    fresh_file()
    assert import_summary.last_import() is None
    bpy.ops.wm.open_mainfile(filepath=path)
    coll = import_summary.last_import()
    assert coll is not None and import_summary.read(coll)["frames"] == 40


def test_camera_motion_kind_of_a_tripod_pan_and_a_still_camera():
    from watch_blender.core import geometry
    from watch_blender.core.result import camera_motion_kind

    T = 30
    pan = geometry.rot_y(np.linspace(0, 0.3, T))
    assert camera_motion_kind(pan, np.zeros((T, 3)))[0] == "rotating"
    assert camera_motion_kind(np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3)))[0] == "static"
    kind, span, travel = camera_motion_kind(pan, np.linspace(0, 1, T)[:, None] * [1, 0, 0])
    assert kind == "moving" and span == pytest.approx(np.rad2deg(0.3)) and travel == pytest.approx(1.0)


class _Layout:
    """Records what a panel draws."""

    def __init__(self, log):
        self.log = log

    def operator(self, idname, text="", icon="NONE"):
        self.log.append(("op", idname))

    def label(self, text="", icon="NONE"):
        self.log.append(("label", text))

    def prop(self, *a, **k):
        self.log.append(("prop", a[1] if len(a) > 1 else None))

    def column(self, **k):
        return self

    row = box = column


def _draw_panel():
    log = []
    fake = SimpleNamespace(layout=_Layout(log))
    panel.VIEW3D_PT_watch.draw(fake, bpy.context)
    return log


def test_panel_shows_import_summary_export_and_retarget(imported):
    res, info, _ = imported
    assert panel.VIEW3D_PT_watch.bl_category == "WATCH" and panel.VIEW3D_PT_watch.bl_region_type == "UI"
    log = _draw_panel()
    ops = [x for k, x in log if k == "op"]
    assert ops[:2] == ["import_scene.watch_video", "import_scene.watch_result"]
    assert "watch.export" in ops and "watch.retarget" in ops
    labels = [x for k, x in log if k == "label"]
    assert "40 frames at 30 fps (1.3 s of video)" in labels
    assert f"Person found in {100 * res.valid.mean():.0f}% of frames" in labels
    assert "Camera: moving (result)" in labels


def test_panel_without_an_import_offers_only_the_import():
    ops = [x for k, x in _draw_panel() if k == "op"]
    assert "watch.export" not in ops and "import_scene.watch_video" in ops


# --- export ------------------------------------------------------------------------------------


def test_bvh_reimports_with_the_same_bones_and_joint_positions(imported, tmp_path):
    res, _, arm = imported
    path = export.export_bvh(arm, tmp_path / "walk")
    assert path.endswith("walk.bvh") and os.path.getsize(path) > 10_000
    before = {o.name for o in bpy.data.objects}
    bpy.ops.import_anim.bvh(filepath=path, axis_forward="Y", axis_up="Z", update_scene_fps=False,
                            update_scene_duration=False)  # fmt: skip
    (back,) = _new_objects(before)
    assert {b.name for b in back.data.bones} == {b.name for b in arm.data.bones}
    assert _joint_error(arm, back) < TOL_M
    # and both agree with core's FK of the Result
    assert np.abs(evaluated_joints(back, 23) - expected_joints_b(res)[22]).max() < TOL_M


def test_fbx_is_written_and_reimports_with_the_motion(imported, tmp_path):
    _, info, arm = imported
    path = export.export_fbx(arm, tmp_path / "walk.fbx")
    assert os.path.getsize(path) > 50_000
    with open(path, "rb") as f:
        assert f.read(18) == b"Kaydara FBX Binary"
    before = {o.name for o in bpy.data.objects}
    # the export is keyed so that Blender's importer with its defaults (anim_offset 1) reads frames 1..N
    bpy.ops.import_scene.fbx(filepath=path)
    new = _new_objects(before)
    assert sorted(o.type for o in new) == ["ARMATURE", "CAMERA", "MESH"]  # the armature, its camera, the body
    back = next(o for o in new if o.type == "ARMATURE")
    assert {b.name for b in back.data.bones} == {b.name for b in arm.data.bones}
    assert _joint_error(arm, back) < TOL_M


def test_export_leaves_the_scene_as_it_was(imported, tmp_path):
    _, _, arm = imported
    scene = bpy.context.scene
    scene.frame_set(7)
    cube = bpy.data.objects["Cube"]
    bpy.context.view_layer.objects.active = cube
    cube.select_set(True)
    before = data_snapshot()
    export.export_motion(bvh=tmp_path / "a.bvh", fbx=tmp_path / "a.fbx", npz=tmp_path / "a.npz")
    assert data_snapshot() == before
    assert scene.frame_current == 7 and bpy.context.view_layer.objects.active == cube and cube.select_get()
    assert not arm.select_get() and (scene.frame_start, scene.frame_end) == (1, 40)


def test_result_export_round_trips(imported, tmp_path):
    res, _, arm = imported
    path = export.export_result(arm, tmp_path / "again")
    back = load_result(path)
    for key in ("poses", "trans", "cam_R", "valid", "frame_index"):
        np.testing.assert_array_equal(getattr(back, key), getattr(res, key))


def test_export_operator_writes_all_three_and_finds_the_armature_from_the_camera(imported, tmp_path):
    _, info, _ = imported
    bpy.context.view_layer.objects.active = bpy.data.objects[info["camera"]]
    base = str(tmp_path / "take")
    assert bpy.ops.watch.export(filepath=base + ".bvh", use_bvh=True, use_fbx=True, use_npz=True) == {
        "FINISHED"
    }
    assert all(os.path.isfile(base + e) for e in (".bvh", ".fbx", ".npz"))


def test_export_without_an_import_or_a_result_says_what_to_do(tmp_path):
    with pytest.raises(errors.InputFormatError, match="no WATCH import"):
        export.export_motion(bvh=tmp_path / "x.bvh")
    assert not bpy.ops.watch.export.poll()
    res = known_result(T=10, source="gone.mp4")
    info = api.import_result(res)
    import_summary._RESULTS.clear()  # as after reopening a file whose Result was never saved
    with pytest.raises(errors.ResultFormatError, match="not available"):
        export.export_result(bpy.data.objects[info["armature"]], tmp_path / "r.npz")


def test_result_is_found_again_from_its_file_after_reopening(tmp_path):
    npz = save_result(tmp_path / "walk.npz", known_result(T=12, source="walk.mp4"))
    api.import_result(npz)
    import_summary._RESULTS.clear()
    out = export.export_motion(npz=tmp_path / "copy.npz")
    assert load_result(out["npz"]).num_frames == 12


def test_exporters_are_enabled_when_disabled():
    import addon_utils

    addon_utils.disable("io_anim_bvh", default_set=True)
    assert not export.operator_exists("export_anim.bvh")
    export.ensure_exporter("bvh")
    assert export.operator_exists("export_anim.bvh")


def test_cli_export_flags(tmp_path):
    npz = save_result(tmp_path / "take.npz", known_result(T=20, seed=4, source="take.mp4"))
    write_video(tmp_path / "take.mp4", 20)
    bvh, fbx = tmp_path / "out" / "take.bvh", tmp_path / "out" / "take.fbx"
    assert cli.run(["import-result", npz, "--out", str(tmp_path / "t.blend"), "--export-bvh", str(bvh),
                    "--export-fbx", str(fbx)]) == 0  # fmt: skip
    assert bvh.stat().st_size > 1000 and fbx.stat().st_size > 10_000
    fresh_file()
    video = str(tmp_path / "take.mp4")
    assert cli.run(["import", video, "--out", str(tmp_path / "t2.blend"), "--result", npz,
                    "--export-bvh", str(tmp_path / "t2.bvh")]) == 0  # fmt: skip
    assert (tmp_path / "t2.bvh").is_file()
    assert cli.run(["import", video, "--out", str(tmp_path / "r.npz"), "--export-bvh", str(bvh)]) == 2


def test_a_failing_export_undoes_the_import(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("a file where a folder is needed")
    before = data_snapshot()
    with pytest.raises(errors.InputFormatError, match="Cannot create the folder"):
        api.import_result(known_result(T=10), export_bvh=str(blocked / "sub" / "x.bvh"))
    assert data_snapshot() == before

    # an exporter that fails after the scene was built: the build is undone as well
    def broken(arm, path, *a, **k):
        raise errors.InputFormatError("disk full")

    import watch_blender.addon.export as export_mod

    real = export_mod.export_bvh
    export_mod.export_bvh = broken
    try:
        with pytest.raises(errors.InputFormatError, match="disk full"):
            api.import_result(known_result(T=10), export_bvh=str(tmp_path / "x.bvh"))
    finally:
        export_mod.export_bvh = real
    assert data_snapshot() == before
