"""Export the imported motion (sidebar / File > Export): BVH, FBX and the Result .npz.

The files share one name: ``<name>.bvh``, ``<name>.fbx``, ``<name>.npz``. The armature is the
active object's import (armature, camera or body selected) or else the scene's latest import.
"""

from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon import export, import_summary
from ..core import errors


class WATCH_OT_export(bpy.types.Operator, ExportHelper):
    """Write the imported motion as BVH and/or FBX (Blender's exporters) and the WATCH Result (.npz)"""

    bl_idname = "watch.export"
    bl_label = "Export WATCH Motion"
    bl_options = {"REGISTER"}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh;*.fbx;*.npz", options={"HIDDEN"})
    use_bvh: BoolProperty(name="BVH", default=True, description="The armature's motion as BVH (Z up, metres)")
    use_fbx: BoolProperty(
        name="FBX", default=True, description="Armature (and body mesh) with the motion baked"
    )
    use_npz: BoolProperty(name="Result (.npz)", default=False, description="The WATCH Result of the import")
    include_mesh: BoolProperty(
        name="Include Body Mesh", default=True, description="Put the body mesh in the FBX"
    )

    @classmethod
    def poll(cls, context):
        return import_summary.last_import(context.scene) is not None or (
            context.active_object is not None
            and import_summary.collection_of(context.active_object) is not None
        )

    def draw(self, context):
        lay = self.layout
        lay.prop(self, "use_bvh")
        lay.prop(self, "use_fbx")
        if self.use_fbx:
            lay.prop(self, "include_mesh")
        lay.prop(self, "use_npz")

    def invoke(self, context, event):
        coll = import_summary.last_import(context.scene)
        if coll is not None and not self.filepath:
            folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else os.path.expanduser("~")
            self.filepath = os.path.join(folder, bpy.path.clean_name(coll.name) + self.filename_ext)
        return ExportHelper.invoke(self, context, event)

    def execute(self, context):
        if not (self.use_bvh or self.use_fbx or self.use_npz):
            self.report({"ERROR"}, "WATCH: choose at least one of BVH, FBX or Result to export")
            return {"CANCELLED"}
        base = os.path.splitext(bpy.path.abspath(self.filepath))[0]
        try:
            arm = export.find_armature(context.active_object, context.scene)
            written = export.export_motion(
                arm,
                bvh=base + ".bvh" if self.use_bvh else None,
                fbx=base + ".fbx" if self.use_fbx else None,
                npz=base + ".npz" if self.use_npz else None,
                include_mesh=self.include_mesh,
            )
        except errors.WatchError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, "WATCH: wrote " + ", ".join(os.path.basename(p) for p in written.values()))
        return {"FINISHED"}


def menu_export(self, context):
    self.layout.operator(WATCH_OT_export.bl_idname, text="WATCH Motion (.bvh/.fbx/.npz)")


CLASSES = (WATCH_OT_export,)
