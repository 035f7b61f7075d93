"""Humanoid rigs built in the tests: a Mixamo-named A-pose rig and Rigify's generated human."""
import bpy
import numpy as np

# Mixamo names, an A-pose (arms 45 degrees down), proportions unlike the Keypose table.
_MIXAMO = {   # bone: (parent, head, tail)
    "Hips": (None, (0, 0, 0.98), (0, 0, 1.08)),
    "Spine": ("Hips", (0, 0, 1.08), (0, 0, 1.20)),
    "Spine1": ("Spine", (0, 0, 1.20), (0, 0, 1.32)),
    "Spine2": ("Spine1", (0, 0, 1.32), (0, 0, 1.44)),
    "Neck": ("Spine2", (0, 0.01, 1.47), (0, 0.0, 1.58)),
    "Head": ("Neck", (0, 0.0, 1.58), (0, 0.0, 1.80)),
    "{S}Shoulder": ("Spine2", (0.05, 0.0, 1.44), (0.17, 0.02, 1.44)),
    "{S}Arm": ("{S}Shoulder", (0.17, 0.02, 1.44), (0.17 + 0.30 * 0.7071, 0.02, 1.44 - 0.30 * 0.7071)),
    "{S}ForeArm": ("{S}Arm", (0.17 + 0.30 * 0.7071, 0.02, 1.44 - 0.30 * 0.7071),
                   (0.17 + 0.57 * 0.7071, 0.0, 1.44 - 0.57 * 0.7071)),
    "{S}Hand": ("{S}ForeArm", (0.17 + 0.57 * 0.7071, 0.0, 1.44 - 0.57 * 0.7071),
                (0.17 + 0.65 * 0.7071, 0.0, 1.44 - 0.65 * 0.7071)),
    "{S}UpLeg": ("Hips", (0.10, 0.0, 0.95), (0.11, -0.02, 0.51)),
    "{S}Leg": ("{S}UpLeg", (0.11, -0.02, 0.51), (0.11, 0.02, 0.09)),
    "{S}Foot": ("{S}Leg", (0.11, 0.02, 0.09), (0.11, -0.12, 0.02)),
    "{S}ToeBase": ("{S}Foot", (0.11, -0.12, 0.02), (0.11, -0.19, 0.02)),
}


def mixamo_rig(name="Mixamo Rig", prefix="mixamorig:", fbx=False):
    """An armature with Mixamo's bone names (prefixed as its FBX files are), not connected.

    ``fbx``: as Blender's FBX importer leaves a Mixamo file: bones in centimetres along +y
    (Y-up), the object turned 90 degrees about x and scaled 0.01.
    """
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    for stem, (parent, head, tail) in _MIXAMO.items():
        for side, sx in (("Left", 1.0), ("Right", -1.0)) if "{S}" in stem else (("", 1.0),):
            b = arm.edit_bones.new(prefix + stem.replace("{S}", side))
            if fbx:      # z up -> y up, metres -> centimetres
                b.head = (100 * sx * head[0], 100 * head[2], -100 * head[1])
                b.tail = (100 * sx * tail[0], 100 * tail[2], -100 * tail[1])
            else:
                b.head = (sx * head[0], head[1], head[2])
                b.tail = (sx * tail[0], tail[1], tail[2])
            b.roll = 0.3 * sx        # rolls nobody would pick: the retarget must not care
            if parent:
                b.parent = arm.edit_bones[prefix + parent.replace("{S}", side)]
    bpy.ops.object.mode_set(mode='OBJECT')
    # An FBX import's transform: turned and moved in the world.
    obj.location = (1.5, -2.0, 0.0)
    obj.rotation_euler = (np.radians(90.0) if fbx else 0.0, 0.0, np.radians(30.0))
    if fbx:
        obj.scale = (0.01, 0.01, 0.01)
    return obj


def rigify_rig():
    """Rigify's human metarig generated into a rig (Rigify enabled from the bundled add-ons).

    The face is removed from the metarig first: it is a third of the rig and two seconds of
    generation, and no canonical joint is on it.
    """
    import addon_utils
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    meta = bpy.context.object
    bpy.ops.object.mode_set(mode='EDIT')
    eb = meta.data.edit_bones
    face = eb.get("face")
    if face is not None:
        for child in face.children_recursive:
            eb.remove(child)
        eb.remove(face)
    bpy.ops.object.mode_set(mode='OBJECT')
    bpy.ops.pose.rigify_generate()
    rig = bpy.context.object
    meta.hide_set(True)
    return rig
