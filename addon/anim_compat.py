"""F-curves of an action on Blender 4.2 .. 5.0, and bulk keying through ``foreach_set``.

Blender 4.4 introduced slotted actions (layers -> strips -> channelbags per slot) and 5.0
removed the legacy ``Action.fcurves`` / ``Action.groups``.  Everything that creates or
finds F-curves goes through :func:`fcurves_for`, so the rest of the add-on is the same on
every supported version.
"""
from __future__ import annotations

import bpy
import numpy as np

_SLOTTED = hasattr(bpy.types, "ActionSlot")


def _new_takes(keyword: str) -> bool:
    """Whether ``ActionChannelbagFCurves.new`` has the parameter ``keyword`` (5.0 added
    ``group_name``; 4.4 and 4.5 reject it with a TypeError)."""
    rna = getattr(bpy.types, "ActionChannelbagFCurves", None)
    return rna is not None and keyword in rna.bl_rna.functions["new"].parameters.keys()


_GROUP_IN_NEW = _SLOTTED and _new_takes("group_name")


def _interp_value(name: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


def _ensure_channelbag(action, slot):
    """Layer -> keyframe strip -> channelbag of ``slot`` (what bpy_extras.anim_utils does on 5.0)."""
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


class _Curves:
    """``new(data_path, index, group)`` / ``find`` / iteration over one ID's F-curves."""

    def __init__(self, action, owner, slot=None):
        self.action = action
        if _SLOTTED:
            self._bag = _ensure_channelbag(action, slot)
            self._curves = self._bag.fcurves
        else:  # Blender 4.2 / 4.3
            self._bag = None
            self._curves = action.fcurves

    def __iter__(self):
        return iter(self._curves)

    def __len__(self):
        return len(self._curves)

    def find(self, data_path: str, index: int = 0):
        return self._curves.find(data_path, index=index)

    def new(self, data_path: str, index: int, group: str):
        if not _SLOTTED:  # Blender 4.2 / 4.3
            return self._curves.new(data_path, index=index, action_group=group)
        if _GROUP_IN_NEW:
            return self._curves.new(data_path, index=index, group_name=group)
        fc = self._curves.new(data_path, index=index)   # 4.4 / 4.5: group it afterwards
        groups = getattr(self._bag, "groups", None)
        if groups is not None and group:
            fc.group = groups.get(group) or groups.new(group)
        return fc

    def ensure(self, data_path: str, index: int, group: str):
        """The F-curve for ``data_path[index]``, emptied of keys, created if missing."""
        fc = self.find(data_path, index)
        if fc is None:
            return self.new(data_path, index, group)
        fc.keyframe_points.clear()
        return fc

    def remove(self, fcurve) -> None:
        self._curves.remove(fcurve)


def new_action(name: str):
    """A fresh, empty action called ``name``; an old one of that name is removed first, so
    re-keying replaces the motion instead of mixing with it."""
    old = bpy.data.actions.get(name)
    if old is not None:
        bpy.data.actions.remove(old)
    return bpy.data.actions.new(name)


def _slot_for(action, owner):
    id_type = owner.id_type if owner is not None else "OBJECT"
    for slot in action.slots:
        if slot.target_id_type in ("UNSPECIFIED", id_type):
            return slot
    return action.slots.new(id_type, "Keypose")


def fcurves_for(action, owner) -> _Curves:
    """The F-curves ``action`` holds for the ID ``owner`` (an Object; None = any object)."""
    return _Curves(action, owner, _slot_for(action, owner) if _SLOTTED else None)


def assign(owner, action) -> None:
    """Make ``action`` the active action of ``owner`` (and its slot, where slots exist)."""
    ad = owner.animation_data or owner.animation_data_create()
    ad.action = action
    if _SLOTTED and action is not None:
        ad.action_slot = _slot_for(action, owner)


def strip_action(track_strip, action, owner) -> None:
    """Point an NLA strip at the slot of ``action`` that animates ``owner`` (4.4+)."""
    if _SLOTTED and hasattr(track_strip, "action_slot"):
        track_strip.action_slot = _slot_for(action, owner)


def key_curve(curves: _Curves, data_path: str, index: int, group: str, frames: np.ndarray,
              values: np.ndarray, interpolation: str = "LINEAR"):
    """Write all keys of one F-curve at once.

    Parameters
    ----------
    curves : _Curves
        From :func:`fcurves_for`.
    frames, values : ndarray of shape (n,)
        Scene frames (increasing) and values.
    interpolation : str
        Blender keyframe interpolation for every key.
    """
    fc = curves.ensure(data_path, index, group)
    n = len(frames)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    points = fc.keyframe_points
    points.add(n)
    points.foreach_set("co", co)
    # Handles are only read by BEZIER; setting them equal to co keeps them from overshooting.
    points.foreach_set("handle_left", co)
    points.foreach_set("handle_right", co)
    points.foreach_set("interpolation", np.full(n, _interp_value(interpolation), dtype=np.int32))
    fc.update()
    return fc
