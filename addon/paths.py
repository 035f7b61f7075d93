"""Blend-relative paths (``//...``) when the .blend may not be saved yet.

Blender resolves ``//`` against the saved file's folder; in an unsaved file it falls back
to the working directory, so caches, results and renders would land wherever Blender was
started and not be found after saving.  :func:`resolve` sends them to a folder of their own
under the system's temporary folder instead (:func:`unsaved_folder`), which the panel names.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import bpy


def unsaved_folder() -> Path:
    """Where ``//`` points while the .blend is unsaved."""
    return Path(tempfile.gettempdir()) / "keypose-unsaved"


def is_unsaved() -> bool:
    return not bpy.data.filepath


def resolve(path: str) -> Path:
    """Absolute path of a setting: ``//x`` beside the saved .blend, or under :func:`unsaved_folder`."""
    text = str(path)
    if text.startswith("//") and is_unsaved():
        return (unsaved_folder() / text[2:]).resolve()
    return Path(bpy.path.abspath(text)).resolve()
