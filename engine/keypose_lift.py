"""The MAP lift as :func:`engine.reconstruct.reconstruct` calls it: prior loading, fallback, report.

Kept apart from :mod:`engine.reconstruct` so that its hook is one call.
"""
from __future__ import annotations

import warnings

import numpy as np

from . import EngineError
from .keypose_map import map_lift
from .lift import lift
from .prior import model


def lift_map(x, depth, lengths, noise, frames, prior=None):
    """Key poses by the MAP lift, or by Taylor's rule when the prior cannot be had.

    Parameters
    ----------
    x : ndarray of shape (K, J, 2)
        Clicks, pixels centred on the image.
    depth : ndarray of shape (K, L)
    lengths : ndarray of shape (L,)
    noise : ndarray of shape (K,)
        Click noise, pixels (0 where the clicks are exact: a pixel's tenth is used).
    frames : ndarray of shape (K,)
    prior : path-like or PosePrior, optional

    Returns
    -------
    joints_3d : ndarray of shape (K, J, 3)
    s : ndarray of shape (K,)
    lengths : ndarray of shape (L,)
        The person's lengths as solved (the input's when falling back).
    info : dict
        Extra result arrays: ``lift_method`` ("map" or "taylor"), ``check_flags`` (K', str:
        "frame link" of the person's flags the prior strongly contradicts; the flag was
        kept), and ``lift_warning`` when the prior could not be loaded.
    """
    try:
        pp = prior if isinstance(prior, model.PosePrior) else model.load(prior)
    except EngineError as exc:
        message = f"{exc}; key poses lifted by Taylor's rule instead"
        warnings.warn(message, RuntimeWarning, stacklevel=3)
        joints, s = lift(x, depth, lengths, frames=frames, noise_px=noise)
        return joints, s, lengths, {"lift_method": np.array("taylor"), "lift_warning": np.array(message)}
    noise = np.maximum(np.asarray(noise, np.float64), 0.1)
    joints, s, solved, check = map_lift(x, depth, lengths, noise, pp, frames=frames)
    return joints, s, solved, {"lift_method": np.array("map"),
                               "check_flags": np.array([f"{f} {name}" for f, name in check], dtype=str)}
