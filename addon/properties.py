"""Saved settings (``Scene.keypose``) and transient job state (``WindowManager.keypose_job``)."""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, BoolVectorProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, IntVectorProperty, PointerProperty,
                       StringProperty)

from ..engine.skeleton import L, default_limb_lengths


def _is_camera(_self, obj) -> bool:
    return obj.type == 'CAMERA'


def _jump_to_keyframe(self, context) -> None:
    """UIList selection moves the scene (and so the clip editor) to that keyframe."""
    if not (0 <= self.keyframe_index < len(self.keyframes)) or self.clip is None:
        return
    from . import tracks
    context.scene.frame_current = tracks.engine_to_scene_frame(self.clip, self.keyframes[self.keyframe_index].frame)


class KEYPOSE_PG_keyframe(bpy.types.PropertyGroup):
    """One keyframe of the analysis (or a frame annotated earlier), with its depth flags."""
    frame: IntProperty(name="Frame", description="0-based video frame", min=0)
    upper: BoolProperty(name="Upper", description="Chosen by the upper-body keyframe set")
    lower: BoolProperty(name="Lower", description="Chosen by the lower-body keyframe set")
    kept: BoolProperty(name="Kept", description="Annotated earlier; not chosen by the latest analysis")
    depth: IntVectorProperty(name="Depth", size=L, min=-1, max=1, default=[0] * L,
                             description="Per link: +1 child end away from the camera, -1 toward, 0 unset")
    proposed: BoolVectorProperty(name="Proposed", size=L, default=[False] * L,
                                 description="Per link: the flag is the pose prior's proposal, not set by you")
    probability: FloatVectorProperty(name="Probability", size=L, min=0.0, max=1.0, default=[1.0] * L,
                                     description="Per link: the pose prior's probability of its proposed flag")


class KEYPOSE_PG_settings(bpy.types.PropertyGroup):
    """Everything the workflow saves with the .blend."""
    clip: PointerProperty(name="Clip", type=bpy.types.MovieClip, description="The input video")
    setup_frame: IntProperty(name="Set-up frame", min=0, description="0-based frame of the set-up marks")
    alpha: FloatProperty(name="alpha", default=0.95, min=0.01, max=1.0,
                         description="Share of frames the keyframes must represent well")
    shared_keyframes: BoolProperty(name="Shared keyframes", default=False,
                                   description="Choose one keyframe set for both body parts together: fewer frames "
                                               "to annotate, fewer key poses")
    use_auto_T: BoolProperty(name="Auto T", default=True, description="T from the frame rate (data default)")
    T: IntProperty(name="T", default=10, min=1, description="Longest run of badly represented frames to interpolate")
    use_auto_beta: BoolProperty(name="Auto beta", default=True,
                                description="Distance threshold from the distance matrices' statistics")
    beta: FloatProperty(name="beta", default=0.0, min=0.0, description="Distance threshold for 'well represented'")
    beta_default: FloatProperty(name="Data beta", default=0.0, description="beta the last analysis derived")
    T_default: IntProperty(name="Data T", default=0, description="T the last analysis used")
    cache_dir: StringProperty(name="Cache", subtype='DIR_PATH', default="//keypose_cache",
                              description="Where the analysis and results are cached")
    keyframes: CollectionProperty(type=KEYPOSE_PG_keyframe)
    keyframe_index: IntProperty(name="Keyframe", default=-1, update=_jump_to_keyframe)
    use_custom_lengths: BoolProperty(name="Custom lengths", default=False,
                                     description="Use the lengths below instead of the anthropometric table")
    limb_lengths: FloatVectorProperty(name="Limb lengths", size=L, min=1e-4, default=list(default_limb_lengths()),
                                      description="Relative limb lengths (any unit)")
    annotations_path: StringProperty(name="Annotations", subtype='FILE_PATH', default="//annotations.json")
    result_path: StringProperty(name="Result", subtype='FILE_PATH', default="//result.npz")
    solver: EnumProperty(name="Solver", items=[("lsq", "Least squares", "Least-squares refinement (engine/refine.py)"),
                                               ("paper", "Paper", "The paper's gradient descent"),
                                               ("none", "None", "The smooth interpolated estimate only")])
    key_mode: EnumProperty(name="Keys", items=[
        ("DENSE", "Every frame", "The engine's slerped rotations keyed on every frame"),
        ("SPARSE", "Key poses + layer", "Keys on the control points, refinement as an NLA layer")])
    subject_height: FloatProperty(name="Subject height", default=1.75, min=0.3, max=3.0, unit='LENGTH',
                                  description="The person's standing height in metres: gives the result its "
                                              "metric size, so it stands at the right depth in front of the main camera")
    placement: EnumProperty(name="Placement", items=[
        ("WORLD", "World", "Over a ground plane in the world, with the estimated camera, when the result has "
                           "world-frame arrays (else in the camera's frame)"),
        ("CAMERA", "Camera", "In the main camera's frame (follows the main camera if one is set)")])
    world_scene_camera: BoolProperty(name="Make it the scene camera", default=False,
                                     description="World placement: make the Keypose Camera the scene's camera")
    main_camera: PointerProperty(name="Main camera", type=bpy.types.Object, poll=_is_camera,
                                 description="Camera of the input video; places the armature in the world")
    ref_camera: PointerProperty(name="Reference camera", type=bpy.types.Object, poll=_is_camera,
                                description="Camera to render the reconstruction from")
    ref_clip: PointerProperty(name="Reference video", type=bpy.types.MovieClip,
                              description="Video seen by the reference camera (optional)")
    verify_every: IntProperty(name="Every k-th frame", default=10, min=1)
    verify_engine: EnumProperty(name="Engine", items=[("BLENDER_WORKBENCH", "Workbench", ""),
                                                      ("CYCLES", "Cycles (CPU)", "")])
    output_dir: StringProperty(name="Output", subtype='DIR_PATH', default="//keypose_out")


class KEYPOSE_PG_job(bpy.types.PropertyGroup):
    """State of the running job: lives on the window manager, never saved."""
    running: BoolProperty(default=False)
    operator: StringProperty(default="")
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    label: StringProperty(default="")
    message: StringProperty(default="")


CLASSES = (KEYPOSE_PG_keyframe, KEYPOSE_PG_settings, KEYPOSE_PG_job)
RNA_PROPS = (
    (bpy.types.Scene, "keypose", lambda: PointerProperty(type=KEYPOSE_PG_settings)),
    (bpy.types.WindowManager, "keypose_job", lambda: PointerProperty(type=KEYPOSE_PG_job)),
)
