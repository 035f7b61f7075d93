"""The old lift beside the new one in the report: while both exist, a run with a truth and the
MAP lift (``lift="map"``) also reconstructs the same 2D joints with Taylor's rule (the paper's
key poses, Bayesian with the click noise) and scores both frame by frame.

Only a run with a truth pays for it (a second 3D stage: seconds); the result file holds the
MAP lift's reconstruction alone.
"""
from __future__ import annotations

import numpy as np

TAYLOR_REFINED = "refined, Taylor lift (old)"
TAYLOR_INTERPOLATION = "keyframe interpolation only, Taylor lift (old)"


def taylor_per_frame(result: dict, analysis, annotations, truth: dict, *, solver: str, fps: float) -> dict:
    """Per-frame PA-MPJPE (mm) of Taylor's key poses on the run's own 2D joints.

    Parameters
    ----------
    result : dict
        The run's result arrays: ``joints_2d (N, J, 2)`` and ``confidence (N, J)``.
    analysis : engine.analyse.result.Analysis
        Its ``upper`` and ``lower`` keyframe sets.
    annotations : engine.annotations.Annotations
        In the run's frame numbering (what the reconstruction used).
    truth : dict
        The scene truth, cut to the run's frames (``joints_cam (N, J, 3)``).
    solver : str
        The run's refinement solver.
    fps : float

    Returns
    -------
    dict
        ``{TAYLOR_REFINED: (N,), TAYLOR_INTERPOLATION: (N,)}`` in mm (the second only when the
        reconstruction kept its initial estimate).
    """
    from ..engine import metrics
    from ..engine.reconstruct import reconstruct
    old = reconstruct(np.asarray(result["joints_2d"]), np.asarray(result["confidence"]),
                      {"upper": analysis.upper, "lower": analysis.lower}, annotations, solver=solver, fps=fps,
                      lift="taylor")
    cam = np.asarray(truth["joints_cam"])
    out = {TAYLOR_REFINED: np.nanmean(metrics.pa_mpjpe(old["joints_3d"], cam), axis=1)}
    if "initial_joints_3d" in old:
        out[TAYLOR_INTERPOLATION] = np.nanmean(metrics.pa_mpjpe(old["initial_joints_3d"], cam), axis=1)
    return out
