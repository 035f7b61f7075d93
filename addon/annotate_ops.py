"""The annotation operators: joint markers, proposals, depth flags, the lift preview, annotation files."""
from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from . import armature, jobs, tracks
from ..engine import EngineError
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, default_limb_lengths
from .opsupport import _need_clip, _need_keyframes, analysis_inputs, current_frame, run_analyse, settings_of


# --------------------------------------------------------------------------- annotate
class KEYPOSE_OT_use_frame_as_keyframe(bpy.types.Operator):
    """Add the current frame to the keyframe list to annotate it; once annotated, every later analysis keeps it"""
    bl_idname = "keypose.use_frame_as_keyframe"
    bl_label = "Use This Frame as a Keyframe"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if not _need_clip(cls, context):
            return False
        if _current_item(context) is not None:
            cls.poll_message_set("this frame is already a keyframe")
            return False
        return True

    def execute(self, context):
        s = settings_of(context)
        frame = current_frame(context)
        if not 0 <= frame < s.clip.frame_duration:
            self.report({'ERROR'}, f"frame {frame} is outside the clip")
            return {'CANCELLED'}
        it = tracks.ensure_keyframe_item(s, frame)
        it.upper = it.lower = False
        it.kept = True            # the person's choice, not the analysis'
        s.keyframe_index = [k.frame for k in s.keyframes].index(frame)
        self.report({'INFO'}, f"frame {frame} added to the keyframes: place its joint markers")
        return {'FINISHED'}


def _current_item(context):
    s = settings_of(context)
    frame = current_frame(context)
    for it in s.keyframes:
        if it.frame == frame:
            return it
    return None


def _need_current_keyframe(cls, context) -> bool:
    if not _need_keyframes(cls, context):
        return False
    if _current_item(context) is None:
        cls.poll_message_set("go to a keyframe first (pick one in the keyframe list)")
        return False
    return True


def default_figure(setup, size) -> np.ndarray:
    """(J, 2) a standing stick figure spanning the set-up head-to-feet height, for dragging."""
    w, h = size
    if setup is not None:
        head = np.array(setup["head"])
        feet = 0.5 * (np.array(setup["l_foot"]) + np.array(setup["r_foot"]))
    else:
        head, feet = np.array([0.5 * w, 0.2 * h]), np.array([0.5 * w, 0.85 * h])
    from ..runner import posemath
    rest = posemath.rest_joints(default_limb_lengths())[:, :2]  # camera x, y of the rest pose
    top, bottom = rest[JOINT_NAMES.index("head")], rest[[JOINT_NAMES.index("l_ankle"), JOINT_NAMES.index("r_ankle")]].mean(0)
    scale = np.linalg.norm(feet - head) / max(np.linalg.norm(bottom - top), 1e-9)
    return head + (rest - top) * scale


class KEYPOSE_OT_add_joint_markers(bpy.types.Operator):
    """Put a marker for every unmarked joint on the current keyframe (a standing figure to drag into place)"""
    bl_idname = "keypose.add_joint_markers"
    bl_label = "Add Joint Markers"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_current_keyframe(cls, context)

    def execute(self, context):
        s = settings_of(context)
        frame = current_frame(context)
        try:
            have = tracks.joints_at(s.clip, frame)
            fig = default_figure(tracks.read_setup(s.clip, s), tracks.clip_size(s.clip))
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        added = 0
        for j, name in enumerate(JOINT_NAMES):
            if np.isnan(have[j]).any():
                tracks.set_marker(s.clip, tracks.joint_track_name(name), frame, fig[j])
                added += 1
        self.report({'INFO'}, f"frame {frame}: added {added} joint markers")
        return {'FINISHED'}


class KEYPOSE_OT_propose_joints(jobs.JobOperator, bpy.types.Operator):
    """Fill the current keyframe's unmarked joints from the most similar annotated keyframe; Esc cancels"""
    bl_idname = "keypose.propose_joints"
    bl_label = "Propose Joints"
    bl_options = {'REGISTER', 'UNDO'}
    overwrite: BoolProperty(name="Overwrite", default=False, description="Replace markers already placed")

    @classmethod
    def poll(cls, context):
        return _need_current_keyframe(cls, context)

    def prepare(self, context):
        # A job: with a cold cache the analysis behind a proposal takes seconds.
        s = settings_of(context)
        frame, clip, overwrite = current_frame(context), s.clip, self.overwrite
        ann, inputs = tracks.read_annotations(s.clip, s), analysis_inputs(context)

        def compute(progress):
            from ..engine import progress as prog
            from ..engine.frames import open_frames
            from ..engine.transfer import propose
            analysis = run_analyse(inputs, prog.scaled(progress, 0.0, 0.9))
            out = propose(frame, open_frames(inputs["video"]), analysis, ann)
            return np.asarray(out[0] if isinstance(out, tuple) else out, float)   # (joints, confidence)

        def apply(context, proposed):
            have = tracks.joints_at(clip, frame)
            n = 0
            for j, name in enumerate(JOINT_NAMES):
                if np.isfinite(proposed[j]).all() and (overwrite or np.isnan(have[j]).any()):
                    tracks.set_marker(clip, tracks.joint_track_name(name), frame, proposed[j])
                    n += 1
            self.report({'INFO'}, f"frame {frame}: proposed {n} joints")
        return jobs.Job("Propose joints", compute, apply)


class KEYPOSE_OT_toggle_depth(bpy.types.Operator):
    """Flip which end of this link is nearer the camera on the current keyframe (updates the preview)"""
    bl_idname = "keypose.toggle_depth"
    bl_label = "Toggle Depth"
    bl_options = {'REGISTER', 'UNDO'}
    link: EnumProperty(name="Link", items=[(n, n, "") for n in LINK_NAMES])
    unset: BoolProperty(name="Unset", default=False, description="Clear the flag: the depth is not known")

    @classmethod
    def poll(cls, context):
        return _need_current_keyframe(cls, context)

    def execute(self, context):
        item = _current_item(context)
        k = LINK_NAMES.index(self.link)
        depth = list(item.depth)
        depth[k] = 0 if self.unset else -1 if depth[k] == 1 else 1      # unset -> away -> toward -> away ...
        item.depth = depth
        from .depth_ops import mark_set
        mark_set(item, k)                  # the person's flag now, not the prior's proposal
        if bpy.data.objects.get(PREVIEW_NAME) is not None:
            try:
                update_preview(context)
            except EngineError as exc:  # an incomplete keyframe: keep the flag, say why
                self.report({'WARNING'}, f"preview not updated: {exc}")
        return {'FINISHED'}


PREVIEW_NAME = "Keypose Preview"


def update_preview(context):
    """Pose the preview armature as the Taylor lift of the current keyframe; returns it."""
    s = settings_of(context)
    item = _current_item(context)
    if item is None:
        raise EngineError(f"frame {current_frame(context)} is not a keyframe")
    joints = tracks.joints_at(s.clip, item.frame)
    missing = [JOINT_NAMES[j] for j in np.flatnonzero(np.isnan(joints).any(1))]
    if missing:
        raise EngineError(f"keyframe {item.frame}: joints not marked: {', '.join(missing)}")
    depth = np.array(item.depth)
    depth = np.where(depth == 0, 1, depth)   # preview unset links as "away" (the engine insists)
    lengths = np.array(s.limb_lengths) if s.use_custom_lengths else default_limb_lengths()
    from ..engine.lift import lift
    x3, _scale = lift(joints[None], depth[None], lengths, frames=[item.frame])
    obj = bpy.data.objects.get(PREVIEW_NAME)
    if obj is None or obj.type != 'ARMATURE':
        obj = armature.build_armature(context, lengths, name=PREVIEW_NAME, body=False)
    result = {"joints_3d": x3}
    armature.pose_now(obj, result)
    return obj


class KEYPOSE_OT_preview_lift(bpy.types.Operator):
    """Show the current keyframe's 3D key pose (Taylor lift) as the 'Keypose Preview' armature"""
    bl_idname = "keypose.preview_lift"
    bl_label = "Preview Key Pose"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_current_keyframe(cls, context)

    def execute(self, context):
        try:
            update_preview(context)
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        return {'FINISHED'}


class KEYPOSE_OT_reset_lengths(bpy.types.Operator):
    """Set the limb lengths back to the anthropometric table (de Leva 1996, Winter 2009, Harrington 2007)"""
    bl_idname = "keypose.reset_lengths"
    bl_label = "Reset Lengths"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "keypose", None) is not None

    def execute(self, context):
        s = settings_of(context)
        s.limb_lengths = [float(v) for v in default_limb_lengths()]
        s.use_custom_lengths = False
        return {'FINISHED'}


class KEYPOSE_OT_export_annotations(bpy.types.Operator, ExportHelper):
    """Save the annotations as the keypose-annotations JSON (atomic; the old file is backed up)"""
    bl_idname = "keypose.export_annotations"
    bl_label = "Export Annotations"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return _need_clip(cls, context)

    def execute(self, context):
        from ..engine import annotations
        s = settings_of(context)
        try:
            ann = tracks.read_annotations(s.clip, s)
            backup = annotations.save(ann, self.filepath)
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, f"{self.filepath}: {jobs.describe(exc)}")
            return {'CANCELLED'}
        s.annotations_path = self.filepath
        self.report({'INFO'}, f"saved {len(ann.frames)} annotated frames to {self.filepath}"
                    + (f" (previous file kept as {backup.name})" if backup else ""))
        return {'FINISHED'}


class KEYPOSE_OT_import_annotations(bpy.types.Operator, ImportHelper):
    """Load a keypose-annotations JSON into the clip's joint tracks and the keyframe list"""
    bl_idname = "keypose.import_annotations"
    bl_label = "Import Annotations"
    bl_options = {'REGISTER', 'UNDO'}
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return _need_clip(cls, context)

    def execute(self, context):
        from ..engine import annotations
        s = settings_of(context)
        try:
            ann = annotations.load(self.filepath)
            tracks.write_annotations(s.clip, s, ann)
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        s.annotations_path = self.filepath
        self.report({'INFO'}, f"loaded {len(ann.frames)} annotated frames from {self.filepath}")
        return {'FINISHED'}
