"""File > Export (BVH, FBX of the Keypose Skeleton) and File > Import (a result.npz)."""
from __future__ import annotations

import bpy

EXPORTS = {"keypose.export_bvh": "Keypose Motion (.bvh)", "keypose.export_fbx": "Keypose Motion (.fbx)"}
IMPORTS = {"keypose.load_result": "Keypose Result (.npz)"}


def _export_menu(self, context):
    for idname, text in EXPORTS.items():
        self.layout.operator(idname, text=text)


def _import_menu(self, context):
    for idname, text in IMPORTS.items():
        self.layout.operator(idname, text=text)


def register() -> None:
    bpy.types.TOPBAR_MT_file_export.append(_export_menu)
    bpy.types.TOPBAR_MT_file_import.append(_import_menu)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(_export_menu)
    bpy.types.TOPBAR_MT_file_import.remove(_import_menu)
