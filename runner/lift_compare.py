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


def taylor_per_frame(result: dict, analysis, annotations, truth: dict, *, solver: str, fps: float,
                     finish=None) -> dict:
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
    finish : callable, optional
        ``finish(arrays) -> arrays``: what the run did after the 3D stage (the world stage's
        refinement with the contact feet held), so both lifts are scored at the same point.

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
    if finish is not None:
        old = finish(old)
    cam = np.asarray(truth["joints_cam"])
    out = {TAYLOR_REFINED: np.nanmean(metrics.pa_mpjpe(old["joints_3d"], cam), axis=1)}
    if "initial_joints_3d" in old:
        out[TAYLOR_INTERPOLATION] = np.nanmean(metrics.pa_mpjpe(old["initial_joints_3d"], cam), axis=1)
    return out


def cached_taylor_per_frame(cache_path, result_path, result: dict, analysis, annotations, truth: dict, *,
                            solver: str, fps: float, finish=None, finish_key: str = "") -> dict:
    """:func:`taylor_per_frame`, kept in ``cache_path`` (npz) keyed by the result file's and the
    truth's bytes, so that an unchanged re-run does not reconstruct again."""
    import hashlib
    import io
    from pathlib import Path
    from ..engine.fileio import atomic_write_bytes
    h = hashlib.sha1(Path(result_path).read_bytes())
    h.update(np.ascontiguousarray(truth["joints_cam"], np.float64).tobytes())
    h.update(f"{solver} {fps} {finish_key}".encode())
    key = h.hexdigest()
    cache_path = Path(cache_path)
    try:
        with np.load(cache_path, allow_pickle=False) as old:
            if str(old["key"]) == key:
                return {name: old[f"s{i}"] for i, name in enumerate(old["names"])}
    except (OSError, KeyError, ValueError):
        pass                                  # no cache yet, or an unreadable one: recompute
    out = taylor_per_frame(result, analysis, annotations, truth, solver=solver, fps=fps, finish=finish)
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), names=np.array(list(out)), **{f"s{i}": v for i, v in enumerate(out.values())})
    cache_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(cache_path, buf.getvalue())
    return out


def plot_groups(per_frame: dict) -> list:
    """The report's per-frame plots: ``[(title, [(label, (N,)), ...]), ...]``.

    With the old lift's series: one plot of the refined result and one of the keyframe
    interpolation, each the MAP lift (new) beside Taylor's (old); otherwise one plot of all.
    """
    if TAYLOR_REFINED not in per_frame:
        return [("PA-MPJPE per frame", list(per_frame.items()))]
    groups = [("PA-MPJPE per frame, refined",
               [("MAP lift (new)", per_frame.get("refined")), ("Taylor lift (old)", per_frame[TAYLOR_REFINED])])]
    if TAYLOR_INTERPOLATION in per_frame and "keyframe interpolation only" in per_frame:
        groups.append(("PA-MPJPE per frame, keyframe interpolation only",
                       [("MAP lift (new)", per_frame["keyframe interpolation only"]),
                        ("Taylor lift (old)", per_frame[TAYLOR_INTERPOLATION])]))
    return [(t, [(k, v) for k, v in series if v is not None]) for t, series in groups]
