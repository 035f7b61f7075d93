"""Limb lengths and confidence: the keyframe's apparent limb ratios enforced, each joint's confidence."""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..skeleton import LINKS
from .params import AGREE, LIMB_TOLERANCE


def enforce_limb_ratios(joints: np.ndarray, target: np.ndarray, confidence: np.ndarray,
                        tolerance: Optional[float] = None, iterations: int = 10) -> np.ndarray:
    """Pull every link's apparent length into ``target * [1 - tolerance, 1 + tolerance]``.

    Parameters
    ----------
    joints : ndarray of shape (J, 2)
        NaN where missing (links touching them are left alone).
    target : ndarray of shape (L,)
        Wanted apparent length of each link, px (NaN = no constraint): the keyframe's, scaled
        by the keyframe-to-frame alignment.
    confidence : ndarray of shape (J,)
        In [0, 1]; a joint moves in proportion to its doubt ``1 - confidence`` relative to
        the other end's.
    tolerance : float, optional
        Relative slack (default :data:`LIMB_TOLERANCE`): foreshortening changes a little
        between a keyframe and its frames.
    iterations : int
        Gauss-Seidel passes over the links (parents first).

    Returns
    -------
    ndarray of shape (J, 2)
    """
    tolerance = LIMB_TOLERANCE if tolerance is None else float(tolerance)
    x = np.array(joints, float)
    target = np.asarray(target, float)
    with np.errstate(invalid="ignore"):
        length = np.linalg.norm(x[LINKS[:, 1]] - x[LINKS[:, 0]], axis=1)
        out = (length < target * (1 - tolerance)) | (length > target * (1 + tolerance))
    if not out.any():
        return x  # the common case: every link already within its band
    doubt = 1.0 - np.clip(np.asarray(confidence, float), 0.0, 1.0) + 1e-3
    for _ in range(iterations):
        moved = False
        for li, (p, c) in enumerate(LINKS):
            t = target[li]
            if not (np.isfinite(t) and t > 0 and np.isfinite(x[p]).all() and np.isfinite(x[c]).all()):
                continue
            v = x[c] - x[p]
            length = float(np.hypot(*v))
            want = float(np.clip(length, t * (1 - tolerance), t * (1 + tolerance)))
            if abs(want - length) < 1e-6 or length < 1e-9:
                continue
            corr = (length - want) * v / length      # shorten by corr (or lengthen if negative)
            share_c = doubt[c] / (doubt[p] + doubt[c])
            x[c] -= share_c * corr
            x[p] += (1 - share_c) * corr
            moved = True
        if not moved:
            break
    return x


def joint_confidence(share: np.ndarray, score: np.ndarray, disagreement: np.ndarray,
                     height: float) -> np.ndarray:
    """Confidence per joint in (0, 1].

    ``0.5 * share + 0.5 * max(score, 0)`` (edge evidence and appearance evidence count alike),
    times ``exp(-(disagreement / (AGREE * height))^2 / 2)``: transfer and refinement that
    disagree by ``AGREE`` of the height cost 40% of the confidence.  A floor of 0.01 keeps
    every present joint distinguishable from a missing one (confidence 0).
    """
    base = 0.5 * np.clip(share, 0, 1) + 0.5 * np.clip(score, 0, 1)
    agree = np.exp(-0.5 * (np.asarray(disagreement, float) / (AGREE * height)) ** 2)
    return np.clip(base * agree, 0.01, 1.0)
