"""Edge-element matching: a frame's elements in one k-d tree, each joint's robust translation."""
from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import apply_affine
from ..skeleton import J
from .model import KeyframeModel
from .params import CONVERGED, ICP_ITERATIONS, MATCH_DISTANCE, _COS_MAX_ANGLE, _K_NEIGHBOURS, _LABEL_GAP


class FrameEdgels:
    """A frame's edge elements indexed for repeated correspondence queries.

    One k-d tree over ``(x, y, label * gap)`` serves every query of the frame: neighbours
    within reach always share the query's colour region; the orientation test is applied to
    the few nearest.

    Parameters
    ----------
    edgels : object with ``points (M, 2)``, ``tangents (M, 2)``, ``labels (M,)``
    """

    def __init__(self, edgels):
        self.points = np.asarray(edgels.points, float).reshape(-1, 2)
        self.tangents = np.asarray(edgels.tangents, float).reshape(-1, 2)
        labels = np.asarray(edgels.labels).astype(np.float64).reshape(-1)
        self.tree = (cKDTree(np.column_stack([self.points, labels * _LABEL_GAP]))
                     if self.points.shape[0] else None)

    def match(self, points, tangents, labels, max_distance: float):
        """Nearest frame edge element of the same label within 45 degrees and ``max_distance``.

        Parameters
        ----------
        points, tangents : ndarrays of shape (P, 2)
        labels : ndarray of shape (P,)
        max_distance : float
            px

        Returns
        -------
        index : ndarray of shape (P,), int
            Into this frame's edge elements, -1 where unmatched.
        """
        n = points.shape[0]
        if self.tree is None or n == 0:
            return np.full(n, -1, np.int64)
        q = np.column_stack([points, np.asarray(labels, float) * _LABEL_GAP])
        k = min(_K_NEIGHBOURS, self.points.shape[0])
        dist, idx = self.tree.query(q, k=k, distance_upper_bound=max_distance)
        dist, idx = dist.reshape(n, k), idx.reshape(n, k)
        found = np.isfinite(dist)
        safe = np.where(found, idx, 0)
        cos = np.einsum("pkc,pc->pk", self.tangents[safe], tangents)
        ok = found & (cos >= _COS_MAX_ANGLE)
        first = np.argmax(ok, axis=1)          # neighbours come sorted by distance
        return np.where(ok.any(axis=1), safe[np.arange(n), first], -1)


def _weighted_median(values: np.ndarray, weights: np.ndarray, groups: np.ndarray, n: int) -> np.ndarray:
    """Weighted median of ``values (P,)`` within each of ``n`` groups; 0 for empty groups."""
    out = np.zeros(n)
    if values.size == 0:
        return out
    order = np.lexsort((values, groups))
    v, w, g = values[order], weights[order], groups[order]
    total = np.bincount(g, weights=w, minlength=n)
    csum = np.cumsum(w)
    base = csum - w - np.concatenate([[0.0], np.cumsum(total)[:-1]])[g]   # weight before, in-group
    # key = group + in-group cumulative share rises monotonically along the sorted order, so
    # one searchsorted finds every group's half-weight point.
    key = g + (base + w) / np.maximum(total[g], 1e-300)
    k = np.searchsorted(key, np.arange(n) + 0.5, side="left")
    has = total > 0
    out[has] = v[np.minimum(k[has], v.size - 1)]
    return out


def estimate_translations(model: KeyframeModel, A: np.ndarray, frame: FrameEdgels, joint_ids,
                          height: float, iterations: Optional[int] = None):
    """Per-joint translation from keyframe-to-frame edge correspondences.

    Parameters
    ----------
    model : KeyframeModel
    A : ndarray of shape (2, 3)
        Keyframe -> frame similarity (:func:`align_head_feet`).
    frame : FrameEdgels
    joint_ids : array_like of shape (n,), int
        Joints to transfer.
    height : float
        Subject's height in the frame, px.
    iterations : int, optional
        Re-matching rounds after the start (default :data:`ICP_ITERATIONS`).

    Returns
    -------
    shift : ndarray of shape (n, 2)
        Translation to add to the aligned keyframe joints, px (0 where no evidence).
    share : ndarray of shape (n,)
        Weighted share of the neighbourhood's edge elements with an inlying correspondence.

    Notes
    -----
    A nearest-neighbour correspondence only measures the shift across an edge (the aperture
    problem), so after a weighted-median start the shift is solved point-to-line: it minimises
    ``sum w (n . (t - d))^2 + eps |t - d|^2`` with ``n`` the frame edge normal and ``d`` the
    correspondence's displacement.  Tukey weights on the point-to-line residual (scale from
    its median absolute deviation) discard wrong matches.
    """
    iterations = int(ICP_ITERATIONS if iterations is None else iterations)
    joint_ids = np.asarray(joint_ids, np.int64)
    n = joint_ids.size
    shift = np.zeros((n, 2))
    share = np.zeros(n)
    local = np.full(J, -1, np.int64)
    local[joint_ids] = np.arange(n)
    sel = local[model.pair_joint] >= 0
    g = local[model.pair_joint[sel]]
    e = model.pair_edgel[sel]
    w0 = model.pair_weight[sel]
    if e.size == 0:
        return shift, share
    pts = apply_affine(A, model.points[e])
    tan = model.tangents[e] @ A[:, :2].T
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
    lab = model.labels[e]
    reach = MATCH_DISTANCE * height
    floor = 0.004 * height + 0.5  # residual scale floor: ~1 px at this module's usual sizes
    totals = np.bincount(g, weights=w0, minlength=n)

    for it in range(iterations + 1):
        q = pts + shift[g]
        idx = frame.match(q, tan, lab, reach)
        ok = idx >= 0
        if not ok.any():
            break
        gi, wi = g[ok], w0[ok]
        d = frame.points[idx[ok]] - q[ok]                                  # (P', 2)
        if it == 0:
            shift = shift + np.column_stack([_weighted_median(d[:, 0], wi, gi, n),
                                             _weighted_median(d[:, 1], wi, gi, n)])
            continue
        nrm = frame.tangents[idx[ok]][:, ::-1] * np.array([-1.0, 1.0])     # unit normals
        r = (nrm * d).sum(1)
        scale = np.maximum(1.4826 * _weighted_median(np.abs(r), wi, gi, n), floor)
        u = r / (4.685 * scale[gi])
        wt = wi * np.where(np.abs(u) < 1, (1 - u ** 2) ** 2, 0.0)
        eps = 0.05  # small point-to-point term keeps the system solvable along parallel edges
        nn = nrm[:, :, None] * nrm[:, None, :] + eps * np.eye(2)[None]      # (P', 2, 2)
        Msum = np.zeros((n, 2, 2))
        bsum = np.zeros((n, 2))
        np.add.at(Msum, gi, wt[:, None, None] * nn)
        np.add.at(bsum, gi, wt[:, None] * np.einsum("pab,pb->pa", nn, d))
        good = totals > 0
        # A joint with no weighted evidence this round (no matches, or all rejected) has
        # Msum = bsum = 0: the ridge makes its step exactly 0 instead of a singular solve.
        Msum += 1e-9 * np.eye(2)[None]
        step = np.linalg.solve(Msum, bsum[..., None])[..., 0]
        shift = shift + step
        inlier = np.zeros(n)
        np.add.at(inlier, gi, wi * (np.abs(u) < 1))
        share = np.where(good, inlier / np.maximum(totals, 1e-12), 0.0)
        if np.abs(step).max() < CONVERGED:
            break  # every joint has settled (a tenth of a pixel at the usual sizes)
    return shift, np.clip(share, 0.0, 1.0)
