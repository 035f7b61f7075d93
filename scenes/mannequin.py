"""The mannequin, racket and tennis court, built from primitive meshes with bpy.

Every body part is a rigid primitive (capsule, ellipsoid, sphere) parented to one bone of
the imported armature, shaped around the joint positions of the *build pose* (frame 1 of
the BVH, the prepended T-pose) and sized as fractions of the person's standing height
(estimated from the skeleton's own segment lengths, see :func:`stature`), so any clip gets
a mannequin of its own proportions.  Colours are flat and homogeneous, dressed like a tennis
player: skin arms and legs, dark hair, coloured shirt, dark shorts, white shoes.

Layout: build() makes the mannequin's meshes in one pass over the skeleton; split, it would hand a dozen bpy handles around.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import bmesh
import bpy
import numpy as np
from mathutils import Matrix, Vector

from keypose.engine import skeleton
from scenes import palette as P
from scenes.palette import COLOURS, srgb_to_linear


def stature(p: dict) -> float:
    """Standing height from segment lengths (the same in any pose, the spine nearly so): the median
    of the heights that the legs, the arms and the spine each imply through the
    anthropometric fractions of :func:`engine.skeleton.default_limb_lengths` (retargeted
    skeletons are often out of proportion, so no single segment is trusted)."""
    unit = skeleton.default_limb_lengths(1.0)
    estimates = []
    for chain in (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")):
        for s in "lr":
            names = [f"{s}_{c}" for c in chain]
            length = sum(np.linalg.norm(p[a] - p[b]) for a, b in zip(names, names[1:]))
            frac = sum(unit[skeleton.LINK_INDEX[f"{a}-{b}"]] for a, b in zip(names, names[1:]))
            estimates.append(length / frac)
    estimates.append(np.linalg.norm(p["neck"] - p["pelvis"]) / unit[skeleton.LINK_INDEX["pelvis-neck"]])
    return float(np.median(estimates))

def make_materials() -> dict:
    """One flat material per colour: viewport colour for Workbench, Principled for Cycles."""
    mats = {}
    for name, rgb in COLOURS.items():
        if name == "world":
            continue
        mat = bpy.data.materials.new(f"kp_{name}")
        lin = tuple(srgb_to_linear(rgb)) + (1.0,)
        mat.diffuse_color = lin
        mat.roughness = 0.9
        mat.specular_intensity = 0.0
        if mat.node_tree is None:
            mat.use_nodes = True
        bsdf = next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = lin
            bsdf.inputs["Roughness"].default_value = 0.9
        mats[name] = mat
    return mats


def _frame(z_dir, x_hint=None) -> Matrix:
    """Rotation (4x4) whose Z axis is ``z_dir`` (and X near ``x_hint`` if given)."""
    z = np.asarray(z_dir, float)
    z = z / np.linalg.norm(z)
    if x_hint is None:
        x_hint = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.asarray(x_hint, float) - np.dot(x_hint, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = Matrix(np.stack([x, y, z], axis=1).tolist()).to_4x4()
    return m


def _add_capsule(bm, a, b, r, r_b=None):
    a, b = np.asarray(a, float), np.asarray(b, float)
    r_b = r if r_b is None else r_b
    axis = b - a
    length = float(np.linalg.norm(axis))
    m = Matrix.Translation(Vector((a + b) / 2)) @ _frame(axis)
    bmesh.ops.create_cone(bm, cap_ends=True, segments=20, radius1=r, radius2=r_b,
                          depth=length, matrix=m)
    for p, rr in ((a, r), (b, r_b)):
        bmesh.ops.create_uvsphere(bm, u_segments=20, v_segments=10, radius=rr,
                                  matrix=Matrix.Translation(Vector(p)))


def _add_ellipsoid(bm, centre, axes, semi):
    """``axes`` (3, 3): columns are the ellipsoid's unit axes; ``semi`` (3,) its half-sizes."""
    m = Matrix(np.asarray(axes, float).tolist()).to_4x4()
    m = Matrix.Translation(Vector(centre)) @ m @ Matrix.Diagonal(Vector(tuple(semi) + (1.0,)))
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=1.0, matrix=m)


@dataclass
class Part:
    """A body part: its object, the bone it rides on, the joints it wraps."""
    obj: object
    bone: str
    joints: tuple = ()


@dataclass
class Mannequin:
    parts: list = field(default_factory=list)
    racket: list = field(default_factory=list)
    joint_spec: dict = field(default_factory=dict)
    """canonical joint -> list of (bone, (3,) local point); the joint is their mean."""
    shoe_spec: list = field(default_factory=list)
    """[(bone, local point)] of the left and right shoe centres."""
    joint_radius: np.ndarray = None
    """(J,) how deep under its own surface a joint may lie (for the visibility test)."""
    height: float = 1.7


def _new_object(name, bm, material, arm, bone, collection):
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    # Parent to the bone keeping the world placement: with an identity inverse the
    # object sits at the bone's parent matrix; invert exactly that.
    obj.parent = arm
    obj.parent_type = "BONE"
    obj.parent_bone = bone
    obj.matrix_parent_inverse = Matrix.Identity(4)
    bpy.context.view_layer.update()
    obj.matrix_parent_inverse = obj.matrix_world.inverted()
    return obj


def build(arm, table: dict, racket: bool, collection, mats: dict) -> Mannequin:
    """Dress the armature at the current frame (the build pose).

    Parameters
    ----------
    arm : bpy armature object (posed at the build frame, world matrix identity)
    table : dict
        Bone table from :mod:`scenes.bvh_map`.
    racket : bool
        Add a tennis racket in the right hand.
    collection : bpy collection to link the objects into.
    mats : dict
        From :func:`make_materials`.

    Returns
    -------
    Mannequin
    """
    bpy.context.view_layer.update()
    pbones = arm.pose.bones
    W = np.array(arm.matrix_world)

    def mat(bone):
        return W @ np.array(pbones[bone].matrix)

    def head_of(key):
        return mat(table[key])[:3, 3]

    p = {k: head_of(k) for k in table}
    p["pelvis"] = 0.5 * (p["l_hip"] + p["r_hip"])
    H = stature(p)
    man = Mannequin(height=H)

    # Body axes of the build pose (subject's own left, up the spine, forward).
    lateral = p["l_shoulder"] - p["r_shoulder"]
    lateral /= np.linalg.norm(lateral)
    up = p["neck"] - p["pelvis"]
    up -= np.dot(up, lateral) * lateral
    up /= np.linalg.norm(up)
    fwd = np.cross(lateral, up)

    def local_point(bone, world_pt):
        return (np.linalg.inv(mat(bone)) @ np.append(world_pt, 1.0))[:3]

    # The head: a sphere whose centre is the canonical "head" joint.  The skull's centre
    # sits near eye height (0.936 H), about 0.045 H above the top of the neck and a
    # little in front of it.
    neck_dir = p["head_bone"] - p["neck"]
    neck_dir /= np.linalg.norm(neck_dir)
    head_c = p["head_bone"] + 0.045 * H * neck_dir + 0.012 * H * fwd
    r_head = 0.056 * H

    spec = {j: [(table[j], np.zeros(3))] for j in skeleton.JOINT_NAMES
            if j not in ("head", "pelvis")}
    spec["pelvis"] = [(table["l_hip"], np.zeros(3)), (table["r_hip"], np.zeros(3))]
    spec["head"] = [(table["head_bone"], local_point(table["head_bone"], head_c))]
    man.joint_spec = spec

    def part(name, colour, bone_key, joints, add):
        bm = bmesh.new()
        add(bm)
        obj = _new_object(f"kp_{name}", bm, mats[colour], arm, table[bone_key], collection)
        man.parts.append(Part(obj, table[bone_key], tuple(joints)))
        return obj

    part("head", "skin", "head_bone", ["head"],
         lambda bm: bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=r_head,
                                              matrix=Matrix.Translation(Vector(head_c))))
    part("hair", "hair", "head_bone", ["head"],
         lambda bm: bmesh.ops.create_uvsphere(
             bm, u_segments=24, v_segments=12, radius=1.04 * r_head,
             matrix=Matrix.Translation(Vector(head_c + 0.014 * H * neck_dir - 0.014 * H * fwd))))
    part("neck", "skin", "neck_bone", ["neck", "head"],
         lambda bm: _add_capsule(bm, p["neck"], p["head_bone"], 0.030 * H))
    chest_lo, chest_hi = p["chest"], p["neck"]
    span = np.linalg.norm(chest_hi - chest_lo)
    shoulder_half = 0.5 * np.linalg.norm(p["l_shoulder"] - p["r_shoulder"])
    axes = np.stack([lateral, fwd, up], axis=1)
    part("chest", "shirt", "chest", ["neck", "l_shoulder", "r_shoulder"],
         lambda bm: _add_ellipsoid(bm, chest_lo + 0.5 * (chest_hi - chest_lo) - 0.01 * H * up,
                                   axes, (shoulder_half + 0.01 * H, 0.068 * H, 0.62 * span)))
    ab_span = np.linalg.norm(p["chest"] - p["pelvis"])
    part("abdomen", "shirt", "abdomen", ["pelvis", "l_hip", "r_hip"],
         lambda bm: _add_ellipsoid(bm, 0.45 * p["pelvis"] + 0.55 * p["chest"], axes,
                                   (0.088 * H, 0.062 * H, 0.62 * ab_span)))
    hip_half = 0.5 * np.linalg.norm(p["l_hip"] - p["r_hip"])
    part("hips", "shorts", "hip_bone", ["pelvis", "l_hip", "r_hip"],
         lambda bm: _add_ellipsoid(bm, p["pelvis"] - 0.008 * H * up, axes,
                                   (hip_half + 0.045 * H, 0.066 * H, 0.075 * H)))
    for s in "lr":
        sh, el, wr = p[f"{s}_shoulder"], p[f"{s}_elbow"], p[f"{s}_wrist"]
        hp, kn, an, toe = p[f"{s}_hip"], p[f"{s}_knee"], p[f"{s}_ankle"], p[f"{s}_toe"]
        part(f"{s}_sleeve", "shirt", f"{s}_shoulder", [f"{s}_shoulder"],
             lambda bm: _add_capsule(bm, sh, sh + 0.38 * (el - sh), 0.036 * H, 0.033 * H))
        part(f"{s}_upperarm", "skin", f"{s}_shoulder", [f"{s}_shoulder", f"{s}_elbow"],
             lambda bm: _add_capsule(bm, sh, el, 0.029 * H, 0.026 * H))
        part(f"{s}_forearm", "skin", f"{s}_elbow", [f"{s}_elbow", f"{s}_wrist"],
             lambda bm: _add_capsule(bm, el, wr, 0.025 * H, 0.019 * H))
        hand_dir = (wr - el) / np.linalg.norm(wr - el)
        part(f"{s}_hand", "skin", f"{s}_wrist", [f"{s}_wrist"],
             lambda bm: _add_ellipsoid(bm, wr + 0.045 * H * hand_dir,
                                       np.asarray(_frame(hand_dir).to_3x3()),
                                       (0.024 * H, 0.016 * H, 0.05 * H)))
        part(f"{s}_shortsleg", "shorts", f"{s}_hip", [f"{s}_hip", "pelvis"],
             lambda bm: _add_capsule(bm, hp, hp + 0.42 * (kn - hp), 0.052 * H, 0.047 * H))
        part(f"{s}_thigh", "skin", f"{s}_hip", [f"{s}_hip", f"{s}_knee"],
             lambda bm: _add_capsule(bm, hp, kn, 0.043 * H, 0.032 * H))
        part(f"{s}_shin", "skin", f"{s}_knee", [f"{s}_knee", f"{s}_ankle"],
             lambda bm: _add_capsule(bm, kn, an, 0.032 * H, 0.022 * H))
        # Shoe: an ellipsoid from behind the heel to past the toes, its sole under the
        # ankle (ankle height 0.039 H).
        down = (an - kn) / np.linalg.norm(an - kn)
        foot = toe - an
        foot -= np.dot(foot, down) * down
        foot_len = np.linalg.norm(foot)
        foot /= foot_len
        heel, tip = an - 0.035 * H * foot, toe + 0.035 * H * foot
        shoe_c = 0.5 * (heel + tip) + 0.016 * H * down
        shoe_axes = np.stack([np.cross(down, foot), foot, -down], axis=1)
        part(f"{s}_shoe", "shoes", f"{s}_ankle", [f"{s}_ankle"],
             lambda bm: _add_ellipsoid(bm, shoe_c, shoe_axes,
                                       (0.030 * H, 0.5 * np.linalg.norm(tip - heel), 0.028 * H)))
        man.shoe_spec.append((table[f"{s}_ankle"], local_point(table[f"{s}_ankle"], shoe_c)))

    if racket:
        wr, el = p["r_wrist"], p["r_elbow"]
        d = (wr - el) / np.linalg.norm(wr - el)
        side = np.cross(d, fwd)
        g0 = wr + 0.03 * H * d
        g1 = g0 + 0.30 * d                      # handle and throat, about 30 cm
        centre = g1 + 0.16 * d
        frame_axes = np.stack([side, d, np.cross(side, d)], axis=1)
        bm = bmesh.new()
        _add_capsule(bm, g0, g1, 0.016)
        # Frame: a torus-like ring of small capsules round the ellipse of the head.
        ang = np.linspace(0, 2 * np.pi, 25)
        ring_pts = [centre + 0.13 * np.cos(a) * side + 0.16 * np.sin(a) * d for a in ang]
        for a, b in zip(ring_pts[:-1], ring_pts[1:]):
            _add_capsule(bm, a, b, 0.011)
        obj = _new_object("kp_racket", bm, mats["racket"], arm, table["r_wrist"], collection)
        man.racket.append(obj)
        bm = bmesh.new()
        _add_ellipsoid(bm, centre, frame_axes, (0.125, 0.155, 0.003))
        man.racket.append(_new_object("kp_strings", bm, mats["strings"], arm,
                                      table["r_wrist"], collection))

    # Depth of each joint under its own part's surface, for the visibility test.
    radius = {"head": 1.5 * r_head, "neck": 0.075 * H, "pelvis": 0.095 * H}
    for s in "lr":
        radius.update({f"{s}_shoulder": 0.06 * H, f"{s}_elbow": 0.04 * H,
                       f"{s}_wrist": 0.05 * H, f"{s}_hip": 0.09 * H,
                       f"{s}_knee": 0.05 * H, f"{s}_ankle": 0.05 * H})
    man.joint_radius = np.array([radius[j] for j in skeleton.JOINT_NAMES])
    return man


def build_court(collection, mats: dict, centre_xy=(0.0, 0.0)):
    """Ground, a tennis court (ITF dimensions) and its lines; the player's mean position is
    at ``centre_xy`` just behind the near baseline, facing +y down the court."""
    cx, cy = centre_xy
    length, doubles, singles = P.COURT_LENGTH, P.COURT_DOUBLES, P.COURT_SINGLES
    y0 = cy + P.BASELINE_Y                     # near baseline just in front of the player
    service = P.SERVICE_FROM_BASELINE

    def quad(bm, x0, x1, ya, yb, z):
        vs = [bm.verts.new((x, y, z)) for x, y in ((x0, ya), (x1, ya), (x1, yb), (x0, yb))]
        bm.faces.new(vs)

    def obj(name, material, fill):
        bm = bmesh.new()
        fill(bm)
        mesh = bpy.data.meshes.new(name)
        bm.to_mesh(mesh)
        bm.free()
        mesh.materials.append(material)
        ob = bpy.data.objects.new(name, mesh)
        collection.objects.link(ob)
        return ob

    out = [obj("kp_ground", mats["surround"],
               lambda bm: quad(bm, cx - 60, cx + 60, cy - 60, cy + 60, 0.0)),
           obj("kp_court", mats["court"],
               lambda bm: quad(bm, cx - doubles / 2 - 1.5, cx + doubles / 2 + 1.5,
                               y0 - 3.0, y0 + length + 3.0, 0.004))]
    w = P.LINE_WIDTH

    def lines(bm):
        z = P.LINE_HEIGHT
        for x in (-doubles / 2, -singles / 2, singles / 2, doubles / 2):   # side lines
            quad(bm, cx + x - w / 2, cx + x + w / 2, y0, y0 + length, z)
        for y, ww in ((0, P.BASELINE_WIDTH), (length, P.BASELINE_WIDTH)):  # baselines
            quad(bm, cx - doubles / 2, cx + doubles / 2, y0 + y - ww / 2, y0 + y + ww / 2, z)
        for y in (service, length - service):                               # service lines
            quad(bm, cx - singles / 2, cx + singles / 2, y0 + y - w / 2, y0 + y + w / 2, z)
        quad(bm, cx - w / 2, cx + w / 2, y0 + service, y0 + length - service, z)  # centre
        quad(bm, cx - w / 2, cx + w / 2, y0, y0 + P.BASELINE_WIDTH, z)      # centre mark
    out.append(obj("kp_lines", mats["lines"], lines))
    return out
