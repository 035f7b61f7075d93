"""Refinement with outlier rejection (sections 6.2 and 7): jumps out first, then the fit's own outliers."""
from __future__ import annotations

import time

import numpy as np

from .. import EngineError
from ..lift import check_lengths
from .common import (DEFAULT_FPS, MODEL_ERROR, OUTLIER_Z, _check, detect_jumps, fit_placement, noise_level,
                     person_height)
from .lsq import solve_lsq
from .paper import solve_paper


def reprojection_outliers(joints_3d, scale, joints_2d, confidence, sigma_px) -> np.ndarray:
    """(N, J) bool: 2D joints the fitted skeleton cannot reach, beyond OUTLIER_Z noise levels.

    The scale of the residuals is the larger of ``sigma_px`` and their own robust spread
    (median Rayleigh radius), so a fit that is systematically loose does not flag everything.
    """
    r = np.linalg.norm(scale[:, None, None] * joints_3d[..., :2] - joints_2d, axis=-1)
    valid = confidence > 0
    spread = np.median(r[valid]) / 1.1774 if valid.any() else 0.0
    return valid & (r > OUTLIER_Z * max(sigma_px, spread))


def refine(initial, joints_2d, confidence, lengths, solver="lsq", fps=None, progress=None, extra_terms=()):
    """Fit the smooth estimate to the 2D joints with outlier rejection (sections 6.2 and 7).

    Parameters
    ----------
    initial : ndarray of shape (N, J, 3)
    joints_2d : ndarray of shape (N, J, 2)
        Centred pixels.
    confidence : ndarray of shape (N, J)
    lengths : ndarray of shape (L,)
    solver : {"lsq", "paper"}
    fps : float, optional
    progress : callable, optional
    extra_terms : sequence of :class:`engine.refine.terms.Term`
        lsq only: residual blocks added to the default ones (a pose prior, foot contact).

    Returns
    -------
    dict
        ``joints_3d (N, J, 3)``, ``scale (N,)``, ``outlier (N, J) bool`` (2D joints treated as
        missing), ``sigma_px``, ``seconds``, ``iterations``.
    """
    if solver not in ("lsq", "paper"):
        raise EngineError(f"unknown solver {solver!r}; choose 'lsq' or 'paper'")
    t0 = time.perf_counter()
    x3, x2, conf = _check(initial, joints_2d, confidence)
    lengths = check_lengths(lengths)
    fps = DEFAULT_FPS if fps is None else float(fps)
    s0, _, _ = fit_placement(x3, x2, conf)
    height_px = person_height(lengths) * float(np.median(s0))
    sigma = noise_level(x2, conf, height_px)
    # Outliers are judged against the model's own error as well as the noise.
    sigma_out = max(sigma, MODEL_ERROR * height_px)
    outlier = detect_jumps(x2, conf, fps, sigma_out)
    use = np.where(outlier, 0.0, conf)
    if solver == "paper":
        joints, scale, iters = solve_paper(x3, x2, use, lengths, fps=fps, progress=progress)
    else:
        joints, scale, info = solve_lsq(x3, x2, use, lengths, fps=fps, sigma_px=sigma, progress=progress,
                                        extra_terms=extra_terms)
        iters = info["iterations"]
        more = reprojection_outliers(joints, scale, x2, use, sigma_out)
        if more.any():
            outlier |= more
            use = np.where(outlier, 0.0, conf)
            # Re-solve only the windows that lost a joint: the others see the same data and
            # would start where they ended.
            again, s2, info = solve_lsq(x3, x2, use, lengths, fps=fps, sigma_px=sigma, start=joints,
                                        only=more.any(axis=1), progress=progress, extra_terms=extra_terms)
            joints = np.where(info["solved"][:, None, None], again, joints)
            scale = np.where(info["solved"], s2, scale)
            iters += info["iterations"]
    return {"joints_3d": joints, "scale": scale, "outlier": outlier, "sigma_px": sigma,
            "seconds": time.perf_counter() - t0, "iterations": iters}
