"""Keypose Mocap: 3D human motion from one long monocular video, onto a Blender armature.

Blender loads this folder as the extension package ``bl_ext.<repo>.keypose``.  Importing
it imports nothing heavy: bpy and the add-on's modules load in :func:`register`.
"""


def register():
    from .addon import register as _register
    _register()


def unregister():
    from .addon import unregister as _unregister
    _unregister()
