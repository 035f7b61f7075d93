"""The ``--preset hard`` dressing: a broadcast-like scene that breaks the easy mannequin's
assumptions (six flat colours on a plain court), with the truth unchanged.

- the figure wears dark one-colour clothing over the arms, legs and torso; the head, neck and
  hands stay skin, the shoes stay the palette's shoes;
- the court and its surround get procedural texture; advert boards and tiered stands with a
  crowd stand beyond the far side of the player's area, line judges beside it; the boards' and
  the crowd's colours include the skin's and the shoes' (the colours the localiser looks for);
- Cycles lighting with a soft sun (shadows) and a sky fill, few samples and the denoiser;
- frames re-read from an H.264 encode (:func:`reread_mp4`), so compression reaches the method.

Everything is procedural (bmesh primitives and shader nodes); nothing is downloaded.  The
layout is seeded by the scene's ``--seed`` and placed from the player's track, so it never
overlaps the player.
"""
from __future__ import annotations

from pathlib import Path

import bpy  # noqa: F401  (first: it makes bmesh importable)
import bmesh
import numpy as np
from mathutils import Matrix, Vector

from scenes.bvh_map import SceneError
from scenes.palette import COLOURS, srgb_to_linear

CLOTHING = (30, 32, 40)
"""The dark one colour of shirt, sleeves, trousers (sRGB 0-255)."""
CLOTHED = ("chest", "abdomen", "hips", "sleeve", "upperarm", "forearm", "shortsleg", "thigh", "shin")
"""Mannequin parts (``kp_<side>_<part>``) covered by the clothing."""
SAMPLES = 1
ENGINES = ("CYCLES", "BLENDER_WORKBENCH")
"""Render engine of the main and the reference view: the reference view is only looked at
(verification pictures), never measured from, so it keeps the fast flat render."""
MP4_QUALITY = "MEDIUM"
"""Blender FFmpeg constant rate factor of the hard preset's H.264 (visible blocking in motion)."""
# Colours of boards and crowd: the skin's and the shoes' among ordinary bright ones.
DISTRACTORS = ("skin", "shoes")
CROWD_COLOURS = [(226, 176, 140), (246, 246, 246), (190, 140, 105), (40, 40, 48), (200, 40, 45),
                 (35, 70, 160), (230, 200, 40), (60, 140, 70), (150, 150, 150), (120, 80, 50)]
BOARD_COLOURS = [(226, 176, 140), (246, 246, 246), (20, 60, 150), (210, 30, 40), (240, 190, 20),
                 (20, 20, 24), (30, 140, 80)]


def _lin(rgb) -> tuple:
    return tuple(float(c) for c in srgb_to_linear(rgb)) + (1.0,)


def _material(name: str, rgb, roughness: float = 0.8):
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = _lin(rgb)
    if mat.node_tree is None:
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = _lin(rgb)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat, bsdf


def _ramp(nodes, colours, positions=None):
    """A constant colour ramp with ``colours`` in equal steps (or at ``positions``)."""
    ramp = nodes.new("ShaderNodeValToRGB")
    cr = ramp.color_ramp
    cr.interpolation = "CONSTANT"
    k = len(colours)
    positions = positions if positions is not None else [i / k for i in range(k)]
    while len(cr.elements) < k:
        cr.elements.new(0.5)
    for el, pos, rgb in zip(cr.elements, positions, colours):
        el.position, el.color = pos, _lin(rgb)
    return ramp


def _textured(name: str, base_rgb, kind: str, scale: float, colours=None, amount: float = 0.12,
              seed: float = 0.0):
    """A Principled material whose base colour is a procedural texture.

    ``kind`` "noise": ``base_rgb`` varied by +-``amount`` in brightness (worn court, grass);
    "stripes" / "bricks" / "checker": an advert pattern of ``colours`` (constant ramp).
    """
    mat, bsdf = _material(name, base_rgb)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    coord = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (seed, 2.0 * seed, 0.0)
    links.new(coord.outputs["Object"], mapping.inputs["Vector"])
    if kind == "noise":
        tex = nodes.new("ShaderNodeTexNoise")
        tex.inputs["Scale"].default_value = scale
        tex.inputs["Detail"].default_value = 6.0
        mix = _ramp(nodes, [tuple(np.clip(np.multiply(base_rgb, 1.0 + a), 0, 255))
                            for a in np.linspace(-amount, amount, 5)])
        mix.color_ramp.interpolation = "LINEAR"
        for i, el in enumerate(mix.color_ramp.elements):
            el.position = 0.3 + 0.1 * i
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        links.new(tex.outputs["Fac"], mix.inputs["Fac"])
    else:
        node_type = {"stripes": "ShaderNodeTexWave", "bricks": "ShaderNodeTexBrick",
                     "checker": "ShaderNodeTexChecker"}[kind]
        tex = nodes.new(node_type)
        tex.inputs["Scale"].default_value = scale
        if kind == "stripes":
            tex.inputs["Distortion"].default_value = 2.0
        mix = _ramp(nodes, colours)
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        links.new(tex.outputs["Fac"] if kind != "bricks" else tex.outputs["Color"], mix.inputs["Fac"])
    links.new(mix.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _box(bm, centre, size):
    m = Matrix.Translation(Vector(centre)) @ Matrix.Diagonal(Vector(tuple(size) + (1.0,)))
    bmesh.ops.create_cube(bm, size=1.0, matrix=m)


def _mesh_object(name, bm, materials, collection):
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for m in materials:
        mesh.materials.append(m)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def _new_faces(bm, before: int, index: int):
    """Give the faces added since ``before`` faces existed material ``index``."""
    bm.faces.ensure_lookup_table()
    for f in bm.faces[before:]:
        f.material_index = index


def _figure(bm, foot, height, colours, rng, seated=False):
    """A low-poly spectator at ``foot`` (x, y, z): legs, torso, arms, head; ``colours`` are
    material indices (legs, torso, head)."""
    legs, torso, head = colours
    x, y, z = foot
    h = height
    parts = []
    if not seated:
        parts.append((legs, lambda: bmesh.ops.create_cone(
            bm, cap_ends=True, segments=8, radius1=0.11 * h / 1.7, radius2=0.14 * h / 1.7,
            depth=0.47 * h, matrix=Matrix.Translation(Vector((x, y, z + 0.235 * h))))))
        base = z + 0.47 * h
    else:
        base = z + 0.05
    parts.append((torso, lambda: bmesh.ops.create_cone(
        bm, cap_ends=True, segments=8, radius1=0.15 * h / 1.7, radius2=0.19 * h / 1.7,
        depth=0.33 * h, matrix=Matrix.Translation(Vector((x, y, base + 0.165 * h))))))
    raised = rng.random() < 0.2           # cheering: an arm up
    arm_top = base + 0.31 * h
    for side in (-1, 1):
        up = raised and side == 1
        cz = arm_top + (0.15 * h if up else -0.15 * h)
        parts.append((torso if not up else head, lambda cz=cz, side=side: bmesh.ops.create_cone(
            bm, cap_ends=True, segments=6, radius1=0.04, radius2=0.04, depth=0.3 * h,
            matrix=Matrix.Translation(Vector((x + side * 0.2 * h / 1.7, y, cz))))))
    parts.append((head, lambda: bmesh.ops.create_uvsphere(
        bm, u_segments=10, v_segments=6, radius=0.065 * h,
        matrix=Matrix.Translation(Vector((x, y, base + 0.40 * h))))))
    for index, make in parts:
        before = len(bm.faces)
        make()
        _new_faces(bm, before, index)


def _crowd(collection, y0, seed):
    """Tiered stands from ``y0`` on, filled with seated spectators, and their concrete."""
    rng = np.random.default_rng([seed, 14])
    mats = [_material(f"kp_crowd_{k}", rgb, 0.9)[0] for k, rgb in enumerate(CROWD_COLOURS)]
    bm = bmesh.new()
    rows, depth, rise = 7, 0.85, 0.45
    for r in range(rows):
        y, z = y0 + 0.6 + r * depth, r * rise
        for x in np.arange(-16.0, 16.0, 0.55):
            if rng.random() < 0.12:       # empty seat
                continue
            k = len(mats)
            legs, torso = int(rng.integers(k)), int(rng.integers(k))
            head = int(rng.choice([0, 2, 9, 3]))          # skin tones, some hats / dark hair
            _figure(bm, (x + rng.normal(0, 0.06), y + rng.normal(0, 0.05), z + 0.45),
                    rng.uniform(1.5, 1.8), (legs, torso, head), rng, seated=True)
    crowd = _mesh_object("kp_crowd", bm, mats, collection)
    bm = bmesh.new()
    for r in range(rows):
        _box(bm, (0.0, y0 + 0.6 + r * depth, 0.5 * (r * rise + 0.45)), (34.0, depth, r * rise + 0.45))
    stands = _mesh_object("kp_stands", bm, [_textured("kp_concrete", (128, 126, 122), "noise", 3.0,
                                                    amount=0.2)], collection)
    return [crowd, stands]


def _boards(collection, y0, seed):
    """A row of advert boards 1 m high along ``y = y0``, each with its own pattern."""
    rng = np.random.default_rng([seed, 15])
    kinds = ("stripes", "bricks", "checker")
    out = []
    for k, x in enumerate(np.arange(-18.0, 18.0, 4.0)):
        cols = [BOARD_COLOURS[i] for i in rng.choice(len(BOARD_COLOURS), 3, replace=False)]
        if k % 3 == 0:                    # every third board shows skin and white
            cols[:2] = [COLOURS["skin"], COLOURS["shoes"]]
        mat = _textured(f"kp_board_{k}", cols[0], kinds[k % 3], float(rng.uniform(2.0, 5.0)),
                        colours=cols, seed=float(k))
        bm = bmesh.new()
        _box(bm, (x + 2.0, y0, 0.5), (3.96, 0.08, 1.0))
        out.append(_mesh_object(f"kp_board_{k}", bm, [mat], collection))
    return out


def _line_judges(collection, pelvis_xy, seed):
    """Two standing officials in white shirts beside the player's area."""
    rng = np.random.default_rng([seed, 16])
    mats = [_material("kp_judge_trousers", (24, 26, 36))[0],
            _material("kp_judge_shirt", COLOURS["shoes"])[0],
            _material("kp_judge_skin", COLOURS["skin"], 0.6)[0]]
    bm = bmesh.new()
    x_lo, x_hi = pelvis_xy[:, 0].min(), pelvis_xy[:, 0].max()
    y_mid = float(np.median(pelvis_xy[:, 1]))
    for x in (x_lo - 3.2, x_hi + 3.2):
        _figure(bm, (x, y_mid + 1.0, 0.0), 1.75, (0, 1, 2), rng)
    return [_mesh_object("kp_judges", bm, mats, collection)]


def dress(man, mats: dict, collection, pelvis_w: np.ndarray, seed: int) -> list:
    """Clothe the mannequin, texture the ground, add boards, stands, crowd and line judges.

    Parameters
    ----------
    man : scenes.mannequin.Mannequin
    mats : dict
        The scene's materials by palette name (:func:`scenes.mannequin.make_materials`);
        the ground's are replaced in place by textured ones.
    collection : bpy collection
    pelvis_w : ndarray of shape (N, 3)
        The player's pelvis over the output frames (world, after normalisation).
    seed : int

    Returns
    -------
    list of the background's bpy objects
    """
    cloth = _textured("kp_clothing", CLOTHING, "noise", 40.0, amount=0.15)
    for part in man.parts:
        if part.obj.name.split("_")[-1] in CLOTHED:
            part.obj.data.materials[0] = cloth
    for name, obj_name in (("court", "kp_court"), ("surround", "kp_ground")):
        obj = bpy.data.objects.get(obj_name)
        if obj is not None:
            obj.data.materials[0] = _textured(f"kp_{name}_tex", COLOURS[name], "noise", 1.5,
                                              amount=0.18, seed=float(seed))
    # Boards just beyond the farthest the player goes (a walk down the court moves them back).
    y_boards = max(4.0, float(pelvis_w[:, 1].max()) + 1.6)
    return (_boards(collection, y_boards, seed) + _crowd(collection, y_boards, seed)
            + _line_judges(collection, pelvis_w[:, :2], seed))


def light(scene) -> None:
    """Cycles settings of the preset: few samples and the denoiser (minutes for a 300-frame
    clip on a laptop CPU), a soft sun for shadows, a dimmer sky for the fill."""
    cy = scene.cycles
    cy.samples = SAMPLES
    cy.use_adaptive_sampling = False
    cy.use_denoising = True
    cy.denoising_prefilter = "FAST"
    cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces = 2, 1, 1
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.transmission_bounces = cy.volume_bounces = cy.transparent_max_bounces = 0
    scene.render.use_persistent_data = True
    sun = bpy.data.objects.get("kp_sun")
    if sun is not None:
        sun.data.energy = 4.0
        sun.data.angle = np.radians(3.0)
    node = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    node.inputs["Strength"].default_value = 0.6
    sh = scene.display.shading            # the reference view's Workbench (ENGINES)
    sh.light, sh.color_type = "FLAT", "MATERIAL"
    sh.show_object_outline = sh.show_cavity = sh.show_shadows = False
    sh.show_specular_highlight = False
    scene.display.render_aa = "8"


def reread_mp4(out: Path, n: int) -> None:
    """Replace ``main/*.png`` by the frames decoded from ``main.mp4`` (the H.264 encode), so
    whatever reads the PNG folder sees the compressed video."""
    import cv2
    cap = cv2.VideoCapture(str(out / "main.mp4"))
    try:
        for i in range(n):
            ok, img = cap.read()
            if not ok:
                raise SceneError(f"{out / 'main.mp4'}: cannot decode frame {i} of {n}")
            cv2.imwrite(str(out / "main" / f"{i:05d}.png"), img)
    finally:
        cap.release()
