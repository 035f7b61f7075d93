"""The "Keypose Skeleton" armature: build it from limb lengths, key it from a result.

Plain functions (context or objects in, objects out) so the panel's operators and the
batch/demo scripts call the same code.  The armature's object space is the engine's
camera frame (see :mod:`.posemath`); its object matrix is the fixed transform into the
Blender world.
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..engine import EngineError
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, L
from ..runner import keyplan, posemath
from ..runner.keyplan import (  # noqa: F401  (the names the add-on and its tests use)
    CONFIDENCE_PROP, DENSE_ACTION, LOW_CONFIDENCE, REFINE_ACTION, ROOT_BONE, SPARSE_ACTION, result_link_quats)

ARMATURE_NAME = "Keypose Skeleton"
BODY_NAME = "Keypose Body"


def _matrix(m: np.ndarray) -> Matrix:
    return Matrix([list(map(float, row)) for row in np.asarray(m)])


def fixed_transform(matrix=None, scale: float = 1.0) -> np.ndarray:
    """(4, 4) camera frame -> Blender world: the given matrix, or :data:`posemath.CAM_TO_BLENDER`."""
    if matrix is not None:
        return np.asarray(matrix, float)
    out = np.eye(4)
    out[:3, :3] = posemath.CAM_TO_BLENDER * scale
    return out


def _link_object(context, obj) -> None:
    coll = context.scene.collection
    if obj.name not in coll.objects:
        coll.objects.link(obj)


def build_armature(context, lengths: np.ndarray, *, name: str = ARMATURE_NAME, matrix=None,
                   parent=None, body: bool = True):
    """Create or rebuild the armature for these limb lengths; returns the object.

    Parameters
    ----------
    context : bpy.types.Context
    lengths : ndarray of shape (L,)
        Bone lengths in the result's units.
    matrix : ndarray of shape (4, 4), optional
        Fixed transform camera frame -> world (default :func:`fixed_transform`); with
        ``parent``, camera frame -> parent space.
    parent : bpy.types.Object, optional
        Object the armature follows, e.g. the (moving) main camera.
    body : bool
        Also build the simple body mesh bound to the armature.
    """
    lengths = np.asarray(lengths, float)
    if lengths.shape != (L,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
        raise EngineError(f"limb lengths must be {L} positive numbers, got {lengths}")
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.type != 'ARMATURE':
        raise EngineError(f"an object called {name!r} exists and is not an armature; rename it first")
    old_data = obj.data if obj is not None else None
    arm = bpy.data.armatures.new(name)
    arm.display_type = 'STICK'
    if obj is None:
        obj = bpy.data.objects.new(name, arm)
    else:
        obj.data = arm
    if old_data is not None and old_data.users == 0:
        bpy.data.armatures.remove(old_data)
        arm.name = name            # not "name.001": the old data had the name until now
    _link_object(context, obj)
    obj.parent = parent
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.matrix_basis = _matrix(fixed_transform(matrix))
    obj.show_in_front = True

    rest = posemath.rest_joints(lengths)
    frames = posemath.rest_orientations()
    parents = posemath.bone_parent_links()
    view_layer = context.view_layer
    prev_active = view_layer.objects.active
    prev_mode = prev_active.mode if prev_active is not None else 'OBJECT'
    if prev_active is not None and prev_mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        eb = arm.edit_bones
        root = eb.new(ROOT_BONE)
        root.head = (0.0, 0.0, 0.0)
        root.tail = Vector(posemath.REST_DIRECTION.tolist()) * float(0.25 * lengths[0])
        root.align_roll(Vector(posemath.BONE_ROLL_AXIS.tolist()))
        for k, (p, c) in enumerate(LINKS):
            b = eb.new(LINK_NAMES[k])
            b.head = Vector(rest[p].tolist())
            b.tail = Vector(rest[c].tolist())
            b.align_roll(Vector(frames[k][:, 2].tolist()))
            b.parent = eb[LINK_NAMES[parents[k]]] if parents[k] >= 0 else root
            b.use_connect = bool(parents[k] >= 0)
            # A bone stretched to follow a result's varying length must not stretch its
            # children; their heads still follow its (stretched) tail.
            b.inherit_scale = 'NONE'
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    for pb in obj.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    if prev_active is not None and prev_active != obj:
        view_layer.objects.active = prev_active
    if body:
        build_body(context, obj, lengths)
    return obj


def _prism(head: np.ndarray, tail: np.ndarray, radius: float, roll_axis: np.ndarray):
    """Vertices (8, 3) and faces of a square prism around the segment head -> tail."""
    axis = tail - head
    u = np.cross(axis, roll_axis)
    if np.linalg.norm(u) < 1e-9:
        u = np.cross(axis, [1.0, 0.0, 0.0])
    u = u / np.linalg.norm(u) * radius
    v = np.cross(axis / np.linalg.norm(axis), u)
    ring = np.array([u + v, u - v, -u - v, -u + v])
    verts = np.vstack([head + ring, tail + ring])
    faces = [(0, 1, 2, 3), (7, 6, 5, 4)] + [(i, (i + 1) % 4, 4 + (i + 1) % 4, 4 + i) for i in range(4)]
    return verts, faces


def build_body(context, armature, lengths: np.ndarray, name: str = BODY_NAME):
    """A simple body (one prism per bone, a cube for the head) skinned rigidly to the bones."""
    lengths = np.asarray(lengths, float)
    rest = posemath.rest_joints(lengths)
    frames = posemath.rest_orientations()
    scale = float(np.sum(lengths[[0, 1]]))                      # spine + neck: torso scale
    verts, faces, groups = [], [], []
    for k, (p, c) in enumerate(LINKS):
        name_k = LINK_NAMES[k]
        girdle = "pelvis" in name_k.split("-")[0] and "hip" in name_k or ("neck-" in name_k and "shoulder" in name_k)
        radius = 0.12 * scale if name_k == "pelvis-neck" else (0.05 * scale if girdle else 0.16 * lengths[k])
        if name_k == "neck-head":
            radius = 0.35 * lengths[k]
        v, f = _prism(rest[p], rest[c], radius, frames[k][:, 2])
        base = sum(len(x) for x in verts)
        verts.append(v)
        faces += [tuple(base + i for i in face) for face in f]
        groups.append((name_k, list(range(base, base + len(v)))))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.vstack(verts).tolist(), [], faces)
    mesh.update()
    body = bpy.data.objects.get(name)
    if body is None:
        body = bpy.data.objects.new(name, mesh)
    else:
        old = body.data
        body.data = mesh
        if old is not None and old.users == 0:
            bpy.data.meshes.remove(old)
            mesh.name = name
        body.vertex_groups.clear()
        body.modifiers.clear()
    _link_object(context, body)
    for group, idx in groups:
        body.vertex_groups.new(name=group).add(idx, 1.0, 'REPLACE')
    body.parent = armature
    body.matrix_parent_inverse = Matrix.Identity(4)
    body.matrix_basis = Matrix.Identity(4)
    mod = body.modifiers.new("Keypose Armature", 'ARMATURE')
    mod.object = armature
    mat = bpy.data.materials.get("Keypose Body") or bpy.data.materials.new("Keypose Body")
    mat.diffuse_color = (0.85, 0.55, 0.25, 1.0)
    if not body.data.materials:
        body.data.materials.append(mat)
    return body


def joint_world_positions(armature) -> np.ndarray:
    """(J, 3) world positions of the joints as the armature is posed now (bone heads/tails)."""
    mw = np.array(armature.matrix_world)
    out = np.zeros((len(JOINT_NAMES), 3))
    from ..engine.skeleton import ROOT
    out[ROOT] = np.array(armature.pose.bones[ROOT_BONE].head)
    for k, (p, c) in enumerate(LINKS):
        out[c] = np.array(armature.pose.bones[LINK_NAMES[k]].tail)
    return out @ mw[:3, :3].T + mw[:3, 3]


def pose_now(armature, result: dict, row: int = 0) -> None:
    """Pose (without keys) the armature as row ``row`` of a result, e.g. a key-pose preview."""
    local_q = posemath.local_bone_quats(result_link_quats(result)[row:row + 1])[0]
    root = keyplan.root_locations(np.asarray(result["joints_3d"], float)[row:row + 1])[0]
    for k, bone in enumerate(LINK_NAMES):
        pb = armature.pose.bones[bone]
        pb.rotation_mode = 'QUATERNION'
        pb.rotation_quaternion = [float(v) for v in local_q[k]]
    armature.pose.bones[ROOT_BONE].location = [float(v) for v in root]
