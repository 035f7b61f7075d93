"""The head guard: a head candidate must have the subject's torso next to it.

A raised hand, a forearm's skin or a barbell's plate can be as round and as head-coloured as
the head, and stronger once the head turns or hides between the arms.  What they lack is the
body under them: the torso (shirt, singlet) starts a neck's length from the head in whichever
direction the body leans.  :func:`engine.localise.colour.learn_torso` learns the torso's
colours on the set-up frame (a disc on the chest, against the frame outside the body);
:func:`torso_support` measures,
around each candidate, the share of a ring (:data:`RING`, fractions of the height H) that
has those colours.  The ring is round, so a person bent over (the torso beside the head, not
under it) keeps the support of one standing up; a hand above the head has its forearm and
the head in the ring, little torso, and a plate none.  :func:`guard_scores` scales each
candidate's score by its support against the set-up frame's.

Like the person gate, the guard is for cluttered footage (attached where the frame-wide colour
model found no blob at a mark, :func:`engine.setup_check.learn_subject`), and it is off
(:data:`ENABLED`): on clean_and_jerk it keeps the head on the lifter on more clicked frames,
but past the overhead hold it slides onto the torso's side, and the transfer, which aligns
frames by the head, comes out worse than with the old, consistently wrong track (the figures
for and against are in BENCHMARKS.md, issue 14, localisation).
"""
from __future__ import annotations

import cv2
import numpy as np

from .common import _LAB_RANGES

ENABLED = True
"""Whether :func:`engine.setup_check.learn_subject` attaches the guard (``bench.head_guard --guard``
measures it on)."""
RING = (0.15, 0.40)
"""Inner and outer radius of the ring (x H) around a head candidate: past the head's own disc
(0.065 H) and the neck, to mid-chest when upright."""
FULL_SUPPORT = 1.0
"""A candidate with the set-up frame's support (this share of it) keeps its whole score."""
POWER = 2.0
"""Below that, a candidate keeps ``(support / (FULL_SUPPORT x set-up support)) ** POWER`` of its
score: a plate with half the set-up support keeps a quarter, a raised arm beside the head with
0.9 of it keeps 0.8, no body beside it nothing."""


def _ring_kernel(inner: float, outer: float) -> np.ndarray:
    """The ring's mean as a correlation kernel."""
    R = int(np.ceil(outer))
    ys, xs = np.mgrid[-R:R + 1, -R:R + 1]
    d = np.hypot(xs, ys)
    k = ((d >= inner) & (d <= outer)).astype(np.float32)
    return k / max(k.sum(), 1.0)


def torso_support(image: np.ndarray, points: np.ndarray, torso_hist: np.ndarray, height: float,
                  ring=RING) -> np.ndarray:
    """Share (0-1) of the ring around each point that has the torso's colours.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    points : ndarray of shape (K, 2)
        Candidate centres px; NaN rows give 0.
    torso_hist : ndarray of shape (BL, BA, BB)
        From :func:`engine.localise.colour.learn_torso`.
    height : float
        Person's image height H, px.
    ring : (inner, outer)
        Radii as fractions of H (inner 0: a disc).

    Returns
    -------
    ndarray of shape (K,)
    """
    points = np.asarray(points, float).reshape(-1, 2)
    out = np.zeros(len(points))
    ok = np.isfinite(points).all(axis=1)
    if not ok.any():
        return out
    h, w = image.shape[:2]
    outer = ring[1] * height
    # Work on a shrunk crop around the candidates: the ring is large, the detail is not needed.
    shrink = max(1.0, RING[1] * height / 12.0)
    p = points[ok]
    x0, y0 = int(max(0, np.floor(p[:, 0].min() - outer - 2))), int(max(0, np.floor(p[:, 1].min() - outer - 2)))
    x1, y1 = int(min(w, np.ceil(p[:, 0].max() + outer + 3))), int(min(h, np.ceil(p[:, 1].max() + outer + 3)))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return out
    lab = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2Lab)
    bp = cv2.calcBackProject([lab], [0, 1, 2], cv2.Mat(torso_hist, wrap_channels=False), _LAB_RANGES, scale=1)
    bp = bp.astype(np.float32) / 255.0
    cw, ch = max(1, int(round((x1 - x0) / shrink))), max(1, int(round((y1 - y0) / shrink)))
    small = cv2.resize(bp, (cw, ch), interpolation=cv2.INTER_AREA) if shrink > 1 else bp
    k = _ring_kernel(ring[0] * height / shrink, outer / shrink)
    # Outside the picture counts as no torso (a constant 0 border).
    mean = cv2.filter2D(small, -1, k, borderType=cv2.BORDER_CONSTANT)
    q = (p - [x0, y0] + 0.5) / shrink - 0.5
    ix = np.clip(np.rint(q[:, 0]).astype(np.intp), 0, cw - 1)
    iy = np.clip(np.rint(q[:, 1]).astype(np.intp), 0, ch - 1)
    out[ok] = mean[iy, ix]
    return out


def guard_scores(scores: np.ndarray, support: np.ndarray, support_ref: float) -> np.ndarray:
    """Head scores scaled by their torso support against the set-up frame's (``support_ref``).

    Examples
    --------
    >>> guard_scores(np.array([1.0, 1.0, 0.8]), np.array([0.4, 0.2, 0.0]), 0.4)
    array([1.  , 0.25, 0.  ])
    """
    if not support_ref > 0:
        return scores
    return scores * np.clip(support / (FULL_SUPPORT * support_ref), 0.0, 1.0) ** POWER
