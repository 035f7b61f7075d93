"""The result in world space (issue 13): armature over a ground plane, the estimated camera.

When a result has the world-frame arrays (``joints_world``, ``camera_R``, ``camera_t``,
``focal_px``, ``contact``; :mod:`engine.results`) and the placement setting is World, the
armature is keyed in the world (:func:`prepare`, before keying) instead of in the camera's
frame, and :func:`build_world` (after keying) adds, in a collection of its own
(:data:`COLLECTION`):

- "Keypose Ground": a 1 m grid on z = 0 under the person's path;
- "Keypose Camera": the main camera animated from ``camera_R``/``camera_t``/``focal_px``
  (lens from the focal length, the clip's width and a 36 mm sensor), the input clip as its
  background image, so the overlay can be checked from the camera view;
- keyed custom properties ``keypose_contact_l`` / ``keypose_contact_r`` (0/1 per frame) on the
  armature object, and the shins keyed light blue on the frames their foot is down.

Nothing of the user's changes: the scene camera stays unless ``world_scene_camera`` is set.
The math is in :mod:`runner.worldmath`.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..engine import EngineError
from ..runner import worldmath
from . import anim_compat, armature, tracks

COLLECTION = "Keypose World"
GROUND_NAME = "Keypose Ground"
CAMERA_NAME = "Keypose Camera"
CONTACT_PROPS = ("keypose_contact_l", "keypose_contact_r")
OWNED = "keypose_world"
"""Custom property marking the objects this module made (an object of the same name without
it is the user's and is never touched)."""


def wants_world(context) -> bool:
    """Whether the placement setting asks for the world (used for a result with world arrays,
    :func:`runner.worldmath.has_world`)."""
    s = getattr(context.scene, "keypose", None)
    return (getattr(s, "placement", 'WORLD') if s is not None else 'WORLD') == 'WORLD'


def prepare(result: dict):
    """``(result in armature space, fixed transform (4, 4))`` to hand to the keying."""
    return worldmath.armature_result(result), worldmath.armature_matrix()


def _owned(name: str, kind: str):
    """Our object ``name`` if it exists (EngineError if the user has one of that name)."""
    obj = bpy.data.objects.get(name)
    if obj is not None and (obj.type != kind or not obj.get(OWNED)):
        raise EngineError(f"an object called {name!r} exists and is not Keypose's; rename it first")
    return obj


def _collection(context):
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
    if coll.name not in context.scene.collection.children:
        context.scene.collection.children.link(coll)
    return coll


def build_ground(context, coll, joints_world: np.ndarray):
    """The "Keypose Ground" grid mesh on z = 0 (rebuilt in place when it exists)."""
    obj = _owned(GROUND_NAME, 'MESH')
    verts, faces = worldmath.ground_grid(joints_world)
    mesh = bpy.data.meshes.new(GROUND_NAME)
    mesh.from_pydata(verts.tolist(), [], faces)
    mesh.update()
    if obj is None:
        obj = bpy.data.objects.new(GROUND_NAME, mesh)
        obj[OWNED] = True
    else:
        old, obj.data = obj.data, mesh
        if old.users == 0:
            bpy.data.meshes.remove(old)
    if obj.name not in coll.objects:
        coll.objects.link(obj)
    obj.matrix_world = np.eye(4).tolist()
    obj.show_wire = True          # the 1 m cells show a sliding foot
    obj.hide_select = True        # clicking the feet must select the armature, not the floor
    mat = bpy.data.materials.get(GROUND_NAME) or bpy.data.materials.new(GROUND_NAME)
    mat.diffuse_color = (0.35, 0.45, 0.35, 1.0)
    mesh.materials.append(mat)
    return obj


def build_camera(context, coll, result: dict, frame_start: int, report=print):
    """"Keypose Camera" keyed from the result's camera, the clip as its background; or None
    (and a warning) when there is no clip to take the pixel size from."""
    from . import verify
    s = getattr(context.scene, "keypose", None)
    clip = s.clip if s is not None else None
    if clip is None:
        report({'WARNING'}, "no clip: the Keypose Camera needs the clip's pixel size (pick the clip, load again)")
        return None
    width, height = tracks.clip_size(clip)
    obj = _owned(CAMERA_NAME, 'CAMERA')
    if obj is not None:
        for block in (obj, obj.data):           # the previous run's motion and zoom go
            if block.animation_data is not None:
                block.animation_data_clear()
    K = worldmath.camera_intrinsics(result["focal_px"], width, height)
    obj = verify.camera_from_krt(context, CAMERA_NAME, K, result["camera_R"], result["camera_t"], width, height,
                                 frame_start=frame_start, collection=coll)
    obj[OWNED] = True
    cam = obj.data
    cam.show_background_images = True
    cam.background_images.clear()
    bg = cam.background_images.new()
    bg.source, bg.clip = 'MOVIE_CLIP', clip
    bg.alpha, bg.frame_method = 1.0, 'FIT'
    bg.clip_user.use_render_undistorted = False
    render = context.scene.render
    if render.resolution_x * height != render.resolution_y * width:
        report({'WARNING'}, f"the scene's output size {render.resolution_x} x {render.resolution_y} has not the "
                            f"clip's shape ({width} x {height}): set it so, to see the video exactly behind "
                            "the Keypose Camera's view")
    return obj


def key_contact(arm, result: dict, frame_start: int) -> None:
    """Keyed 0/1 custom properties per foot on the armature object, in its pose action."""
    values = worldmath.contact_values(result)
    frames = frame_start + np.arange(len(values), dtype=np.float64)
    ad = arm.animation_data
    action = ad.action if ad is not None and ad.action is not None else bpy.data.actions.get(armature.SPARSE_ACTION)
    for k, prop in enumerate(CONTACT_PROPS):
        arm[prop] = int(values[0, k]) if len(values) else 0
        ui = arm.id_properties_ui(prop)
        ui.update(min=0, max=1, description=f"{('left', 'right')[k]} foot on the ground (1) or not (0)")
        if action is not None:
            curves = anim_compat.fcurves_for(action, arm)
            anim_compat.key_curve(curves, f'["{prop}"]', 0, "Keypose Contact", frames, values[:, k], "CONSTANT")
    colour_contact(arm, result, frame_start, action)


SHINS = ("l_knee-l_ankle", "r_knee-r_ankle")
CONTACT_COLOUR = (0.15, 0.75, 1.0)
"""A shin's colour on the frames its foot is on the ground (otherwise its confidence colour)."""


def colour_contact(arm, result: dict, frame_start: int, action) -> None:
    """Key each shin's custom bone colour: :data:`CONTACT_COLOUR` in contact, else the theme
    colour the keying gave it (:func:`.keying.attach`) (bone colours exist from Blender 4.0 on)."""
    if action is None or not hasattr(arm.pose.bones[SHINS[0]], "color"):
        return
    values = worldmath.contact_values(result).astype(bool)
    frames = frame_start + np.arange(len(values), dtype=np.float64)
    sets = bpy.context.preferences.themes[0].bone_color_sets
    curves = anim_compat.fcurves_for(action, arm)
    for k, bone in enumerate(SHINS):
        pb = arm.pose.bones[bone]
        palette = pb.color.palette
        theme = sets[int(palette[5:]) - 1] if palette.startswith("THEME") else None
        base = tuple(theme.normal) if theme is not None else tuple(pb.color.custom.normal)
        if theme is not None:
            pb.color.custom.select, pb.color.custom.active = tuple(theme.select), tuple(theme.active)
        pb.color.palette = 'CUSTOM'
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].color.custom.normal'
        for i in range(3):
            anim_compat.key_curve(curves, path, i, bone, frames,
                                  np.where(values[:, k], CONTACT_COLOUR[i], base[i]), "CONSTANT")


def build_world(context, arm, result: dict, frame_start: int, report=print) -> dict:
    """After keying: ground, camera and contact marks for a world-placed ``result``.

    Parameters
    ----------
    context : bpy.types.Context
    arm : bpy.types.Object
        The armature, keyed with :func:`prepare`'s result.
    result : dict
        The result as loaded (world arrays in the engine's convention).
    frame_start : int
        Scene frame of row 0.

    Returns
    -------
    dict
        ``ground``, ``camera`` (or None), ``collection``.
    """
    coll = _collection(context)
    ground = build_ground(context, coll, np.asarray(result["joints_world"], float))
    camera = build_camera(context, coll, result, frame_start, report)
    key_contact(arm, result, frame_start)
    s = getattr(context.scene, "keypose", None)
    if camera is not None and s is not None and s.world_scene_camera:
        context.scene.camera = camera
    flagged = int(np.count_nonzero(result.get("camera_flagged", ())))
    report({'INFO'}, f"world placement: {arm.name} over {GROUND_NAME}"
                     + (f", {CAMERA_NAME} keyed" if camera is not None else "")
                     + (f" ({flagged} camera frames interpolated)" if flagged else ""))
    return {"ground": ground, "camera": camera, "collection": coll}
