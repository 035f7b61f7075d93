"""Synthetic ground-truth scenes: a BVH clip -> rendered video + exact truth (``truth.npz``).

Not part of the extension; run as ``python -m scenes.build`` (pip bpy) or
``blender -b -P scenes/build.py -- ...``.  Only :mod:`scenes.build` and
:mod:`scenes.mannequin` import bpy; :mod:`scenes.bvh_map` and :mod:`scenes.cameras`
are plain Python/numpy.
"""
