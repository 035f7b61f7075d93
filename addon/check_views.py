"""The check views in Blender (issue 14 item 4): side and top cameras, and a turntable MP4.

:func:`build_check_cameras` places "Keypose Side" and "Keypose Top", orthographic, where the
engine's check pictures look from (:func:`runner.viewmath.check_cameras`, from
:mod:`engine.check_views`), in a collection of their own; the scene camera is left alone.
:func:`render_turntable` renders a camera circling the armature over a frame range with
Workbench into an MP4 through Blender's FFmpeg writer, in a scene of its own (as
:mod:`.verify` does): the user's scene and its settings are not touched.
"""
from __future__ import annotations

import numpy as np
import bpy
from mathutils import Matrix

from ..engine import EngineError
from ..runner import viewmath
from . import armature

COLLECTION = "Keypose Check Views"
CAMERA_NAMES = {"side": "Keypose Side", "top": "Keypose Top"}
OWNED = "keypose_check_view"


def skeleton(context=None):
    """The "Keypose Skeleton" armature, or EngineError."""
    arm = bpy.data.objects.get(armature.ARMATURE_NAME)
    if arm is None or arm.type != 'ARMATURE':
        raise EngineError("no 'Keypose Skeleton' armature: reconstruct or load a result first")
    return arm


def armature_joints(context, arm, frames) -> np.ndarray:
    """(len(frames), J, 3) the armature's joints in the world at these scene frames.

    The scene's current frame is put back afterwards.
    """
    scene = context.scene
    current, sub = scene.frame_current, scene.frame_subframe
    out = []
    try:
        for f in frames:
            scene.frame_set(int(f))
            out.append(armature.joint_world_positions(arm))
    finally:
        scene.frame_set(current, subframe=sub)
    return np.array(out)


def _collection(context):
    coll = bpy.data.collections.get(COLLECTION) or bpy.data.collections.new(COLLECTION)
    if coll.name not in context.scene.collection.children:
        context.scene.collection.children.link(coll)
    return coll


def _camera(coll, name: str):
    obj = bpy.data.objects.get(name)
    if obj is not None and (obj.type != 'CAMERA' or not obj.get(OWNED)):
        raise EngineError(f"an object called {name!r} exists and is not Keypose's; rename it first")
    if obj is None:
        obj = bpy.data.objects.new(name, bpy.data.cameras.new(name))
        obj[OWNED] = True
    if obj.name not in coll.objects:
        coll.objects.link(obj)
    return obj


def build_check_cameras(context) -> dict:
    """Place the side and top cameras from the armature's motion over the scene's frame range.

    Returns
    -------
    dict
        ``{view: camera object}``.
    """
    arm = skeleton(context)
    scene = context.scene
    rows = viewmath.sample_rows(scene.frame_end - scene.frame_start + 1)
    placed = viewmath.check_cameras(armature_joints(context, arm, scene.frame_start + rows))
    coll = _collection(context)
    out = {}
    for view, name in CAMERA_NAMES.items():
        obj = _camera(coll, name)
        cam = obj.data
        cam.type, cam.ortho_scale = 'ORTHO', placed[view]["ortho_scale"]
        cam.sensor_fit, cam.clip_start, cam.clip_end = 'AUTO', 0.01, placed[view]["clip_end"]
        obj.matrix_world = Matrix(placed[view]["matrix"].tolist())
        out[view] = obj
    return out
