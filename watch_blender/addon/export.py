"""Export an imported motion: BVH and FBX with Blender's own exporters, and the Result .npz.

- BVH (io_anim_bvh): the armature's bones and every frame of the import, each bone with position
  and Euler channels (the pelvis moves under the still ``root`` bone, so positions cannot be
  limited to the file's root). Lengths in metres. Axes, chosen with ``up``:

  - ``up='Z'`` (default): Blender's own axes, as Blender's exporter writes them: Z up, the rest
    body facing -Y. Re-import in Blender with Forward **Y** / Up **Z** to get the armature back
    unchanged (Blender's importer defaults, -Z / Y, would tip it over).
  - ``up='Y'``: the usual BVH convention (CMU, Mixamo, most tools): Y up, the rest body facing +Z,
    X unchanged (``x' = x, y' = z, z' = -y``). Every offset, position and rotation is converted;
    re-import in Blender with its **default** axes (Forward -Z / Up Y) to get the armature back.

  The first frame of the file is scene frame 1 (the first video frame of the import).
- FBX (io_scene_fbx): the armature (and the body mesh, if the import has one) and the import's
  camera, each with its animation baked to one take; FBX's usual -Z forward / Y up, no leaf bones.
  Keys are written so that Blender's FBX importer with its default settings (animation offset 1)
  puts them on frames 1..N again, the frames of the import.
- Result (.npz): the Result behind the import (addon.import_summary keeps it).

The bundled exporters are enabled with addon_utils when they are not (factory settings of the
bpy module, a user who disabled them). Exports never change the scene: selection, active object,
the current frame, the frame range and the keys are restored.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

import bpy
import numpy as np

from ..core import errors
from ..core import result as result_io
from . import import_summary

EXPORTERS = {"bvh": ("io_anim_bvh", "export_anim", "bvh"), "fbx": ("io_scene_fbx", "export_scene", "fbx")}


def ensure_exporter(kind: str) -> None:
    """Enable Blender's bundled BVH or FBX add-on if its operator is missing."""
    module, op_group, op_name = EXPORTERS[kind]
    if hasattr(getattr(bpy.ops, op_group), op_name) and operator_exists(f"{op_group}.{op_name}"):
        return
    import addon_utils

    addon_utils.enable(module, default_set=True)
    if not operator_exists(f"{op_group}.{op_name}"):
        raise errors.InputFormatError(
            f"Blender's {kind.upper()} exporter ({module}) could not be enabled; enable it in Preferences > "
            "Add-ons and export again."
        )


def operator_exists(idname: str) -> bool:
    group, name = idname.split(".")
    try:
        getattr(getattr(bpy.ops, group), name).get_rna_type()
    except (AttributeError, KeyError):
        return False
    return True


def find_armature(
    obj: bpy.types.Object | None = None, scene: bpy.types.Scene | None = None
) -> bpy.types.Object:
    """The WATCH armature to export: ``obj`` (or its import's armature, if obj is the camera or the
    body), else the scene's latest import. Raises InputFormatError when there is none."""
    if obj is not None:
        coll = import_summary.collection_of(obj)
        if obj.type == "ARMATURE" and (coll is not None or "watch_source" in obj):
            return obj
        if coll is not None and import_summary.armature_of(coll) is not None:
            return import_summary.armature_of(coll)
    coll = import_summary.last_import(scene)
    arm = import_summary.armature_of(coll) if coll is not None else None
    if arm is None:
        raise errors.InputFormatError(
            "There is no WATCH import to export: import a video or a Result first, or select its armature."
        )
    return arm


@contextmanager
def _selected(objects: list, active) -> None:
    """Select exactly ``objects`` with ``active`` active for the duration; restore afterwards."""
    view_layer = bpy.context.view_layer
    before = [o for o in view_layer.objects if o.select_get()]
    prev_active = view_layer.objects.active
    frame = bpy.context.scene.frame_current
    hidden = [o for o in objects if o.hide_get()]
    try:
        if bpy.context.mode != "OBJECT" and prev_active is not None:
            bpy.ops.object.mode_set(mode="OBJECT")
        for o in before:
            o.select_set(False)
        for o in hidden:
            o.hide_set(False)
        for o in objects:
            o.select_set(True)
        view_layer.objects.active = active
        with bpy.context.temp_override(active_object=active, object=active, selected_objects=objects):
            yield
    finally:
        for o in objects:
            o.select_set(False)
        for o in hidden:
            o.hide_set(True)
        for o in before:
            try:
                o.select_set(True)
            except ReferenceError:
                pass
        view_layer.objects.active = prev_active
        bpy.context.scene.frame_set(frame)


def _frame_range(arm) -> tuple[int, int]:
    scene = bpy.context.scene
    coll = import_summary.collection_of(arm)
    if coll is not None and "watch_frame_end" in coll:
        return 1, int(coll["watch_frame_end"])
    return scene.frame_start, scene.frame_end


def check_path(path: str | os.PathLike, ext: str) -> str:
    """The absolute output path (``ext`` added if missing); its folder is created and must be writable."""
    path = os.path.abspath(bpy.path.abspath(os.fspath(path)))
    if not path.lower().endswith(ext):
        path += ext
    folder = os.path.dirname(path)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise errors.InputFormatError(f"Cannot create the folder '{folder}' for '{path}': {e}") from e
    if not os.access(folder, os.W_OK):
        raise errors.InputFormatError(
            f"The folder '{folder}' is not writable; choose another path for {ext}."
        )
    return path


def _frames_of(arm, frame_start, frame_end) -> tuple[int, int]:
    if frame_start is None or frame_end is None:
        s, e = _frame_range(arm)
        frame_start = s if frame_start is None else frame_start
        frame_end = e if frame_end is None else frame_end
    if frame_end < frame_start:
        raise errors.InputFormatError(f"The export range {frame_start}..{frame_end} is empty.")
    return int(frame_start), int(frame_end)


Y_UP = np.array(
    [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
)  # Blender (Z up) -> Y up, body facing +Z


def export_bvh(
    arm: bpy.types.Object,
    path: str | os.PathLike,
    frame_start: int | None = None,
    frame_end: int | None = None,
    up: str = "Z",
) -> str:
    """Write ``arm``'s animation over scene frames frame_start..frame_end (default: the import) as BVH.

    up: 'Z' Blender's axes, 'Y' the usual BVH axes (see the module docstring)."""
    if up not in ("Y", "Z"):
        raise errors.InputFormatError(f"BVH up axis must be 'Y' or 'Z', got {up!r}.")
    path = check_path(path, ".bvh")
    frame_start, frame_end = _frames_of(arm, frame_start, frame_end)
    ensure_exporter("bvh")
    with _selected([arm], arm):
        out = bpy.ops.export_anim.bvh(
            filepath=path, check_existing=False, frame_start=frame_start, frame_end=frame_end,
            rotate_mode="NATIVE", root_transform_only=False, global_scale=1.0,
        )  # fmt: skip
    if out != {"FINISHED"} or not os.path.isfile(path):
        raise errors.InputFormatError(f"Blender's BVH exporter did not write '{path}' ({out}).")
    if up == "Y":
        bvh_change_axes(path, Y_UP)
    return path


def _axis_rotation(axis: str, deg: np.ndarray) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i = "XYZ".index(axis)
    R = np.zeros(a.shape + (3, 3))
    R[..., i, i] = 1.0
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., j, j], R[..., j, k], R[..., k, j], R[..., k, k] = c, -s, s, c
    return R


def bvh_change_axes(path: str, A: np.ndarray) -> None:
    """Rewrite a BVH file in the axes ``A`` maps to (p' = A p for every offset and position, R' = A R A^T
    for every joint's rotation, in the same channel order). The skeleton and its motion are unchanged,
    only expressed in other axes."""
    from mathutils import Euler, Matrix

    with open(path, encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    channels: list[list[str]] = []
    motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    for i, line in enumerate(lines[:motion]):
        t = line.split()
        if t[:1] == ["OFFSET"]:
            v = A @ np.array([float(x) for x in t[1:4]])
            lines[i] = line[: len(line) - len(line.lstrip())] + "OFFSET {:.6f} {:.6f} {:.6f}".format(*v)
        elif t[:1] == ["CHANNELS"]:
            channels.append(t[2:])
    first = motion + 3  # MOTION, Frames:, Frame Time:
    rows = [line for line in lines[first:] if line.strip()]
    data = np.array([[float(x) for x in r.split()] for r in rows]).reshape(len(rows), -1)
    out = data.copy()
    col = 0
    prev: list = [None] * len(channels)
    for j, chans in enumerate(channels):
        idx = {c: col + n for n, c in enumerate(chans)}
        col += len(chans)
        pos = [c for c in chans if c.endswith("position")]
        rot = [c for c in chans if c.endswith("rotation")]
        if len(pos) == 3:
            p = np.stack([data[:, idx[f"{a}position"]] for a in "XYZ"], -1)
            p = p @ A.T
            for n, a in enumerate("XYZ"):
                out[:, idx[f"{a}position"]] = p[:, n]
        if len(rot) == 3:
            R = np.tile(np.eye(3), (len(data), 1, 1))
            for c in rot:  # BVH: the listed order, R = R_c1 R_c2 R_c3
                R = R @ _axis_rotation(c[0], data[:, idx[c]])
            R = A @ R @ A.T
            order = "".join(c[0] for c in reversed(rot))  # Blender's Euler order names the first applied
            for t in range(len(data)):
                e = (
                    Matrix(R[t].tolist()).to_euler(order, prev[j])
                    if prev[j]
                    else Matrix(R[t].tolist()).to_euler(order)
                )
                prev[j] = Euler(e, order)
                for n, a in enumerate("XYZ"):
                    out[t, idx[f"{a}rotation"]] = np.degrees(e[n])
    body = [" ".join(f"{v:.6f}" for v in r) for r in out]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines[:first] + body) + "\n")


def _fcurves(action) -> list:
    """Every F-curve of an action: Blender 4.4+ slotted actions (layers/strips/channelbags) or legacy."""
    curves = []
    for layer in getattr(action, "layers", []) or []:
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", []):
                curves.extend(bag.fcurves)
    if not curves and hasattr(action, "fcurves"):
        curves = list(action.fcurves)
    return curves


def _shift_keys(objects: list, delta: float) -> None:
    """Move every key of the objects' actions (object and object data) by ``delta`` frames."""
    actions = set()
    for o in objects:
        for owner in (o, o.data):
            ad = getattr(owner, "animation_data", None)
            if ad is not None and ad.action is not None:
                actions.add(ad.action)
    for action in actions:
        for fc in _fcurves(action):
            kp = fc.keyframe_points
            n = len(kp)
            for prop in ("co", "handle_left", "handle_right"):
                a = np.empty(2 * n, np.float32)
                kp.foreach_get(prop, a)
                a[0::2] += delta
                kp.foreach_set(prop, a)
            fc.update()


def export_fbx(
    arm: bpy.types.Object,
    path: str | os.PathLike,
    include_mesh: bool = True,
    frame_start: int | None = None,
    frame_end: int | None = None,
    include_camera: bool = True,
) -> str:
    """Write ``arm`` (and the import's body mesh when ``include_mesh``, its camera when
    ``include_camera``) with the animation as FBX, keyed so that Blender's FBX importer with its
    defaults puts the import's frames on 1..N again (module docstring)."""
    path = check_path(path, ".fbx")
    frame_start, frame_end = _frames_of(arm, frame_start, frame_end)
    ensure_exporter("fbx")
    objects = [arm]
    if include_mesh:
        objects += [c for c in arm.children if c.type == "MESH"]
    types = {"ARMATURE", "MESH"} if include_mesh else {"ARMATURE"}
    coll = import_summary.collection_of(arm)
    cam = bpy.data.objects.get(coll.get("watch_camera", "")) if coll is not None else None
    if include_camera and cam is not None and cam.type == "CAMERA":
        objects.append(cam)
        types.add("CAMERA")
    scene = bpy.context.scene
    saved = (scene.frame_start, scene.frame_end)
    # Blender's exporter writes scene frame f at FBX time f / fps and its importer reads time t to
    # frame t * fps + 1: the keys move one frame earlier for the export (and back afterwards)
    offset = 1.0
    _shift_keys(objects, -offset)
    try:
        scene.frame_start, scene.frame_end = frame_start - 1, frame_end - 1  # the exporter bakes this range
        with _selected(objects, arm):
            out = bpy.ops.export_scene.fbx(
                filepath=path, check_existing=False, use_selection=True, object_types=types,
                add_leaf_bones=False, bake_anim=True, bake_anim_use_all_actions=False,
                bake_anim_use_nla_strips=False, bake_anim_force_startend_keying=True,
                bake_anim_simplify_factor=0.0, use_armature_deform_only=False,
            )  # fmt: skip
    finally:
        _shift_keys(objects, offset)
        scene.frame_start, scene.frame_end = saved
        scene.frame_set(scene.frame_current)
    if out != {"FINISHED"} or not os.path.isfile(path):
        raise errors.InputFormatError(f"Blender's FBX exporter did not write '{path}' ({out}).")
    return path


def export_result(arm: bpy.types.Object, path: str | os.PathLike) -> str:
    """Write the Result behind ``arm``'s import as .npz."""
    coll = import_summary.collection_of(arm)
    res = import_summary.result_of(coll) if coll is not None else None
    if res is None:
        raise errors.ResultFormatError(
            f"The Result of '{arm.name}' is not available (the file was reopened and the Result was never "
            "saved). Re-import the video with 'save result' (--save-result), or export BVH/FBX only."
        )
    return result_io.save_result(check_path(path, ".npz"), res)


def export_motion(
    arm: bpy.types.Object | None = None,
    *,
    bvh: str | os.PathLike | None = None,
    fbx: str | os.PathLike | None = None,
    npz: str | os.PathLike | None = None,
    include_mesh: bool = True,
    include_camera: bool = True,
    bvh_up: str = "Z",
) -> dict[str, str]:
    """Every requested export of one import -> {'bvh' | 'fbx' | 'npz': path written}.

    bvh_up: 'Z' (Blender's axes) or 'Y' (the usual BVH axes), see export_bvh."""
    arm = find_armature(arm)
    written: dict[str, str] = {}
    if npz:
        written["npz"] = export_result(arm, npz)
    if bvh:
        written["bvh"] = export_bvh(arm, bvh, up=bvh_up)
    if fbx:
        written["fbx"] = export_fbx(arm, fbx, include_mesh=include_mesh, include_camera=include_camera)
    return written
