"""The run path between the engine and Blender, without bpy: one for the panel and the batch.

:mod:`runner.settings` (options, exit codes, the outcome), :mod:`runner.inputs` (video,
truth, annotations, reference camera, checked), :mod:`runner.outputs` (the output folder),
:mod:`runner.phases` (set-up, analyse, annotate, reconstruct, evaluate, report: what
``addon.batch`` runs, and the same :func:`~runner.phases.analyse_video` /
:func:`~runner.phases.reconstruct_arrays` the panel's jobs call on their worker thread),
:mod:`runner.providers` (2D joints), :mod:`runner.summary` and :mod:`runner.report`
(headline, report.html), :mod:`runner.posemath` and :mod:`runner.compose` (keying
arithmetic and verification pictures for :mod:`addon`).

Imports only :mod:`engine` (relatively); :mod:`addon` imports this, never the reverse.
Importing this package imports nothing (names load on first use).

Exit codes of a run:

====  ========================================================================
code  meaning
====  ========================================================================
0     done: result.npz, scene.blend, motion.bvh, verify/, report.html written
1     internal error (a bug: the traceback is printed)
2     bad input: missing or unreadable video, annotations, truth or camera; bad option
3     annotations needed (phase one): the set-up marks or the keyframes are to be
      annotated in the annotation file, whose template was written
4     the output folder holds another run's results (use ``--overwrite``)
5     the annotation file does not cover the keyframes this run chose; the missing
      frames are named and ``annotations.todo.json`` lists them
130   cancelled (Ctrl+C)
====  ========================================================================
"""
_SETTINGS_NAMES = ("EXIT_ANNOTATE", "EXIT_BAD_INPUT", "EXIT_CANCELLED", "EXIT_INTERNAL", "EXIT_KEYFRAMES_MISSING",
                   "EXIT_OK", "EXIT_OUTPUT_BUSY", "BatchError", "Outcome", "Settings", "parse_frames")


def __getattr__(name):
    # Loaded on first use, so that ``python -m runner.many`` can start before the repository
    # is loaded as ``keypose`` (nothing here may import upwards at import time).
    if name in _SETTINGS_NAMES:
        from . import settings
        return getattr(settings, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
