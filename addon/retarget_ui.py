"""Retarget in the UI: the bone map (a UI list, presets, saved maps), ``keypose.retarget``, its panel.

Settings live on ``Scene.keypose_retarget``; the work is :mod:`.retarget`.
"""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import (CollectionProperty, EnumProperty, IntProperty, PointerProperty,
                       StringProperty)

from ..engine import EngineError
from ..engine import retarget as rt
from ..engine.skeleton import JOINT_NAMES
from . import jobs, paths

USER_MAPS = "keypose/bone_maps"


def _is_armature(_self, obj) -> bool:
    return obj.type == 'ARMATURE'


class KEYPOSE_PG_bone_map_item(bpy.types.PropertyGroup):
    """One joint of the bone map."""
    joint: StringProperty(name="Joint")
    bone: StringProperty(name="Bone", description="Bone of the rig the joint sits on")
    anchor: EnumProperty(name="Anchor", items=[(a, a.title(), f"The joint is at the bone's {a.lower()}")
                                               for a in rt.ANCHORS])
    driver: StringProperty(name="Driver", description="Bone rotated to point the link into this joint "
                                                      "(the pelvis: the root bone); empty = from the hierarchy")


class KEYPOSE_PG_retarget(bpy.types.PropertyGroup):
    rig: PointerProperty(name="Rig", type=bpy.types.Object, poll=_is_armature,
                         description="Your humanoid armature to bake the motion onto")
    items: CollectionProperty(type=KEYPOSE_PG_bone_map_item)
    index: IntProperty(default=0)
    settings_json: StringProperty(default="", options={'HIDDEN'})
    preset_name: StringProperty(name="Preset", default="")


def user_map_dir(directory: str = "") -> Path:
    if directory:
        return Path(directory)
    return Path(bpy.utils.user_resource('CONFIG', path=USER_MAPS, create=True))


def fill(state, bmap: rt.BoneMap) -> None:
    """Show ``bmap`` in the UI list."""
    import json
    state.items.clear()
    for j in JOINT_NAMES:
        it = state.items.add()
        it.joint = j
        it.bone, it.anchor = bmap.joints.get(j, ("", "HEAD"))
        it.driver = bmap.drivers.get(j, "")
    state.settings_json = json.dumps([list(s) for s in bmap.settings])
    state.preset_name = bmap.name


def from_ui(state) -> rt.BoneMap | None:
    """The map in the UI list, or None when the list is empty (auto-detect)."""
    import json
    if not len(state.items):
        return None
    joints = {it.joint: (it.bone, it.anchor) for it in state.items}
    drivers = {it.joint: it.driver for it in state.items if it.driver}
    settings = tuple(tuple(s) for s in json.loads(state.settings_json or "[]"))
    return rt.BoneMap(joints, drivers, settings, state.preset_name)


def _presets(_self, _context):
    items = [(k, p.name, f"Built-in map for {p.name}") for k, p in rt.PRESETS.items()]
    try:
        for f in sorted(user_map_dir().glob("*.json")):
            items.append((f"USER:{f}", f.stem, f"Saved map {f}"))
    except OSError:
        pass
    return items


class KEYPOSE_UL_bone_map(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        rig = data.rig
        row = layout.row(align=True)
        row.label(text=item.joint)
        if rig is not None and rig.type == 'ARMATURE':
            row.prop_search(item, "bone", rig.data, "bones", text="")
        else:
            row.prop(item, "bone", text="")
        row.prop(item, "anchor", text="")


def _need_rig(cls, context) -> bool:
    state = getattr(context.scene, "keypose_retarget", None)
    if state is None or state.rig is None:
        cls.poll_message_set("pick your rig first (Retarget > Rig)")
        return False
    return True


class KEYPOSE_OT_bone_map_detect(bpy.types.Operator):
    """Fill the bone map from the preset that fits the rig's bone names"""
    bl_idname = "keypose.bone_map_detect"
    bl_label = "Detect Bone Map"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _need_rig(cls, context)

    def execute(self, context):
        state = context.scene.keypose_retarget
        try:
            names = [b.name for b in state.rig.data.bones]
            key, bmap = rt.detect(names)
        except EngineError as exc:
            self.report({'ERROR'}, f"armature {state.rig.name!r}: {exc}")
            return {'CANCELLED'}
        fill(state, bmap)
        self.report({'INFO'}, f"{state.rig.name}: {rt.PRESETS[key].name} bone map")
        return {'FINISHED'}


class KEYPOSE_OT_bone_map_preset(bpy.types.Operator):
    """Load a built-in or saved bone map into the list"""
    bl_idname = "keypose.bone_map_preset"
    bl_label = "Load Bone Map"
    bl_options = {'REGISTER', 'UNDO'}
    preset: EnumProperty(name="Preset", items=_presets)

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "keypose_retarget", None) is not None

    def execute(self, context):
        state = context.scene.keypose_retarget
        try:
            if self.preset.startswith("USER:"):
                bmap = rt.load_map(self.preset[5:])
            else:
                bmap = rt.PRESETS[self.preset]
            if state.rig is not None:
                bmap, _missing = rt.resolve(bmap, [b.name for b in state.rig.data.bones])
        except EngineError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        fill(state, bmap)
        return {'FINISHED'}


class KEYPOSE_OT_bone_map_save(bpy.types.Operator):
    """Save the bone map in the list as a preset (a JSON file in Blender's user config)"""
    bl_idname = "keypose.bone_map_save"
    bl_label = "Save Bone Map"
    bl_options = {'REGISTER', 'UNDO'}
    name: StringProperty(name="Name", default="My rig")
    directory: StringProperty(name="Folder", default="", subtype='DIR_PATH',
                              description="Where to save (default: Blender's user config, keypose/bone_maps)")

    @classmethod
    def poll(cls, context):
        state = getattr(context.scene, "keypose_retarget", None)
        if state is None or not len(state.items):
            cls.poll_message_set("fill the bone map first (Detect or Load)")
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        state = context.scene.keypose_retarget
        bmap = from_ui(state)
        safe = "".join(c if c.isalnum() or c in " -_" else "_" for c in self.name).strip() or "bone map"
        try:
            path = user_map_dir(self.directory) / f"{safe}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            rt.save_map(rt.BoneMap(bmap.joints, bmap.drivers, bmap.settings, self.name), path)
        except OSError as exc:
            self.report({'ERROR'}, f"cannot save the bone map: {exc}")
            return {'CANCELLED'}
        state.preset_name = self.name
        self.report({'INFO'}, f"saved bone map {self.name!r} to {path}")
        return {'FINISHED'}


class KEYPOSE_OT_retarget(jobs.JobOperator, bpy.types.Operator):
    """Bake the result onto your rig as quaternion keys (bone map from the list, or detected); Esc cancels"""
    bl_idname = "keypose.retarget"
    bl_label = "Retarget"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if not _need_rig(cls, context):
            return False
        s = getattr(context.scene, "keypose", None)
        if s is None or not paths.resolve(s.result_path).exists():
            cls.poll_message_set("no result file yet (Reconstruct or Load Result first)")
            return False
        return True

    def prepare(self, context):
        from ..engine import results
        from . import retarget, tracks
        state, s = context.scene.keypose_retarget, context.scene.keypose
        result = results.load(paths.resolve(s.result_path))
        start = tracks.engine_to_scene_frame(s.clip, 0) if s.clip is not None else context.scene.frame_start
        gen = retarget.bake(context, state.rig, result, from_ui(state), frame_start=start, report=self.report)

        def apply(context, _value):
            out = yield from gen
            return out
        return jobs.Job("Retarget", None, apply)


class KEYPOSE_PT_retarget(bpy.types.Panel):
    """Retarget, under the 3D viewport's Keypose summary."""
    bl_label = "Retarget"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Keypose"
    bl_parent_id = "KEYPOSE_PT_summary"

    def draw(self, context):
        state = context.scene.keypose_retarget
        layout = self.layout
        layout.prop(state, "rig")
        row = layout.row(align=True)
        row.operator("keypose.bone_map_detect", icon='VIEWZOOM')
        row.operator_menu_enum("keypose.bone_map_preset", "preset", text="Load", icon='PRESET')
        row.operator("keypose.bone_map_save", text="", icon='ADD')
        if len(state.items):
            layout.label(text=f"Map: {state.preset_name or 'custom'}")
            layout.template_list("KEYPOSE_UL_bone_map", "", state, "items", state, "index", rows=5)
            if 0 <= state.index < len(state.items):
                item = state.items[state.index]
                if state.rig is not None:
                    layout.prop_search(item, "driver", state.rig.data, "bones")
        else:
            layout.label(text="Map: detected from the bone names")
        layout.operator("keypose.retarget", icon='ARMATURE_DATA')


CLASSES = (KEYPOSE_PG_bone_map_item, KEYPOSE_PG_retarget, KEYPOSE_UL_bone_map, KEYPOSE_OT_bone_map_detect,
           KEYPOSE_OT_bone_map_preset, KEYPOSE_OT_bone_map_save, KEYPOSE_OT_retarget, KEYPOSE_PT_retarget)
RNA_PROPS = ((bpy.types.Scene, "keypose_retarget", lambda: PointerProperty(type=KEYPOSE_PG_retarget)),)
