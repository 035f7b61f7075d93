"""The ``keypose.*`` operators: thin, each one gathers its inputs and calls a function.

Long ones (find keyframes, reconstruct, render verification) are :class:`jobs.JobOperator`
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

from . import armature, jobs, tracks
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
    """Build (or rebuild) "Keypose Skeleton" for a result and key it; returns the armature.

    The function the batch/demo scripts call.  ``matrix`` (4, 4) is the fixed transform
    camera frame -> world.  By default, when the scene names a main camera, the armature
    is parented to it (so it follows a moving camera) with the OpenCV -> Blender camera
    axes as its transform; otherwise it is :data:`posemath.CAM_TO_BLENDER`.
    With ``place`` (and a main camera and the result's ``scale``), the motion is first moved
    to the weak-perspective depth that camera implies; callers that place it themselves
    (the batch, aligned to a truth) pass ``place=False``.
    """
    from . import safety
    with safety.undo_on_error(context):       # a failure leaves no half-built skeleton behind
        return _key_result(context, result, mode=mode, matrix=matrix, place=place, report=report)


def _key_result(context, result: dict, *, mode, matrix, place, report):
    from ..runner import posemath
    s = getattr(context.scene, "keypose", None)
    parent = None
    if matrix is None and s is not None and s.main_camera is not None:
        parent, matrix = s.main_camera, _cv_axes()
    clip = s.clip if s is not None else None
    start = tracks.engine_to_scene_frame(clip, 0) if clip is not None else context.scene.frame_start
    if place and parent is not None and "scale" in result:
        # The result's depth is only relative: at the subject's metric height, stand it where
        # the main camera sees the person, so a reference camera sees the armature too (Verify).
        from ..engine.placement import to_subject_height
        height = s.subject_height if s is not None else 1.75
        result = to_subject_height(result, height)
        result = dict(result, joints_3d=_placed_in_camera(context, parent, result, start))
    lengths, worst = posemath.result_lengths(np.asarray(result["joints_3d"], float))
    if worst > 1e-6:
        report({'INFO'}, f"the result's limb lengths vary by up to {100 * worst:.2f}% over the frames; "
                         "bones are stretched per frame to follow them")
    obj = armature.build_armature(context, lengths, matrix=matrix, parent=parent)
    armature.key_armature(context, obj, result, frame_start=start, mode=mode, report=report)
    return obj


def _placed_in_camera(context, camera, result: dict, start: int) -> np.ndarray:
    """``joints_3d`` moved to the weak-perspective depth the main camera implies, per frame.

    The intrinsics are the camera's lens and sensor over the clip's own pixel size (the
    result's pixels), never the scene's render size.
    """
    from ..runner import posemath
    from . import anim_compat
    from ..engine.placement import place_in_camera
    n = len(result["joints_3d"])
    cam = camera.data
    frames = start + np.arange(n)
    lens = np.full(n, cam.lens)
    anim = cam.animation_data
    curve = None
    if anim is not None and anim.action is not None:
        curve = anim_compat.fcurves_for(anim.action, cam).find("lens", 0)
    if curve is not None:
        lens = np.array([curve.evaluate(float(f)) for f in frames])
    width, height = _image_size(context, camera)
    K = posemath.camera_intrinsics(lens, cam.sensor_width, cam.sensor_height, cam.sensor_fit,
                                   cam.shift_x, cam.shift_y, width, height)
    return place_in_camera(result, K)


def _image_size(context, camera) -> tuple:
    """Pixel size of the main camera's images: the clip's, else the one the camera was built for."""
    s = getattr(context.scene, "keypose", None)
    if s is not None and s.clip is not None:
        return tracks.clip_size(s.clip)
    if "keypose_width" in camera:
        return int(camera["keypose_width"]), int(camera["keypose_height"])
    raise EngineError(f"camera {camera.name}: unknown image size; pick the clip first (Keypose > Clip)")


def _cv_axes() -> np.ndarray:
    from ..runner import posemath
    m = np.eye(4)
    m[:3, :3] = posemath.CV_TO_BLENDER_CAMERA
    return m


class KEYPOSE_OT_load_result(bpy.types.Operator, ImportHelper):
    """Build and key the 'Keypose Skeleton' armature from a result.npz"""
    bl_idname = "keypose.load_result"
    bl_label = "Load Result"
    bl_options = {'REGISTER', 'UNDO'}
    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "keypose", None) is not None

    def execute(self, context):
        from ..engine import results
        s = settings_of(context)
        try:
            result = results.load(self.filepath)
            if s.clip is not None:
                from ..engine.placement import check_fits_clip
                check_fits_clip(result, *tracks.clip_size(s.clip), s.clip.frame_duration, source=self.filepath)
            key_result(context, result, mode=s.key_mode, report=self.report)
        except Exception as exc:  # the boundary: one line, the scene as it was
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        s.result_path = self.filepath
        return {'FINISHED'}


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

        def compute(progress):   # the batch's own phase functions (runner.phases), on the worker thread
            from ..runner.phases import reconstruct_video
            return reconstruct_video(inputs, ann, out, solver=solver, person_height=height, progress=progress)

        def apply(context, result):
            key_result(context, result, mode=mode, report=self.report)
        return jobs.Job("Reconstruct", compute, apply)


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
)
