"""Bake a result onto the user's own humanoid rig (Rigify, Mixamo, ...) as quaternion keys.

The maths is :mod:`engine.retarget`; this module reads the rig's rest pose, poses its driver
bones level by level (Blender evaluates the rig between levels, so constraints between the
controls, such as Rigify's, are honoured) and writes one action of quaternion keys
(w, x, y, z) on the drivers and location keys on the root driver.  Nothing is changed before
the map and the result have been checked; a failure or Esc puts the rig back as it was.
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix
from scipy.spatial.transform import Rotation

from ..engine import EngineError
from ..engine import retarget as rt
from ..engine.skeleton import JOINT_NAMES, LINK_OF_CHILD, LINKS, PARENT, ROOT, J
from ..runner import posemath
from . import anim_compat, armature

ACTION_SUFFIX = "Keypose Retarget"


def rig_bones(rig) -> tuple:
    """``(names, parents)`` of an armature object's bones."""
    bones = rig.data.bones
    return [b.name for b in bones], {b.name: (b.parent.name if b.parent else None) for b in bones}


def bone_map_for(rig, bmap: rt.BoneMap | None = None) -> rt.BoneMap:
    """The completed map for ``rig``: ``bmap`` (bone names matched loosely) or the detected preset.

    Raises
    ------
    EngineError
        Not an armature, no preset fits, or the map names bones the rig lacks.
    """
    if rig is None or rig.type != 'ARMATURE':
        raise EngineError(f"{getattr(rig, 'name', 'nothing')!s} is not an armature: pick the rig to retarget onto")
    if rig.mode == 'EDIT':
        raise EngineError(f"armature {rig.name!r} is in Edit Mode: leave it first (its rest pose is being edited)")
    names, parents = rig_bones(rig)
    if bmap is None:
        try:
            _key, bmap = rt.detect(names)
        except EngineError as exc:
            raise EngineError(f"armature {rig.name!r}: {exc}") from None
    else:
        bmap, _missing = rt.resolve(bmap, names)
    try:
        return rt.complete(bmap, names, parents)
    except EngineError as exc:
        raise EngineError(f"armature {rig.name!r}: {exc}") from None


def rest_pose(rig, bmap: rt.BoneMap) -> dict:
    """The rig's rest pose as arrays: joints (J, 3), floor height, bone rest matrices (armature space)."""
    bones = rig.data.bones
    mats = {b.name: np.array(b.matrix_local) for b in bones}
    lengths = {b.name: float(b.length) for b in bones}
    anchors = [bmap.joints[n] for n in JOINT_NAMES]
    joints = rt.anchor_points(np.stack([mats[b] for b, _ in anchors]), np.array([lengths[b] for b, _ in anchors]),
                              np.array([rt.ANCHOR_FRACTION[a] for _, a in anchors]))
    up, _ = rt.rig_frame(joints)
    ends = np.array([np.array(b.head_local) for b in bones] + [np.array(b.tail_local) for b in bones])
    return {"joints": joints, "floor": float(np.min(ends @ up)), "matrices": mats, "lengths": lengths, "up": up}


def source_rest_quats() -> np.ndarray:
    """(L, 4) rest rotations of the Keypose skeleton in ``link_quats``' convention."""
    base = np.column_stack([np.cross(posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS),
                            posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS])
    return Rotation.from_matrix(posemath.rest_orientations() @ base.T).as_quat(scalar_first=True)


def plan(result: dict, rest: dict) -> dict:
    """Everything per frame that needs no Blender: wanted joints, link directions and rotations."""
    x3 = np.asarray(result["joints_3d"], float)
    if len(x3) == 0:
        raise EngineError("result has no frames to retarget")
    place = rt.placement(x3, rest["joints"], rest["floor"])
    wanted = place.apply(x3)
    dirs = wanted[:, LINKS[:, 1]] - wanted[:, LINKS[:, 0]]
    dirs /= np.maximum(np.linalg.norm(dirs, axis=2, keepdims=True), 1e-12)
    offsets = rt.rest_offsets(rest["joints"], posemath.REST_POSE_DIRECTIONS, place.rotation)
    G = rt.link_rotations(armature.result_link_quats(result), source_rest_quats(), place.rotation, offsets)
    return {"placement": place, "wanted": wanted, "dirs": dirs, "G": G}


class _Snapshot:
    """What the bake changes on the rig, to put back on failure or cancel."""

    def __init__(self, rig, bones, settings):
        self.rig = rig
        pbs = rig.pose.bones
        self.pose = {b: (pbs[b].rotation_mode, tuple(pbs[b].rotation_quaternion), tuple(pbs[b].rotation_euler),
                         tuple(pbs[b].rotation_axis_angle), tuple(pbs[b].location), tuple(pbs[b].scale))
                     for b in bones}
        self.props = {(b, p): pbs[b].get(p) for b, p, _ in settings}
        ad = rig.animation_data
        self.action = ad.action if ad is not None else None
        self.slot = getattr(ad, "action_slot", None) if ad is not None else None
        self.use_nla = ad.use_nla if ad is not None else None
        self.had_anim = ad is not None

    def restore(self) -> None:
        pbs = self.rig.pose.bones
        for b, (mode, q, e, aa, loc, sc) in self.pose.items():
            pb = pbs[b]
            pb.rotation_mode = mode
            pb.rotation_quaternion, pb.rotation_euler, pb.rotation_axis_angle = q, e, aa
            pb.location, pb.scale = loc, sc
        for (b, p), v in self.props.items():
            if v is None:
                if p in pbs[b]:
                    del pbs[b][p]
            else:
                pbs[b][p] = v
        self.restore_animation()

    def restore_animation(self) -> None:
        if not self.had_anim:
            if self.rig.animation_data is not None:
                self.rig.animation_data_clear()
            return
        ad = self.rig.animation_data
        ad.action = self.action
        if self.slot is not None:
            ad.action_slot = self.slot
        ad.use_nla = self.use_nla


def _pose_level(rig, level, t, plan_, rest, X, heads) -> None:
    """Set the pose matrices of one level's bones for frame ``t``; fills X (bone -> rotation
    from rest, armature space) and heads (bone -> head position)."""
    pbs = rig.pose.bones
    mats, lengths = rest["matrices"], rest["lengths"]
    rj, wanted, G = rest["joints"], plan_["wanted"][t], plan_["G"][t]
    bmap = rest["map"]

    def anchor_now(j):
        bone, anchor = bmap.joints[JOINT_NAMES[j]]
        return rt.anchor_points(np.array(pbs[bone].matrix), lengths[bone], rt.ANCHOR_FRACTION[anchor])
    for bone, kind, joints in level:
        rest_m = mats[bone]
        lens = np.array([np.linalg.norm(rj[c] - rj[PARENT[c]]) for c in joints])
        links = [LINK_OF_CHILD[c] for c in joints]
        if kind == "root":
            pivot = rj[ROOT]
            target = pivot + lens[:, None] * plan_["dirs"][t, links]
            guess = G[links[0]] if len(links) == 1 else None
            rot = rt.aim(pivot, rj[joints], target, guess) if links else np.eye(3)
            head = wanted[ROOT] + rot @ (rest_m[:3, 3] - pivot)
        elif kind == "driver":
            head = np.array(pbs[bone].matrix)[:3, 3]
            points = head + (rj[joints] - rest_m[:3, 3])
            target = np.stack([anchor_now(PARENT[c]) for c in joints]) + lens[:, None] * plan_["dirs"][t, links]
            rot = rt.aim(head, points, target, G[links[0]] if len(links) == 1 else None)
        else:  # follower: rigid with the driver of its joint's incoming link (posed just before)
            driver = bmap.drivers[JOINT_NAMES[joints[0]]]
            rot = X[driver]
            head = heads[driver] + rot @ (rest_m[:3, 3] - mats[driver][:3, 3])
        heads[bone] = head
        X[bone] = rot
        m = np.eye(4)
        m[:3, :3] = rot @ rest_m[:3, :3]
        m[:3, 3] = head
        pbs[bone].matrix = Matrix(m.tolist())


def _feet_on_ground(rig, t, plan_, rest, X, heads) -> None:
    """Move the root along the rig's up so its lower ankle is as high as the placed result's.

    The rig's proportions are not the subject's (nor is where it puts its pelvis), so the
    legs posed from the result's directions end a little higher or lower than its feet.
    """
    bmap, mats, up = rest["map"], rest["matrices"], rest["up"]
    ankles = [JOINT_NAMES.index(n) for n in ("l_ankle", "r_ankle")]
    now = []
    for c in ankles:
        d = bmap.drivers[JOINT_NAMES[c]]
        now.append(heads[d] + X[d] @ (rest["joints"][c] - mats[d][:3, 3]))
    dz = float(np.min(plan_["wanted"][t, ankles] @ up) - np.min(np.array(now) @ up))
    pb = rig.pose.bones[bmap.drivers["pelvis"]]
    m = np.array(pb.matrix)
    m[:3, 3] += dz * up
    pb.matrix = Matrix(m.tolist())


def bake(context, rig, result: dict, bmap: rt.BoneMap | None = None, *, frame_start: int = 1, report=print):
    """Generator: retarget ``result`` onto ``rig``; yields ``(done, total, label)`` every few frames.

    Its return value (``StopIteration.value``) is a dict: ``action``, ``bones`` keyed,
    ``placement`` (:class:`engine.retarget.Placement`), ``frames`` (first, last).
    Checks everything before changing anything; on any failure (or ``close()``, i.e. Esc)
    the rig is put back as it was.
    """
    bmap = bone_map_for(rig, bmap)
    rest = rest_pose(rig, bmap)
    rest["map"] = bmap
    plan_ = plan(result, rest)
    return _bake_frames(context, rig, bmap, rest, plan_, frame_start, report)


def _bake_frames(context, rig, bmap, rest, plan_, frame_start, report):
    order = rt.levels(bmap)
    keyed = [b for level in order for b, _kind, _ in level]
    root = bmap.drivers["pelvis"]
    snap = _Snapshot(rig, keyed, bmap.settings)
    n = len(plan_["wanted"])
    quats = np.zeros((n, len(keyed), 4))
    locs = np.zeros((n, 3))
    view_layer = context.view_layer
    try:
        ad = rig.animation_data
        if ad is not None:                       # the rig's own animation must not fight the bake
            ad.action = None
            ad.use_nla = False
        pbs = rig.pose.bones
        for b, p, v in bmap.settings:
            pbs[b][p] = v
        for b in keyed:
            pbs[b].rotation_mode = 'QUATERNION'
            pbs[b].rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        for t in range(n):
            X, heads = {}, {}
            for i, level in enumerate(order):
                if i:
                    view_layer.update()
                _pose_level(rig, level, t, plan_, rest, X, heads)
            _feet_on_ground(rig, t, plan_, rest, X, heads)
            quats[t] = [tuple(pbs[b].rotation_quaternion) for b in keyed]
            locs[t] = tuple(pbs[root].location)
            if t % 10 == 9:
                yield t + 1, n, "Retarget"
        action = _write_action(rig, keyed, root, quats, locs, frame_start)
    except BaseException:
        snap.restore()
        view_layer.update()
        raise
    for b in keyed:                              # the action drives them now
        pb = pbs[b]
        pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), snap.pose[b][4]
    if snap.action is not None:
        snap.action.use_fake_user = True         # the rig's previous motion stays in the file
    context.scene.frame_set(context.scene.frame_current)
    place = plan_["placement"]
    report({'INFO'}, f"retargeted {n} frames onto {rig.name} ({bmap.name or 'custom map'}): {len(keyed)} bones, "
                     f"scale {place.scale:.3f}, ground tilt {place.ground_tilt_deg:.1f} deg")
    return {"action": action, "bones": keyed, "placement": place,
            "frames": (frame_start, frame_start + n - 1)}


def _write_action(rig, keyed, root, quats, locs, frame_start):
    action = anim_compat.new_action(f"{rig.name} {ACTION_SUFFIX}")
    anim_compat.assign(rig, action)
    curves = anim_compat.fcurves_for(action, rig)
    frames = frame_start + np.arange(len(quats), dtype=np.float64)
    quats = posemath.hemisphere_continuous(quats)
    for k, bone in enumerate(keyed):
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].rotation_quaternion'
        for i in range(4):
            anim_compat.key_curve(curves, path, i, bone, frames, quats[:, k, i])
    path = f'pose.bones["{bpy.utils.escape_identifier(root)}"].location'
    for i in range(3):
        anim_compat.key_curve(curves, path, i, root, frames, locs[:, i])
    return action


def retarget(context, rig, result: dict, bmap: rt.BoneMap | None = None, *, frame_start: int = 1, report=print):
    """Blocking :func:`bake`, for scripts and the batch; returns its dict."""
    gen = bake(context, rig, result, bmap, frame_start=frame_start, report=report)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value


def joint_positions(rig, bmap: rt.BoneMap) -> np.ndarray:
    """(J, 3) world positions of the mapped joints as the rig is posed now."""
    mw = np.array(rig.matrix_world)
    pbs = rig.pose.bones
    pts = np.zeros((J, 3))
    for j, name in enumerate(JOINT_NAMES):
        bone, anchor = bmap.joints[name]
        pts[j] = rt.anchor_points(np.array(pbs[bone].matrix), rig.data.bones[bone].length, rt.ANCHOR_FRACTION[anchor])
    return pts @ mw[:3, :3].T + mw[:3, 3]
