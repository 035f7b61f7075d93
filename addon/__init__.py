"""Everything that imports bpy: the Keypose Mocap extension's operators, panels and glue.

Importing this package imports nothing heavy (``python -m addon.build_extension`` and the
engine tests must not need Blender); :func:`register` loads the modules.  Functions the
batch/demo scripts call: ``operators.key_result`` (build + key the armature from a
result; ``keying`` has the same in steps for jobs), ``armature.build_armature`` / ``keying.key_armature``,
``verify.camera_from_krt`` / ``verify.render_verification``, ``exports.export_bvh`` /
``exports.export_fbx``, ``tracks.read_annotations`` / ``tracks.write_annotations``.
"""

_unregister = None


def _classes():
    from . import operators, panels, properties, retarget_ui
    return (properties.CLASSES + operators.CLASSES + panels.CLASSES + retarget_ui.CLASSES,
            properties.RNA_PROPS + retarget_ui.RNA_PROPS)


def register():
    """Register every class (PropertyGroups first), then the Scene/WindowManager properties."""
    global _unregister
    import bpy
    classes, props = _classes()
    reg, unreg = bpy.utils.register_classes_factory(classes)
    reg()
    for owner, name, make in props:
        setattr(owner, name, make())
    from . import menus
    menus.register()

    def undo():
        menus.unregister()
        for owner, name, _ in reversed(props):
            if hasattr(owner, name):
                delattr(owner, name)
        unreg()
    _unregister = undo


def unregister():
    """Remove the properties, then the classes in reverse order."""
    global _unregister
    if _unregister is not None:
        _unregister()
        _unregister = None
