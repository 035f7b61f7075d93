"""The Keypose panels: workflow in the Movie Clip Editor sidebar, summary in the 3D viewport.

``draw()`` only reads properties (and a few marker look-ups per visible row); all work is
in the operators.
"""
from __future__ import annotations

import bpy

from ..engine.skeleton import LINK_NAMES, J
from . import armature, tracks


class KEYPOSE_UL_keyframes(bpy.types.UIList):
    """Keyframes: frame, which body part chose it, how many joints are marked."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        clip = data.clip
        marked = tracks.marked_count(clip, item.frame) if clip is not None else 0
        parts = "/".join(p for p, on in (("upper", item.upper), ("lower", item.lower)) if on) or "kept"
        row = layout.row(align=True)
        row.label(text=f"{item.frame}", icon='CHECKMARK' if marked == J else 'KEYFRAME')
        row.label(text=parts)
        row.label(text=f"{marked}/{J}")


class _ClipPanel:
    bl_space_type = 'CLIP_EDITOR'
    bl_region_type = 'UI'
    bl_category = "Keypose"


def _job_row(layout, context) -> None:
    job = context.window_manager.keypose_job
    if job.running:
        layout.progress(factor=job.progress, text=f"{job.label} (Esc to cancel)")
    elif job.message:
        layout.label(text=job.message, icon='INFO')


class KEYPOSE_PT_clip(_ClipPanel, bpy.types.Panel):
    bl_label = "Keypose Mocap"

    def draw(self, context):
        s = context.scene.keypose
        layout = self.layout
        row = layout.row(align=True)
        row.prop(s, "clip", text="")
        row.operator("keypose.load_clip", text="", icon='FILE_FOLDER')
        if not bpy.data.filepath:       # where "//" paths go until the file is saved
            from .paths import unsaved_folder
            layout.label(text=f"Unsaved file: cache and output go to {unsaved_folder()}", icon='ERROR')
        _job_row(layout, context)


class KEYPOSE_PT_setup(_ClipPanel, bpy.types.Panel):
    bl_label = "Set-up"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        s = context.scene.keypose
        col = self.layout.column(align=True)
        col.operator("keypose.add_setup_tracks", icon='TRACKER')
        col.prop(s, "setup_frame")
        col.operator("keypose.learn_subject", icon='USER')


class KEYPOSE_PT_analyse(_ClipPanel, bpy.types.Panel):
    bl_label = "Analyse"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        s = context.scene.keypose
        col = self.layout.column()
        col.prop(s, "alpha")
        col.prop(s, "shared_keyframes")
        row = col.row(align=True)
        row.prop(s, "use_auto_T", text="Auto T" + (f" ({s.T_default})" if s.T_default else ""))
        sub = row.row(align=True)
        sub.enabled = not s.use_auto_T
        sub.prop(s, "T")
        row = col.row(align=True)
        row.prop(s, "use_auto_beta", text=f"Auto beta ({s.beta_default:.3g})" if s.beta_default else "Auto beta")
        sub = row.row(align=True)
        sub.enabled = not s.use_auto_beta
        sub.prop(s, "beta")
        col.prop(s, "cache_dir")
        col.operator("keypose.find_keyframes", icon='KEYFRAME_HLT')


class KEYPOSE_PT_annotate(_ClipPanel, bpy.types.Panel):
    bl_label = "Annotate"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        s = context.scene.keypose
        layout = self.layout
        layout.template_list("KEYPOSE_UL_keyframes", "", s, "keyframes", s, "keyframe_index", rows=5)
        row = layout.row(align=True)
        row.operator("keypose.add_joint_markers", icon='ADD')
        row.operator("keypose.propose_joints", icon='AUTO')
        layout.operator("keypose.use_frame_as_keyframe", icon='KEYFRAME')
        item = s.keyframes[s.keyframe_index] if 0 <= s.keyframe_index < len(s.keyframes) else None
        if item is not None:
            _depth_box(layout.box(), item)
        box = layout.box()
        box.prop(s, "use_custom_lengths")
        col = box.column(align=True)
        col.enabled = s.use_custom_lengths
        for k, name in enumerate(LINK_NAMES):
            col.prop(s, "limb_lengths", index=k, text=name)
        box.operator("keypose.reset_lengths")
        row = layout.row(align=True)
        row.operator("keypose.import_annotations", icon='IMPORT')
        row.operator("keypose.export_annotations", icon='EXPORT')


def _depth_box(box, item) -> None:
    """Each link's flag, whether the prior proposed it (with its probability) or the person set
    it; proposals below the doubt threshold are drawn in red for the person to set."""
    from ..engine.prior.propose import DOUBTFUL
    doubtful = sum(item.proposed[k] and item.depth[k] != 0 and item.probability[k] < DOUBTFUL
                   for k in range(len(LINK_NAMES)))
    box.label(text=f"Depth on keyframe {item.frame} (nearer end)")
    row = box.row(align=True)
    row.operator("keypose.propose_depth", icon='AUTO').all_keyframes = False
    row.operator("keypose.propose_depth", text="All Keyframes").all_keyframes = True
    if doubtful:
        box.label(text=f"{doubtful} doubtful proposal(s): check and set them", icon='ERROR')
    grid = box.grid_flow(columns=2, align=True)
    for k, name in enumerate(LINK_NAMES):
        state = {1: "away", -1: "toward", 0: "unset"}[item.depth[k]]
        proposed = bool(item.proposed[k]) and item.depth[k] != 0
        row = grid.row(align=True)
        row.alert = proposed and item.probability[k] < DOUBTFUL
        op = row.operator("keypose.toggle_depth", text=f"{name}: {state}",
                          icon='SORT_DESC' if item.depth[k] > 0 else 'SORT_ASC' if item.depth[k] < 0 else 'DOT')
        op.link = name
        row.label(text=f"proposed {item.probability[k]:.2f}" if proposed else "set" if item.depth[k] else "")
        sub = row.row(align=True)
        sub.enabled = item.depth[k] != 0
        op = sub.operator("keypose.toggle_depth", text="", icon='X')
        op.link, op.unset = name, True
    box.operator("keypose.preview_lift", icon='ARMATURE_DATA')


class KEYPOSE_PT_reconstruct(_ClipPanel, bpy.types.Panel):
    bl_label = "Reconstruct"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        s = context.scene.keypose
        col = self.layout.column()
        col.prop(s, "solver")
        col.prop(s, "key_mode")
        col.prop(s, "placement")
        if s.placement == 'WORLD':
            col.prop(s, "world_scene_camera")
        col.prop(s, "main_camera")
        col.prop(s, "subject_height")
        col.prop(s, "result_path")
        col.operator("keypose.reconstruct", icon='POSE_HLT')
        col.operator("keypose.load_result", icon='FILE_TICK')


class KEYPOSE_PT_verify(_ClipPanel, bpy.types.Panel):
    bl_label = "Verify"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        s = context.scene.keypose
        col = self.layout.column()
        col.prop(s, "ref_camera")
        col.operator("keypose.camera_from_truth", icon='CAMERA_DATA')
        col.prop(s, "ref_clip")
        col.prop(s, "verify_every")
        col.prop(s, "verify_engine")
        col.prop(s, "output_dir")
        col.operator("keypose.render_verification", icon='RENDER_STILL')
        row = col.row(align=True)       # issue 14: 3D to check with one camera
        row.operator("keypose.check_views", icon='VIEW_CAMERA')
        row.operator("keypose.turntable", icon='FILE_MOVIE')


class KEYPOSE_PT_export(_ClipPanel, bpy.types.Panel):
    bl_label = "Export"
    bl_parent_id = "KEYPOSE_PT_clip"

    def draw(self, context):
        row = self.layout.row(align=True)
        row.operator("keypose.export_bvh")
        row.operator("keypose.export_fbx")
        row.operator("keypose.export_result")


class KEYPOSE_PT_summary(bpy.types.Panel):
    """Where the workflow stands, in the 3D viewport's sidebar."""
    bl_label = "Keypose Mocap"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Keypose"

    def draw(self, context):
        s = context.scene.keypose
        col = self.layout.column()
        col.label(text=f"Clip: {s.clip.name if s.clip else '(none)'}")
        col.label(text=f"Keyframes: {len(s.keyframes)}")
        if s.clip is not None and len(s.keyframes):
            done = sum(tracks.marked_count(s.clip, it.frame) == J for it in s.keyframes)
            col.label(text=f"Annotated: {done}/{len(s.keyframes)}")
        arm = bpy.data.objects.get(armature.ARMATURE_NAME)
        col.label(text=f"Skeleton: {'keyed' if arm and arm.animation_data else 'not built'}")
        _job_row(col, context)
        col.operator("keypose.reconstruct", icon='POSE_HLT')
        col.operator("keypose.preview_lift", icon='ARMATURE_DATA')


CLASSES = (KEYPOSE_UL_keyframes, KEYPOSE_PT_clip, KEYPOSE_PT_setup, KEYPOSE_PT_analyse, KEYPOSE_PT_annotate,
           KEYPOSE_PT_reconstruct, KEYPOSE_PT_verify, KEYPOSE_PT_export, KEYPOSE_PT_summary)
