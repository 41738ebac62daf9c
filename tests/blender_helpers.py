"""Shared helpers for the bpy tests: a fresh file, a snapshot of data-blocks, evaluated joints."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from watch_blender.core import skeleton

DATA_KINDS = (
    "objects",
    "meshes",
    "armatures",
    "actions",
    "cameras",
    "movieclips",
    "images",
    "materials",
    "collections",
)


@contextlib.contextmanager
def registered_addon(suffix: str, preferences: bool = False, commands: dict | None = None) -> Iterator[None]:
    """The add-on registered for a test module, unregistered after.

    Blender keeps CLI command names for the whole process, so each module registers its
    ``watch`` command as ``watch_<suffix>``; ``commands`` receives the handlers by their real
    names. ``preferences`` adds the add-on entry first, as if enabled, so its preferences exist.
    """
    import bpy

    from watch_blender.addon import preferences as prefs
    from watch_blender.operators import registration

    addon = None
    if preferences:
        addon = bpy.context.preferences.addons.new()
        addon.module = prefs.ADDON_NAME
    real = bpy.utils.register_cli_command

    def renamed(name, fn):
        if commands is not None:
            commands[name] = fn
        return real(f"{name}_{suffix}", fn)

    bpy.utils.register_cli_command = renamed
    try:
        registration.register()
    finally:
        bpy.utils.register_cli_command = real
    try:
        yield
    finally:
        registration.unregister()
        if addon is not None:
            bpy.context.preferences.addons.remove(addon)


def fresh_file(empty: bool = False) -> None:
    """Blender's factory startup file (cube, light, camera) or an empty one."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=empty, use_factory_startup=True)


def data_snapshot() -> dict[str, set[str]]:
    import bpy

    return {k: {i.name for i in getattr(bpy.data, k)} for k in DATA_KINDS}


def scene_settings() -> tuple:
    import bpy

    s = bpy.context.scene
    r = s.render
    return (r.fps, r.fps_base, s.frame_start, s.frame_end, s.frame_current, r.resolution_x, r.resolution_y,
            s.camera.name if s.camera else None)  # fmt: skip


def evaluated_joints(arm_obj, scene_frame: int) -> np.ndarray:
    """(55,3) world positions of the posed bone heads at ``scene_frame``, from the depsgraph."""
    import bpy

    bpy.context.scene.frame_set(scene_frame)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = arm_obj.evaluated_get(dg)
    mw = np.array(ev.matrix_world)
    heads = np.array([np.array(ev.pose.bones[n].head) for n in skeleton.JOINT_NAMES])
    return heads @ mw[:3, :3].T + mw[:3, 3]


def evaluated_vertices(obj, scene_frame: int) -> np.ndarray:
    """(V,3) world positions of an evaluated (deformed) mesh at ``scene_frame``."""
    import bpy

    bpy.context.scene.frame_set(scene_frame)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
    finally:
        ev.to_mesh_clear()
    mw = np.array(ev.matrix_world)
    return co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
