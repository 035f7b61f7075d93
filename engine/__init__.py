"""Keypose engine: the method of Loy, Eriksson, Sullivan & Carlsson (ECCV 2004) on arrays.

Pure numpy/scipy/OpenCV; never imports bpy.  One module per stage.

One copy per process: every entry (add-on, batch, tests, scenes, bench) imports this as
``keypose.engine`` (inside Blender ``bl_ext.<repo>.keypose.engine``), the repository
loaded as a package by :func:`addon.package.load`.  Importing the same files a second
time under another name (``import engine`` beside ``keypose.engine``) raises ImportError,
since two copies would have two ``EngineError`` classes that ``except`` cannot mix.
"""
import os as _os
import sys as _sys


def _refuse_second_copy() -> None:
    here = _os.path.realpath(__file__)
    for name, module in list(_sys.modules.items()):
        path = getattr(module, "__file__", None)
        if name != __name__ and path and _os.path.realpath(path) == here:
            raise ImportError(f"the engine is already imported as {name!r}; import it under that name "
                              f"(not as {__name__!r}): one engine per process")


_refuse_second_copy()


class EngineError(ValueError):
    """Bad input or a state a stage cannot go on from; the message names file, frame or joint."""


class Cancelled(Exception):
    """Raised inside a stage when its progress callback asks to stop."""
