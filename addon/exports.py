"""Exports through Blender's bundled exporters (BVH, FBX) of the keyed armature."""
from __future__ import annotations

from pathlib import Path

import bpy

from ..engine import EngineError
from . import armature


def _armature(name: str = armature.ARMATURE_NAME):
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != 'ARMATURE':
        raise EngineError(f"no armature called {name!r}: reconstruct or load a result first")
    return obj


def _select_only(context, objects) -> None:
    for o in context.view_layer.objects:
        o.select_set(False)
    for o in objects:
        o.select_set(True)
    context.view_layer.objects.active = objects[0]


def export_bvh(context, filepath, name: str = armature.ARMATURE_NAME) -> Path:
    """Write the armature's motion over the scene's frame range as BVH (io_anim_bvh)."""
    import addon_utils
    addon_utils.enable("io_anim_bvh", default_set=False)
    obj = _armature(name)
    _select_only(context, [obj])
    scene = context.scene
    bpy.ops.export_anim.bvh(filepath=str(filepath), frame_start=scene.frame_start, frame_end=scene.frame_end,
                            rotate_mode='NATIVE', root_transform_only=True)
    return Path(filepath)


def export_fbx(context, filepath, name: str = armature.ARMATURE_NAME) -> Path:
    """Write the armature (and its body mesh) with baked animation as FBX (io_scene_fbx)."""
    import addon_utils
    addon_utils.enable("io_scene_fbx", default_set=False)
    obj = _armature(name)
    objects = [obj] + [c for c in obj.children if c.type == 'MESH']
    _select_only(context, objects)
    bpy.ops.export_scene.fbx(filepath=str(filepath), use_selection=True, object_types={'ARMATURE', 'MESH'},
                             bake_anim=True, add_leaf_bones=False)
    return Path(filepath)
