"""register()/unregister() of everything the add-on adds: preferences, operators, the sidebar
panel, the File > Import / Export and Object > Animation menu entries and the 'watch' command-line
command. It sits with the operators, the top of the add-on's imports (operators -> addon ->
core), so that nothing on the Blender side imports the operators back."""

from __future__ import annotations

import bpy

from ..addon import cli, panel, preferences
from . import export_motion, import_video, retarget

_CLASSES = (
    preferences.CLASSES + import_video.CLASSES + export_motion.CLASSES + retarget.CLASSES + panel.CLASSES
)
_state: dict = {}


def register() -> None:
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(import_video.menu_import)
    bpy.types.TOPBAR_MT_file_export.append(export_motion.menu_export)
    bpy.types.VIEW3D_MT_object_animation.append(retarget.menu_retarget)
    if hasattr(bpy.utils, "register_cli_command"):  # Blender 4.2+
        _state["cli"] = bpy.utils.register_cli_command("watch", cli.blender_command)


def unregister() -> None:
    handle = _state.pop("cli", None)
    if handle is not None:
        bpy.utils.unregister_cli_command(handle)
    bpy.types.VIEW3D_MT_object_animation.remove(retarget.menu_retarget)
    bpy.types.TOPBAR_MT_file_export.remove(export_motion.menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(import_video.menu_import)
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
