"""BVH and FBX of the keyed armature through Blender's bundled exporters, and their import.

The "Keypose Skeleton" lives in the camera frame (y down) under a fixed transform or a
moving main camera, which the BVH exporter ignores (it writes armature space: the file
came out upside down).  So each export first builds a temporary armature whose own
space *is* the file's axes (:func:`exportmath.axis_matrix`), with the same bones and the
motion as Blender evaluates it on every frame (keys, NLA layers, the camera it follows),
one action, no other objects' animation; then the exporter writes that and the temporary
data is removed.  The user's objects, selection and frame are left as they were.
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..engine import EngineError
from ..runner import posemath
from . import anim_compat, armature, exportmath

EXPORT_NAME = "Keypose Export"


def _armature(name: str = armature.ARMATURE_NAME):
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != 'ARMATURE':
        raise EngineError(f"no armature called {name!r}: reconstruct or load a result first")
    return obj


def _mat(m) -> Matrix:
    return Matrix([list(map(float, row)) for row in np.asarray(m)])


def evaluated_bases(context, src, frames) -> tuple:
    """``(world (N, 4, 4), {bone: (N, 4, 4) matrix_basis})`` of ``src`` as evaluated per frame."""
    scene = context.scene
    world = np.empty((len(frames), 4, 4))
    bases = {pb.name: np.empty((len(frames), 4, 4)) for pb in src.pose.bones}
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        world[i] = np.array(src.matrix_world)
        for pb in src.pose.bones:
            bases[pb.name][i] = np.array(pb.matrix_basis)
    return world, bases


def _decompose(m: np.ndarray) -> tuple:
    """(N, 4, 4) -> location (N, 3), quaternion wxyz (N, 4, continuous), scale (N, 3)."""
    from scipy.spatial.transform import Rotation
    scale = np.linalg.norm(m[:, :3, :3], axis=1)
    rot = m[:, :3, :3] / scale[:, None, :]
    quat = Rotation.from_matrix(rot).as_quat(scalar_first=True)
    return m[:, :3, 3], posemath.hemisphere_continuous(quat[:, None, :])[:, 0], scale


def _build_rig(context, src, to_file: np.ndarray):
    """An armature with ``src``'s bones, standing upright in the file's axes (armature space)."""
    data = bpy.data.armatures.new(EXPORT_NAME)
    rig = bpy.data.objects.new(EXPORT_NAME, data)
    context.scene.collection.objects.link(rig)
    # upright as the standalone skeleton stands in the world, then into the file's axes
    rest = np.eye(4)
    rest[:3, :3] = to_file @ posemath.CAM_TO_BLENDER
    view_layer = context.view_layer
    view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        for bone in src.data.bones:
            eb = data.edit_bones.new(bone.name)
            eb.head, eb.tail = (0.0, 0.0, 0.0), (0.0, bone.length, 0.0)
            eb.matrix = _mat(rest) @ bone.matrix_local
        for bone in src.data.bones:
            eb = data.edit_bones[bone.name]
            if bone.parent is not None:
                eb.parent = data.edit_bones[bone.parent.name]
                eb.use_connect = bone.use_connect
            eb.inherit_scale = bone.inherit_scale
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    return rig, rest


def _key_rig(rig, src, world, bases, to_file, rest, frames) -> None:
    """Key ``rig`` so its armature space shows ``src``'s world motion in file axes."""
    action = anim_compat.new_action(EXPORT_NAME)
    anim_compat.assign(rig, action)
    curves = anim_compat.fcurves_for(action, rig)
    to_file4 = np.eye(4)
    to_file4[:3, :3] = to_file
    for pb in rig.pose.bones:
        pb.rotation_mode = 'QUATERNION'
        b = bases[pb.name]
        if pb.parent is None:
            # rest_e^-1 (to_file world) rest_s basis: the root carries the object's motion
            r_s = np.array(src.data.bones[pb.name].matrix_local)
            r_e = rest @ r_s
            b = np.linalg.inv(r_e) @ (to_file4 @ world) @ r_s @ b
        loc, quat, scale = _decompose(b)
        path = f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"]'
        for i in range(3):
            anim_compat.key_curve(curves, f"{path}.location", i, pb.name, frames, loc[:, i])
            anim_compat.key_curve(curves, f"{path}.scale", i, pb.name, frames, scale[:, i])
        for i in range(4):
            anim_compat.key_curve(curves, f"{path}.rotation_quaternion", i, pb.name, frames, quat[:, i])


def _body_copy(context, src, rig, rest):
    body = next((c for c in src.children if c.type == 'MESH'), None)
    if body is None:
        return None
    copy = bpy.data.objects.new(f"{EXPORT_NAME} Body", body.data)   # vertex groups live on the mesh
    context.scene.collection.objects.link(copy)
    copy.parent = rig
    copy.matrix_parent_inverse = Matrix.Identity(4)
    copy.matrix_basis = _mat(rest)          # the body's mesh is in the source's armature space
    mod = copy.modifiers.new("Armature", 'ARMATURE')
    mod.object = rig
    return copy


@contextmanager
def export_rig(context, src, forward: str, up: str):
    """Temporary rig of ``src`` in the file's axes over the scene's frame range; removed after.

    Yields ``(rig, body or None, stretch)``; the rig's object matrix maps the file's axes
    into the world, so exporters that apply object transforms (FBX) see the motion where it
    is; ``stretch`` is the largest bone scale change (0 for a result of the 3D stage).
    """
    scene, view_layer = context.scene, context.view_layer
    to_world = exportmath.axis_matrix(forward, up)
    to_file = to_world.T
    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=np.float64)
    state = (scene.frame_current, view_layer.objects.active, [o for o in view_layer.objects if o.select_get()])
    if state[1] is not None and state[1].mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    made = []
    try:
        world, bases = evaluated_bases(context, src, frames)
        stretch = max(float(np.abs(np.linalg.norm(b[:, :3, :3], axis=1) - 1.0).max()) for b in bases.values())
        rig, rest = _build_rig(context, src, to_file)
        made.append(rig)
        m = np.eye(4)
        m[:3, :3] = to_world
        rig.matrix_world = _mat(m)
        _key_rig(rig, src, world, bases, to_file, rest, frames)
        body = _body_copy(context, src, rig, rest)
        if body is not None:
            made.append(body)
        scene.frame_set(int(frames[0]))
        for o in view_layer.objects:
            o.select_set(False)
        for o in made:
            o.select_set(True)
        view_layer.objects.active = rig
        yield rig, body, stretch
    finally:
        for o in reversed(made):
            data = o.data
            anim = o.animation_data
            action = anim.action if anim is not None else None
            bpy.data.objects.remove(o)
            if action is not None and action.users == 0:
                bpy.data.actions.remove(action)
            if isinstance(data, bpy.types.Armature) and data.users == 0:
                bpy.data.armatures.remove(data)
        for o in view_layer.objects:
            o.select_set(o in state[2])
        view_layer.objects.active = state[1]
        scene.frame_set(state[0])


def export_bvh(context, filepath, name: str = armature.ARMATURE_NAME, *, axis_forward: str = "-Z",
               axis_up: str = "Y", warn=None) -> Path:
    """The armature's evaluated motion over the scene's frame range as BVH (io_anim_bvh).

    ``axis_forward``/``axis_up`` are the file's axes, as Blender's BVH importer names them
    (Y up, -Z forward by default, what other programs expect).  ``warn(message)`` hears of
    stretched bones, which BVH's fixed offsets cannot carry.
    """
    import addon_utils
    addon_utils.enable("io_anim_bvh", default_set=False)
    src = _armature(name)
    scene = context.scene
    with export_rig(context, src, axis_forward, axis_up) as (_rig, _body, stretch):
        bpy.ops.export_anim.bvh(filepath=str(filepath), frame_start=scene.frame_start, frame_end=scene.frame_end,
                                rotate_mode='NATIVE', root_transform_only=True)
    if stretch > 1e-4 and warn is not None:
        warn(f"bones are stretched by up to {100 * stretch:.1f}% (a result with varying limb "
                            "lengths): BVH offsets are fixed, so the file keeps the rest lengths")
    return Path(filepath)


def export_fbx(context, filepath, name: str = armature.ARMATURE_NAME, *, axis_forward: str = "-Z",
               axis_up: str = "Y", warn=None) -> Path:
    """The armature and its body with the evaluated motion as one FBX take (io_scene_fbx),
    leaf bones kept so importers know where the head, wrists and ankles end."""
    import addon_utils
    addon_utils.enable("io_scene_fbx", default_set=False)
    src = _armature(name)
    with export_rig(context, src, axis_forward, axis_up):
        bpy.ops.export_scene.fbx(filepath=str(filepath), use_selection=True, object_types={'ARMATURE', 'MESH'},
                                 axis_forward=axis_forward, axis_up=axis_up, bake_anim=True,
                                 bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                 bake_anim_simplify_factor=0.0, add_leaf_bones=True,
                                 use_armature_deform_only=False)
    return Path(filepath)
