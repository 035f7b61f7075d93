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
from ..engine.results import STATUS_NAMES
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, L
from ..engine import slerp_keys
from ..runner import posemath
from . import anim_compat

ARMATURE_NAME = "Keypose Skeleton"
BODY_NAME = "Keypose Body"
ROOT_BONE = "pelvis"
DENSE_ACTION = "Keypose Motion"
SPARSE_ACTION = "Keypose Key Poses"
REFINE_ACTION = "Keypose Refinement"
CONFIDENCE_PROP = "keypose_confidence"
LOW_CONFIDENCE = 0.5
"""Joints below this transfer confidence count as low (confidence is in [0, 1])."""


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


def result_link_quats(result: dict) -> np.ndarray:
    """(N, L, 4) link rotations of a result: its ``link_quats`` or ones computed from joints."""
    if "link_quats" in result:
        return np.asarray(result["link_quats"], float)
    # Joints fix each link's direction, not its twist; the engine's own choice (twist
    # transported along time, as reconstruct() uses) keeps the keys continuous.
    from ..engine.interpolate import link_quaternions
    return link_quaternions(result["joints_3d"])


def _key_pose(curves, frames, local_q, root_loc, stretch=None, interpolation="LINEAR", rotations=None) -> None:
    """Key every bone; ``rotations`` (per bone ``(frames, (n, 4) quats)``) overrides the shared frames."""
    for k, bone in enumerate(LINK_NAMES):
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].rotation_quaternion'
        at, q = rotations[k] if rotations is not None else (frames, local_q[:, k])
        for i in range(4):
            anim_compat.key_curve(curves, path, i, bone, at, q[:, i], interpolation)
        if stretch is not None and k in stretch:
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].scale'
            anim_compat.key_curve(curves, path, 1, bone, frames, stretch[k], interpolation)
    path = f'pose.bones["{ROOT_BONE}"].location'
    for i in range(3):
        anim_compat.key_curve(curves, path, i, ROOT_BONE, frames, root_loc[:, i], interpolation)


def _root_locations(joints_3d: np.ndarray) -> np.ndarray:
    """(N, 3) root bone ``location`` putting the pelvis bone's head on the result's pelvis.

    A pose bone's location is in its rest frame; the root rests at the origin along
    ``REST_DIRECTION`` with its z toward the camera (see :func:`build_armature`).
    """
    from ..engine.skeleton import ROOT
    r0 = np.column_stack([np.cross(posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS),
                          posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS])
    return np.asarray(joints_3d, float)[:, ROOT] @ r0     # rows of r0.T @ p


def key_armature(context, armature, result: dict, *, frame_start: int = 1, mode: str = "DENSE",
                 report=print) -> dict:
    """Key the armature so its pose at every frame is the result's.

    Parameters
    ----------
    context : bpy.types.Context
    armature : bpy.types.Object
        Built by :func:`build_armature` with the result's lengths.
    result : dict
        Arrays of ``result.npz`` (:mod:`engine.results`).
    frame_start : int
        Scene frame of result row 0.
    mode : {'DENSE', 'SPARSE'}
        ``DENSE``: one action with a key on every frame (the engine's slerped rotations).
        ``SPARSE``: an NLA track of keys on the control points (editable key poses, plus
        the fewest rotation keys between them that make Blender's interpolation slerp
        within 0.1 degrees, :mod:`.slerp_keys`) under a ``COMBINE`` track holding the
        per-frame refinement, so the two together give the same pose as the dense keys.
        Confidence curves go in the key-pose action.  The other mode's actions are removed.

    Returns
    -------
    dict
        ``frames`` (first, last), ``keys`` written, ``low_confidence`` joint names.
    """
    x3 = np.asarray(result["joints_3d"], float)
    n = x3.shape[0]
    if n == 0:
        raise EngineError("result has no frames to key")
    local_q = posemath.local_bone_quats(result_link_quats(result))
    root_loc = _root_locations(x3)
    stretch = _stretch(armature, x3)
    frames = frame_start + np.arange(n, dtype=np.float64)
    if mode not in ("DENSE", "SPARSE"):
        raise EngineError(f"unknown keying mode {mode!r}; use 'DENSE' or 'SPARSE'")
    ad = armature.animation_data or armature.animation_data_create()
    for track in list(ad.nla_tracks):
        if track.name.startswith("Keypose"):
            ad.nla_tracks.remove(track)
    # The other mode's actions would be left with no user: remove them.
    for name in (SPARSE_ACTION, REFINE_ACTION) if mode == "DENSE" else (DENSE_ACTION,):
        if bpy.data.actions.get(name) is not None:
            bpy.data.actions.remove(bpy.data.actions[name])
    keys = 0
    if mode == "DENSE":
        action = anim_compat.new_action(DENSE_ACTION)
        anim_compat.assign(armature, action)
        _key_pose(anim_compat.fcurves_for(action, armature), frames, local_q, root_loc, stretch)
        keys = n * (4 * L + 3 + len(stretch))
    else:
        control = _control_rows(result, n)
        base_q = posemath.hemisphere_continuous(local_q[control])
        # Extra keys so the key poses alone interpolate as slerp (Blender's channels nlerp).
        rotations = [slerp_keys.slerp_keys(frames[control], base_q[:, k]) for k in range(L)]
        action = sparse = anim_compat.new_action(SPARSE_ACTION)
        _key_pose(anim_compat.fcurves_for(sparse, armature), frames[control], base_q, root_loc[control],
                  {k: v[control] for k, v in stretch.items()}, rotations=rotations)
        # What Blender evaluates from LINEAR per-component keys: lerp, then normalise.
        lerp_q = np.stack([slerp_keys.channel_interp(t, q, frames) for t, q in rotations], axis=1)
        lerp_loc = np.stack([np.interp(frames, frames[control], root_loc[control, i]) for i in range(3)], 1)
        delta = _quat_mul(_quat_conj(lerp_q), local_q)
        refine = anim_compat.new_action(REFINE_ACTION)
        # COMBINE multiplies scales: the layer holds the ratio to the interpolated base.
        lerp_stretch = {k: np.interp(frames, frames[control], v[control]) for k, v in stretch.items()}
        _key_pose(anim_compat.fcurves_for(refine, armature), frames,
                  posemath.hemisphere_continuous(delta), root_loc - lerp_loc,
                  {k: stretch[k] / lerp_stretch[k] for k in stretch})
        anim_compat.assign(armature, None)
        for act, blend in ((sparse, 'REPLACE'), (refine, 'COMBINE')):
            track = ad.nla_tracks.new()
            track.name = act.name
            strip = track.strips.new(act.name, int(frames[0]), act)
            anim_compat.strip_action(strip, act, armature)
            strip.blend_type = blend
            strip.extrapolation = 'HOLD' if blend == 'REPLACE' else 'NOTHING'
        keys = sum(4 * len(t) for t, _ in rotations) + (len(control) + n) * (3 + len(stretch)) + n * 4 * L
    low = mark_confidence(armature, result, frames, action)
    scene = context.scene
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    report({'INFO'}, f"keyed {armature.name}: {n} frames, {keys} keys ({mode.lower()})")
    return {"frames": (int(frames[0]), int(frames[-1])), "keys": keys, "low_confidence": low}


def _stretch(armature, joints_3d: np.ndarray) -> dict:
    """``{link: (N,) y scale}`` for bones whose length in the result differs from the rest.

    Results of the 3D stage have fixed limb lengths and need none; other sources (e.g. a
    scene's truth mapped from a finer skeleton) are reproduced exactly by stretching.
    """
    d = np.linalg.norm(joints_3d[:, LINKS[:, 1]] - joints_3d[:, LINKS[:, 0]], axis=2)
    rest = np.array([armature.data.bones[name].length for name in LINK_NAMES])
    ratio = d / rest
    return {k: ratio[:, k] for k in range(L) if np.max(np.abs(ratio[:, k] - 1.0)) > 1e-6}


def _control_rows(result: dict, n: int) -> np.ndarray:
    """Rows keyed in the sparse variant: control points (3D key poses) plus both ends."""
    if "status" in result:
        rows = np.flatnonzero(np.asarray(result["status"]) == STATUS_NAMES.index("control_point"))
    else:
        rows = np.asarray(result["annotated_frames"], dtype=np.intp)
    rows = rows[(rows >= 0) & (rows < n)]
    return np.unique(np.concatenate([[0, n - 1], rows]))


def _quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) wxyz arrays."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def mark_confidence(armature, result: dict, frames: np.ndarray, action=None) -> list:
    """Show transfer confidence on the bones; return the joints that are often low.

    Each bone gets a keyed custom property ``keypose_confidence`` in ``action`` (default
    the active one; the key-pose track's in key-poses mode) (its end joint's confidence per frame, visible in the sidebar and the Graph Editor), and bones whose
    end joint is below :data:`LOW_CONFIDENCE` on more than a tenth of the frames are
    coloured red (green otherwise).
    """
    if "confidence" not in result:
        return []
    conf = np.asarray(result["confidence"], float)
    low = []
    ad = armature.animation_data
    if action is None and ad is not None:
        action = ad.action
    curves = anim_compat.fcurves_for(action, armature) if action is not None else None
    for k, (_, c) in enumerate(LINKS):
        bone = LINK_NAMES[k]
        pb = armature.pose.bones[bone]
        pb[CONFIDENCE_PROP] = float(np.mean(conf[:, c]))
        is_low = np.mean(conf[:, c] < LOW_CONFIDENCE) > 0.1
        if is_low:
            low.append(JOINT_NAMES[c])
        if hasattr(pb, "color"):  # bone colours exist from Blender 4.0 on
            pb.color.palette = 'THEME01' if is_low else 'THEME03'
        if curves is not None:
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]["{CONFIDENCE_PROP}"]'
            anim_compat.key_curve(curves, path, 0, bone, frames, conf[:, c], "CONSTANT")
    return low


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
    root = _root_locations(np.asarray(result["joints_3d"], float)[row:row + 1])[0]
    for k, bone in enumerate(LINK_NAMES):
        pb = armature.pose.bones[bone]
        pb.rotation_mode = 'QUATERNION'
        pb.rotation_quaternion = [float(v) for v in local_q[k]]
    armature.pose.bones[ROOT_BONE].location = [float(v) for v in root]
