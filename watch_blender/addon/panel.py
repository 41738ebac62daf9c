"""The sidebar panel (View3D > Sidebar > WATCH): import, the latest import's summary, export, retarget.

The summary is read from the import's collection
(addon.import_summary), so it is still there after saving and reopening the file.
"""

from __future__ import annotations

import bpy

from . import import_summary, job_runner, preferences

RETARGET_OPERATOR = "watch.retarget"


class VIEW3D_PT_watch(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "WATCH"
    bl_label = "WATCH Motion Capture"

    def draw(self, context):
        lay = self.layout
        col = lay.column(align=True)
        col.operator("import_scene.watch_video", text="Import Video", icon="FILE_MOVIE")
        col.operator("import_scene.watch_result", text="Import Result (.npz)", icon="IMPORT")
        for job in job_runner.ACTIVE_JOBS:
            _, stage, fraction = job.poll()
            row = lay.row()
            row.label(text=f"{stage} {100 * fraction:.0f}%", icon="TIME")
            row.operator("watch.cancel_import", text="", icon="CANCEL")
        for ok, text in preferences.first_run_checks():
            if not ok:
                lay.label(text=text, icon="ERROR")
        coll = import_summary.last_import(context.scene)
        if coll is None:
            lay.label(text="No import yet in this scene")
            return
        box = lay.box()
        box.label(text=coll.name, icon="OUTLINER_COLLECTION")
        for line in import_summary.summary_lines(import_summary.read(coll)):
            box.label(text=line)
        row = lay.row(align=True)
        row.operator("watch.export", text="Export", icon="EXPORT")
        row.operator(RETARGET_OPERATOR, text="Retarget", icon="ARMATURE_DATA")


CLASSES = (VIEW3D_PT_watch,)
