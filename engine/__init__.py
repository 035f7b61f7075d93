"""Keypose engine: the method of Loy, Eriksson, Sullivan & Carlsson (ECCV 2004) on arrays.

Pure numpy/scipy/OpenCV; never imports bpy.  One module per stage.
"""


class EngineError(ValueError):
    """Bad input or a state a stage cannot go on from; the message names file, frame or joint."""


class Cancelled(Exception):
    """Raised inside a stage when its progress callback asks to stop."""
