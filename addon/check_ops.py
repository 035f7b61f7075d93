"""``keypose.check_views`` and ``keypose.turntable``: 3D a user can check with one camera (issue 14)."""
from __future__ import annotations

import bpy
from bpy.props import FloatProperty, IntProperty, StringProperty

from . import jobs
from .opsupport import _need_armature, abspath, settings_of


class KEYPOSE_OT_check_views(bpy.types.Operator):
    """Set up the side and top cameras of the check pictures, placed from the person's facing (scene camera kept)"""
    bl_idname = "keypose.check_views"
    bl_label = "Check Views"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_armature(cls)

    def execute(self, context):
        from . import check_views, safety
        try:
            with safety.undo_on_error(context):
                cams = check_views.build_check_cameras(context)
        except Exception as exc:  # the boundary: one line, the scene as it was
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{' and '.join(c.name for c in cams.values())} set up: look through one with "
                              "View > Cameras > Set Active Object as Camera")
        return {'FINISHED'}


class KEYPOSE_OT_turntable(jobs.JobOperator, bpy.types.Operator):
    """Render an MP4 of a camera circling the armature over a frame range (Workbench, own scene); Esc cancels"""
    bl_idname = "keypose.turntable"
    bl_label = "Turntable"
    bl_options = {'REGISTER'}
    frame_start: IntProperty(name="First frame", default=0, description="Scene frame; 0: the scene's first")
    frame_end: IntProperty(name="Last frame", default=0, description="Scene frame; 0: the scene's last")
    filepath: StringProperty(name="File", subtype='FILE_PATH', default="",
                             description="The MP4 to write; empty: turntable.mp4 in the output folder")
    size: IntProperty(name="Size", default=384, min=16, max=4096, description="Square picture side, pixels")
    turns: FloatProperty(name="Turns", default=1.0, min=0.05, max=20.0, description="Full turns over the range")

    @classmethod
    def poll(cls, context):
        return _need_armature(cls)

    def prepare(self, context):
        from . import turntable
        scene = context.scene
        first = self.frame_start or scene.frame_start
        last = self.frame_end or scene.frame_end
        path = abspath(self.filepath) if self.filepath else abspath(settings_of(context).output_dir) / "turntable.mp4"
        size, turns = self.size, self.turns
        report = self.report

        def apply(context, _value):
            written = yield from turntable.render_turntable(context, path, first, last, size=size, turns=turns)
            report({'INFO'}, f"wrote {written} (frames {first}..{last})")
            return written
        return jobs.Job("Turntable", None, apply)


CLASSES = (KEYPOSE_OT_check_views, KEYPOSE_OT_turntable)
