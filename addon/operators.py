"""The ``keypose.*`` operators: thin, each one gathers its inputs and calls a function.

Long ones (learn subject, find keyframes, load result, reconstruct, render verification) are :class:`jobs.JobOperator`
s: modal with progress and Esc in the UI, blocking from Python and in ``blender -b``.
Every poll is a cheap check that says why a button is disabled (``poll_message_set``).

The annotation operators live in :mod:`addon.annotate_ops`, the shared checks in
:mod:`addon.opsupport`; :data:`CLASSES` lists them all.
"""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper, orientation_helper

from . import armature, check_ops, jobs, tracks
from ..engine import EngineError
from ..engine.annotations import SETUP_MARKS
from .annotate_ops import PREVIEW_NAME  # noqa: F401  (the preview armature's name)
from .annotate_ops import (
    KEYPOSE_OT_add_joint_markers, KEYPOSE_OT_export_annotations, KEYPOSE_OT_import_annotations,
    KEYPOSE_OT_preview_lift, KEYPOSE_OT_propose_joints, KEYPOSE_OT_reset_lengths, KEYPOSE_OT_toggle_depth,
    KEYPOSE_OT_use_frame_as_keyframe)
from .depth_ops import KEYPOSE_OT_propose_depth
from .opsupport import (
    _need_armature, _need_clip, _need_keyframes, _need_setup, _setup_or_error, abspath, analysis_inputs,
    current_frame, run_analyse, settings_of)


# ------------------------------------------------------------------------------- clip
class KEYPOSE_OT_load_clip(bpy.types.Operator, ImportHelper):
    """Open a video file, or the first image of a numbered sequence, as the input clip"""
    bl_idname = "keypose.load_clip"
    bl_label = "Open Video"
    bl_options = {'REGISTER', 'UNDO'}
    filter_glob: StringProperty(default="*.mp4;*.mov;*.avi;*.mkv;*.png;*.jpg;*.jpeg", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        try:
            clip = bpy.data.movieclips.load(self.filepath, check_existing=True)
        except RuntimeError as exc:
            self.report({'ERROR'}, f"{self.filepath}: cannot open as a clip ({exc})")
            return {'CANCELLED'}
        try:
            tracks.clip_size(clip)
        except EngineError as exc:
            if clip.users == 0:
                bpy.data.movieclips.remove(clip)
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        settings_of(context).clip = clip
        context.scene.frame_start = clip.frame_start
        context.scene.frame_end = clip.frame_start + clip.frame_duration - 1
        for area in context.screen.areas if context.screen else ():
            if area.type == 'CLIP_EDITOR':
                area.spaces.active.clip = clip
        return {'FINISHED'}


# ----------------------------------------------------------------------------- set-up
class KEYPOSE_OT_add_setup_tracks(bpy.types.Operator):
    """Create the head, left foot and right foot set-up marks on the current frame, to be moved onto the person"""
    bl_idname = "keypose.add_setup_tracks"
    bl_label = "Create Set-up Tracks"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_clip(cls, context)

    def execute(self, context):
        s = settings_of(context)
        try:
            w, h = tracks.clip_size(s.clip)
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        frame = current_frame(context)
        s.setup_frame = frame
        # A guess the person drags into place: head high in the middle, feet below.
        guess = {"head": (0.5 * w, 0.2 * h), "l_foot": (0.55 * w, 0.85 * h), "r_foot": (0.45 * w, 0.85 * h)}
        for mark in SETUP_MARKS:
            track = tracks._tracks(s.clip).get(tracks.setup_track_name(mark))
            if tracks.marker_at(track, tracks.to_clip_frame(s.clip, frame)) is None:
                tracks.set_marker(s.clip, tracks.setup_track_name(mark), frame, guess[mark])
        self.report({'INFO'}, f"set-up marks on frame {frame}: move them onto the head and the feet")
        return {'FINISHED'}


class KEYPOSE_OT_learn_subject(jobs.JobOperator, bpy.types.Operator):
    """Learn the person's head and feet colours from the set-up frame (checks the set-up marks)"""
    bl_idname = "keypose.learn_subject"
    bl_label = "Learn Subject"

    @classmethod
    def poll(cls, context):
        return _need_setup(cls, context)

    def prepare(self, context):
        # A job: the first call loads OpenCV and decodes the video (seconds on a long file).
        s = settings_of(context)
        setup, video = _setup_or_error(s.clip, s), tracks.video_path(s.clip)

        def compute(progress):
            from ..engine.frames import open_frames
            image = open_frames(video).read(setup["frame"])
            if image is None:
                raise EngineError(f"{video}: frame {setup['frame']} cannot be decoded")
            from ..engine.setup_check import learn_subject   # the local surround when the frame-wide colours fail
            return learn_subject(image, setup)

        def apply(context, learnt):
            _model, notes, _weak = learnt
            for note in notes:
                self.report({'WARNING'}, note)
            self.report({'INFO'}, f"learnt the subject on frame {setup['frame']}")
        return jobs.Job("Learn subject", compute, apply)


# ---------------------------------------------------------------------------- analyse
def _load_picture(path):
    """Load (or reload) an analysis picture as a Blender image; None if the file is missing."""
    path = Path(path)
    if not path.exists():
        return None
    img = bpy.data.images.load(str(path), check_existing=True)
    img.reload()      # re-running the analysis rewrites the file under the same name
    return img


def _pictures_of(analysis) -> list:
    pics = getattr(analysis, "pictures", None)
    if isinstance(pics, dict):
        return list(pics.values())
    return [getattr(analysis, n) for n in dir(analysis) if n.endswith("_path") and getattr(analysis, n)]


def apply_analysis(context, analysis) -> None:
    """Fill the keyframe list from an analysis, keeping every annotated frame and its flags."""
    s = settings_of(context)
    chose = analysis.keyframe_parts()            # every keyframe -> the parts that chose it
    annotated = set(tracks.annotated_frames(s.clip))
    old = {it.frame: (tuple(it.depth)) for it in s.keyframes}
    s.keyframes.clear()
    for frame in sorted(set(chose) | annotated):
        it = tracks.ensure_keyframe_item(s, frame)
        it.upper, it.lower = ("upper" in chose.get(frame, ()), "lower" in chose.get(frame, ()))
        it.kept = frame not in chose
        if frame in old:
            it.depth = old[frame]
    beta = getattr(analysis, "beta", None)
    s.beta_default = float(beta["upper"] if isinstance(beta, dict) else getattr(analysis.upper, "beta", 0.0))
    from ..engine.keyframes import scaled_T
    s.T_default = scaled_T(fps=getattr(analysis, "fps", None))       # what "Auto T" used
    shown = [_load_picture(path) for path in _pictures_of(analysis)]
    shown = [img for img in shown if img is not None]
    # Put the first picture (the upper-body distance matrix) in any open Image Editor.
    screen = getattr(context, "screen", None)
    for area in screen.areas if screen is not None and shown else ():
        if area.type == 'IMAGE_EDITOR' and area.spaces.active.image is None:
            area.spaces.active.image = shown[0]


class KEYPOSE_OT_find_keyframes(jobs.JobOperator, bpy.types.Operator):
    """Analyse the video and choose the keyframes to annotate (keeps existing markers); Esc cancels"""
    bl_idname = "keypose.find_keyframes"
    bl_label = "Find Keyframes"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_setup(cls, context)

    def prepare(self, context):
        inputs = analysis_inputs(context)
        return jobs.Job("Find keyframes", lambda progress: run_analyse(inputs, progress), apply_analysis)


# ------------------------------------------------------------------------ reconstruct
def key_result(context, result: dict, *, mode: str = "DENSE", matrix=None, place: bool = True, report=print):
    """Build (or rebuild) "Keypose Skeleton" for a result and key it, blocking; returns the armature.

    The function the batch/demo scripts call (:func:`.keying.key_now`; the panel's jobs run
    the same parts in steps).  ``matrix`` (4, 4) is the fixed transform camera frame ->
    world.  By default, when the scene names a main camera, the armature is parented to it
    (so it follows a moving camera) with the OpenCV -> Blender camera axes as its
    transform; otherwise it is :data:`posemath.CAM_TO_BLENDER`.  With ``place`` (and a main
    camera and the result's ``scale``), the motion is stood at the depth that camera
    implies for the scene's subject height.  With ``place``, no ``matrix`` and a result
    with world-frame arrays (and the placement setting World), the armature is keyed in the
    world over a ground plane with the estimated camera (:mod:`addon.world_scene`).  A
    failure leaves no half-built skeleton.
    """
    from . import keying
    return keying.key_now(context, result, mode=mode, matrix=matrix, place=place, report=report)


def keying_job(label: str, target, compute_result, report, done=None):
    """A :class:`jobs.Job` that computes a result off the main thread and keys it in steps.

    ``compute_result(progress) -> result dict`` (no bpy); the result is placed and planned
    on the worker thread too (:func:`.keying.prepare`), then written a few curves per timer
    tick (:func:`.keying.key_steps`).  ``done(context)`` runs after the last step.
    """
    from . import keying

    def compute(progress):
        return keying.prepare(target, compute_result(progress))

    def apply(context, prepared):
        yield from keying.key_steps(context, prepared, report=report)
        if done is not None:
            done(context)
    return jobs.Job(label, compute, apply)


class KEYPOSE_OT_load_result(jobs.JobOperator, bpy.types.Operator, ImportHelper):
    """Build and key the 'Keypose Skeleton' armature from a result.npz; Esc cancels"""
    bl_idname = "keypose.load_result"
    bl_label = "Load Result"
    bl_options = {'REGISTER', 'UNDO'}
    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})
    invoke = ImportHelper.invoke      # the file browser first; its execute then runs as a job

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "keypose", None) is not None

    def prepare(self, context):
        from . import keying
        s = settings_of(context)
        path = self.filepath
        fits = (*tracks.clip_size(s.clip), s.clip.frame_duration) if s.clip is not None else None
        target = keying.gather(context, mode=s.key_mode)

        def load(progress):
            from ..engine import results
            result = results.load(path)
            if fits is not None:
                from ..engine.placement import check_fits_clip
                check_fits_clip(result, *fits, source=path)
            return result

        def done(context):
            settings_of(context).result_path = path
        return keying_job("Load result", target, load, self.report, done)


class KEYPOSE_OT_reconstruct(jobs.JobOperator, bpy.types.Operator):
    """Transfer the joints to every frame, reconstruct the 3D motion and key the armature; Esc cancels"""
    bl_idname = "keypose.reconstruct"
    bl_label = "Reconstruct"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_keyframes(cls, context)

    def prepare(self, context):
        s = settings_of(context)
        inputs = analysis_inputs(context)
        ann = tracks.read_annotations(s.clip, s)
        wanted = [it.frame for it in s.keyframes if not it.kept]
        missing = ann.missing(wanted)
        if missing:
            raise EngineError(f"keyframes without annotation: {missing[:10]}{' ...' if len(missing) > 10 else ''}")
        out, solver, mode, height = str(abspath(s.result_path)), s.solver, s.key_mode, s.subject_height

        from . import keying
        target = keying.gather(context, mode=mode)

        def compute(progress):   # the batch's own phase functions (runner.phases), on the worker thread
            from ..runner.phases import reconstruct_video
            return reconstruct_video(inputs, ann, out, solver=solver, person_height=height, progress=progress)
        return keying_job("Reconstruct", target, compute, self.report)


# ----------------------------------------------------------------------------- verify
class KEYPOSE_OT_camera_from_truth(bpy.types.Operator, ImportHelper):
    """Build the main or reference camera from known parameters (an .npz with K, R, t or K_ref, R_ref, t_ref)"""
    bl_idname = "keypose.camera_from_truth"
    bl_label = "Camera from Parameters"
    bl_options = {'REGISTER', 'UNDO'}
    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})
    which: EnumProperty(name="Camera", items=[("REFERENCE", "Reference", ""), ("MAIN", "Main", "")])
    frame: IntProperty(name="Frame", default=0, min=0, description="Row of per-frame parameters to use")

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "keypose", None) is not None

    def execute(self, context):
        from . import verify
        try:
            cam = verify.camera_from_file(context, self.filepath, self.which == 'REFERENCE', self.frame)
        except Exception as exc:  # the boundary: one line, the scene as it was
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        s = settings_of(context)
        if self.which == 'REFERENCE':
            s.ref_camera = cam
        else:
            s.main_camera = cam
        return {'FINISHED'}


class KEYPOSE_OT_render_verification(jobs.JobOperator, bpy.types.Operator):
    """Render the reconstruction from the reference camera every k-th frame, beside the reference and input frames"""
    bl_idname = "keypose.render_verification"
    bl_label = "Render Verification"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "keypose", None)
        if s is None or s.ref_camera is None:
            cls.poll_message_set("pick or build a reference camera first (Verify)")
            return False
        return _need_armature(cls)

    def prepare(self, context):
        from . import verify
        return verify.verification_job(context)


# ----------------------------------------------------------------------------- export
class _ExportArmature(ExportHelper):
    """Shared body of the BVH and FBX exports: validate, call the bundled exporter, report."""
    export_name = ""   # the function in addon/exports.py

    @classmethod
    def poll(cls, context):
        return _need_armature(cls)

    def execute(self, context):
        from . import exports
        try:
            getattr(exports, self.export_name)(context, self.filepath, axis_forward=self.axis_forward,
                                               axis_up=self.axis_up,
                                               warn=lambda message: self.report({'WARNING'}, message))
        except Exception as exc:  # the boundary: one line, the temporary export rig is already gone
            self.report({'ERROR'}, f"{self.filepath}: {jobs.describe(exc)}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"wrote {self.filepath} ({self.axis_up} up, {self.axis_forward} forward)")
        return {'FINISHED'}


@orientation_helper(axis_forward='-Z', axis_up='Y')
class KEYPOSE_OT_export_bvh(_ExportArmature, bpy.types.Operator):
    """Export the keyed armature's motion as BVH (Blender's bundled exporter; Y up by default)"""
    bl_idname = "keypose.export_bvh"
    bl_label = "Export BVH"
    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={'HIDDEN'})
    export_name = "export_bvh"


@orientation_helper(axis_forward='-Z', axis_up='Y')
class KEYPOSE_OT_export_fbx(_ExportArmature, bpy.types.Operator):
    """Export the keyed armature and body as FBX, one take (Blender's bundled exporter; Y up by default)"""
    bl_idname = "keypose.export_fbx"
    bl_label = "Export FBX"
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={'HIDDEN'})
    export_name = "export_fbx"


class KEYPOSE_OT_export_result(bpy.types.Operator, ExportHelper):
    """Copy the engine's result.npz (validated) to a file of your choice"""
    bl_idname = "keypose.export_result"
    bl_label = "Export Result"
    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "keypose", None)
        if s is None or not abspath(s.result_path).exists():
            cls.poll_message_set("no result file yet (Reconstruct writes it)")
            return False
        return True

    def execute(self, context):
        from ..engine import results
        s = settings_of(context)
        try:
            data = results.load(abspath(s.result_path))
            results.save(self.filepath, **data)
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"wrote {self.filepath}")
        return {'FINISHED'}


CLASSES = (
    KEYPOSE_OT_load_clip, KEYPOSE_OT_add_setup_tracks, KEYPOSE_OT_learn_subject,
    KEYPOSE_OT_find_keyframes, KEYPOSE_OT_use_frame_as_keyframe, KEYPOSE_OT_add_joint_markers,
    KEYPOSE_OT_propose_joints,
    KEYPOSE_OT_toggle_depth, KEYPOSE_OT_propose_depth, KEYPOSE_OT_preview_lift, KEYPOSE_OT_reset_lengths,
    KEYPOSE_OT_export_annotations, KEYPOSE_OT_import_annotations, KEYPOSE_OT_load_result,
    KEYPOSE_OT_reconstruct, KEYPOSE_OT_camera_from_truth, KEYPOSE_OT_render_verification,
    KEYPOSE_OT_export_bvh, KEYPOSE_OT_export_fbx, KEYPOSE_OT_export_result,
) + check_ops.CLASSES            # issue 14: check views and the turntable
