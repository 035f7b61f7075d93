"""Everything that imports bpy. Filled in by the add-on issue."""


def register():
    pass


def unregister():
    pass
