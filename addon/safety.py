"""Leave the user's file as it was when an operation fails half-way.

:func:`undo_on_error` records which data-blocks exist and the scene's frame settings;
if the body raises, every data-block created since is removed and the frames are put
back, then the exception goes on to the operator, which reports it in one line.
(Blender's own undo is not available from ``blender -b`` or inside a modal job.)
"""
from __future__ import annotations

from contextlib import contextmanager

import bpy

COLLECTIONS = ("objects", "armatures", "meshes", "actions", "materials", "cameras", "images", "scenes",
               "collections")


def _snapshot() -> dict:
    return {name: set(getattr(bpy.data, name)) for name in COLLECTIONS}


@contextmanager
def undo_on_error(context):
    """Run the body; on any exception remove what it created and restore the frame range."""
    scene = context.scene
    before = _snapshot()
    frames = (scene.frame_start, scene.frame_end, scene.frame_current)
    try:
        yield
    except BaseException:
        for name in COLLECTIONS:              # objects first: they use the data below
            coll = getattr(bpy.data, name)
            for block in [b for b in coll if b not in before[name]]:
                coll.remove(block)
        if scene.name in bpy.data.scenes:
            scene.frame_start, scene.frame_end = frames[:2]
            scene.frame_set(frames[2])
        raise
