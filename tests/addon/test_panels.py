"""The panels draw (headless Blender has no regions, so draw() runs on a checking layout).

The layout below records nothing: it checks that every property a panel shows exists on
its data and every button names a registered operator with the properties it sets, which
is what would otherwise only fail when a person opens the sidebar.
"""
import types

import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import panels, retarget_ui  # noqa: E402


class _Button:
    def __init__(self, idname):
        mod, name = idname.split(".")
        self._rna = getattr(getattr(bpy.ops, mod), name).get_rna_type()

    def __setattr__(self, key, value):
        if key != "_rna":
            assert key in self._rna.properties, f"operator has no property {key!r}"
        object.__setattr__(self, key, value)


class CheckingLayout:
    """Every layout call returns another checking layout; prop/operator are validated."""
    enabled = True
    active = True
    alert = False

    def __getattr__(self, name):
        return lambda *a, **k: CheckingLayout()

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, f"{data} has no property {name!r}"
        if "index" in kw:
            assert 0 <= kw["index"] < data.bl_rna.properties[name].array_length
        return None

    def operator(self, idname, **kw):
        mod, name = idname.split(".")
        assert hasattr(bpy.types, f"{mod.upper()}_OT_{name}"), idname
        return _Button(idname)

    def template_list(self, listtype, list_id, data, prop, active_data, active_prop, **kw):
        assert hasattr(bpy.types, listtype)
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties


def _draw_all(context):
    for cls in panels.CLASSES + retarget_ui.CLASSES:
        if issubclass(cls, bpy.types.Panel):
            cls.draw(types.SimpleNamespace(layout=CheckingLayout()), context)


def test_every_panel_draws_on_an_empty_scene(kp):
    _draw_all(bpy.context)


def test_every_panel_draws_with_keyframes_and_the_list_rows(clip):
    s = bpy.context.scene.keypose
    for frame in (0, 5, 9):
        it = s.keyframes.add()
        it.frame, it.upper = frame, True
    s.keyframe_index = 1
    bpy.context.window_manager.keypose_job.message = "Find keyframes: done"
    _draw_all(bpy.context)
    ul = panels.KEYPOSE_UL_keyframes
    for it in s.keyframes:
        ul.draw_item(None, bpy.context, CheckingLayout(), s, it, 0, s, "keyframe_index", 0)


def test_retarget_panel_draws_with_a_rig_and_its_map(kp):
    from tests.addon import rigs
    state = bpy.context.scene.keypose_retarget
    state.rig = rigs.mixamo_rig()
    _draw_all(bpy.context)                                     # the map not filled yet
    assert bpy.ops.keypose.bone_map_detect() == {'FINISHED'}
    state.index = 3
    _draw_all(bpy.context)
    ul = retarget_ui.KEYPOSE_UL_bone_map
    for it in state.items:
        ul.draw_item(None, bpy.context, CheckingLayout(), state, it, 0, state, "index", 0)
    assert bpy.ops.keypose.bone_map_preset(preset="RIGIFY") == {'FINISHED'}
    assert state.preset_name == "Rigify" and state.items[0].bone == "head"
