"""Object > Animation > Retarget WATCH Motion: bake a WATCH SMPL-X armature's motion onto another rig.

Select the WATCH armature and the target rig, make the target active, run the operator (or call
``bpy.ops.watch.retarget(source=..., target=...)``). The work is addon.retarget.retarget.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..addon import retarget as retarget_mod
from ..core import errors, rig_maps

MAP_ITEMS = [
    ("AUTO", "Auto-detect", "Pick the built-in map whose bone names the target has"),
    *[(k, v, f"Built-in map: {v}") for k, v in rig_maps.MAP_LABELS.items()],
    ("STORED", "Stored on target", f"The JSON map in the target's '{retarget_mod.MAP_PROPERTY}' property"),
]
METHOD_ITEMS = [
    ("AUTO", "Auto", "Evaluated for rigs with constraints, FK otherwise"),
    ("FK", "FK (fast)", "Blender's bone rule without constraints, all in numpy"),
    ("EVALUATED", "Evaluated", "Measure how the rig's constraints move the controls' parents first"),
]


def _is_watch_armature(obj) -> bool:
    return (
        obj is not None
        and obj.type == "ARMATURE"
        and "pelvis" in obj.data.bones
        and "left_wrist" in obj.data.bones
    )


class WATCH_OT_retarget(bpy.types.Operator):
    """Bake the motion of a WATCH (SMPL-X) armature onto another rig as a new action"""

    bl_idname = "watch.retarget"
    bl_label = "Retarget WATCH Motion"
    bl_options = {"REGISTER", "UNDO"}

    source: StringProperty(name="Source", description="The WATCH SMPL-X armature (empty: the selected one)")
    target: StringProperty(name="Target", description="The rig to animate (empty: the active object)")
    bone_map: EnumProperty(name="Bone Map", items=MAP_ITEMS, default="AUTO")
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="AUTO")
    foot_lock: BoolProperty(
        name="Foot Lock",
        default=False,
        description="Pin ankles and toes while the source says they are in contact",
    )
    use_scene_range: BoolProperty(name="Scene Frame Range", default=True)
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=250)

    def _objects(self, context):
        objs = bpy.data.objects
        target = objs.get(self.target) if self.target else context.active_object
        source = objs.get(self.source) if self.source else None
        if source is None:
            source = next(
                (o for o in context.selected_objects if o != target and _is_watch_armature(o)), None
            )
        return source, target

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        source, target = self._objects(context)
        if source is None:
            self.report({"ERROR"}, "Select the WATCH armature (the source) as well as the target rig.")
            return {"CANCELLED"}
        try:
            rep = retarget_mod.retarget(
                source,
                target,
                bone_map=self.bone_map,
                method=self.method,
                foot_lock=self.foot_lock,
                frame_start=None if self.use_scene_range else self.frame_start,
                frame_end=None if self.use_scene_range else self.frame_end,
            )
        except errors.WatchError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        msg = (
            f"Retargeted {source.name} -> {target.name} ({rep.map_name}, {rep.method}, scale {rep.scale:.3f})"
        )
        if rep.unmapped_joints:
            msg += f"; no bone for {', '.join(rep.unmapped_joints)}"
        if rep.floor_note.startswith("not grounded"):
            msg += f"; source floor {rep.floor_note}"
        if rep.ik_targets:
            msg += f"; IK goals and poles keyed: {', '.join(rep.ik_targets)}"
        self.report({"INFO"}, msg)
        for w in rep.warnings:
            self.report({"WARNING"}, f"{w.code}: {w.message}")
        return {"FINISHED"}


def menu_retarget(self, context):
    self.layout.operator(WATCH_OT_retarget.bl_idname, text="Retarget WATCH Motion")


CLASSES = (WATCH_OT_retarget,)
