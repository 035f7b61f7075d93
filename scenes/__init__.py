"""Synthetic ground-truth scenes: a BVH clip -> rendered video + exact truth (``truth.npz``).

Not part of the extension; run as ``python -m scenes.build`` (pip bpy) or
``blender -b -P scenes/build.py -- ...``.  Only :mod:`scenes.build` and
:mod:`scenes.mannequin` import bpy; :mod:`scenes.bvh_map` and :mod:`scenes.cameras`
are plain Python/numpy.

Importing it loads the repository as the package ``keypose`` (:func:`addon.package.load`),
so that the scene builder, the tests and the add-on share one engine, ``keypose.engine``, in a process.
"""
import sys as _sys
from pathlib import Path as _Path

_ROOT = str(_Path(__file__).resolve().parents[1])
if _ROOT not in _sys.path:
    _sys.path.insert(0, _ROOT)
from addon import package as _package  # noqa: E402

_package.load()
