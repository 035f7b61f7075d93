"""Stage 6: the 2D joints of every frame from the annotated keyframes (paper section 5).

Each frame borrows its upper-body joints (:data:`skeleton.UPPER_BODY`) from the upper-body
keyframe assigned to it and its lower-body joints from the lower-body one.  For one keyframe
``k`` and frame ``t`` (Sullivan & Carlsson, ECCV 2002, as the paper uses it):

1. *Alignment*: the similarity taking keyframe head and mid-feet onto the frame's
   (:func:`align_head_feet`); the keyframe's joints and edge elements move with it.
2. *Transfer*: each joint's neighbourhood of keyframe edge elements (within
   ``RADIUS * height``, Gaussian-weighted, weighted toward the links meeting at the joint and
   toward the joint's own body part) is matched to the frame's edge elements of the same colour
   region whose orientation differs by less than 45 degrees.  The joint's translation is the
   robust (Tukey-weighted, point-to-line) least-squares shift of those correspondences,
   re-matched a few times, started from their weighted median (:func:`estimate_translations`).
3. *Refinement*: normalised cross-correlation (``cv2.TM_CCOEFF_NORMED``) of the aligned keyframe
   patch around the joint in a small window of the frame (:func:`refine_ncc`), then the
   keyframe's apparent limb lengths, scaled by the alignment, are enforced within a tolerance,
   low-confidence joints moving most (:func:`enforce_limb_ratios`).
4. *Confidence* in [0, 1]: share of the neighbourhood matched, correlation score, agreement
   of transfer and refinement (:func:`joint_confidence`).

Beyond the paper, :func:`transfer` also transfers each part from the next nearest keyframe in
the part's distance matrix C, the one frames are assigned by (:data:`KEYFRAMES_PER_FRAME`, :func:`candidate_keyframes`) and
averages it in with weight ``exp(-(d - d_assigned) / beta)``: the click errors of two similar
keyframes are independent, so the mean halves their variance, which matters most for joints
nobody can see (marked by guess).  ``keyframes_per_frame=1`` is the paper exactly.

Missing joints.  ``joints_2d`` is NaN exactly where ``confidence`` is 0, and a joint is missing
when its (assigned) keyframe has no annotation for it (or the annotation lies outside the
keyframe image), when the keyframe is not annotated at all, when it lands outside the frame,
or when the analysis flagged the frame (decode failure, subject lost, no subject colour).
Other joints always get a finite position and a confidence > 0.

The matching uses one k-d tree per frame over (x, y, label) rather than
:func:`engine.edgels.match_edgels` (one tree per label per call), because the transfer
re-matches every joint's neighbourhood several times against the same frame.

All lengths are fractions of the subject's image height ``H`` (head centre to the midpoint of
the feet in the frame), so nothing depends on resolution or on a particular clip.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np
from scipy.spatial import cKDTree

from . import EngineError
from .geometry import apply_affine, segment_similarity
from .progress import report
from .skeleton import J, LINKS, LOWER_BODY, UPPER_BODY, L

# -- parameters, as fractions of H (head-to-feet height in the frame) unless said otherwise ----
RADIUS = 0.10
"""Neighbourhood of a joint: about half a forearm (0.146 of standing height, Winter 2009)."""
MATCH_DISTANCE = 0.08
"""Farthest an edge element's correspondence may be (after the joint's current shift)."""
MAX_ANGLE_DEG = 45.0
"""Largest orientation difference of corresponding edge elements (paper section 4.1)."""
OTHER_LINK_WEIGHT = 0.25
"""Weight of a nearby edge element that belongs to a link not meeting at the joint."""
OTHER_PART_WEIGHT = 0.25
"""Weight of an edge element of the other body part (its pose comes from another keyframe)."""
ICP_ITERATIONS = 2
"""Re-matching rounds after the weighted-median start (more changed nothing measurable)."""
CONVERGED = 0.1
"""Re-matching stops once no joint's shift changes by more than this (px)."""
PATCH = 0.035
"""Half-size of the appearance patch around a joint."""
SEARCH = 0.035
"""Half-size of the window the patch is searched in (beyond the transferred position)."""
NCC_ACCEPT = 0.5
"""Correlation at which the refined position is trusted over the transferred one."""
NCC_GAIN = 0.05
"""Least gain of the correlation peak over the transferred position for the patch to move it."""
NCC_TIE = 0.02
"""Correlations closer than this to the peak are treated as equally good (image noise)."""
LIMB_TOLERANCE = 0.15
"""Relative change of a link's apparent length accepted before it is pulled back."""
AGREE = 0.04
"""Transfer/refinement disagreement at which confidence falls to exp(-1/2)."""
MIN_HEIGHT_PX = 8.0
"""Below this head-to-feet height the subject cannot be transferred (a lost frame)."""

KEYFRAMES_PER_FRAME = 2
"""Keyframes combined per frame and body part: the assigned one and the next nearest in C.
1 is the paper's method exactly; more average out the annotation errors of similar keyframes."""
PRIOR_MIN = 0.05
"""A further keyframe whose prior weight ``exp(-(d - d_assigned) / beta)`` is below this is skipped."""

METHODS = ("copy", "transfer", "full")
"""``copy``: aligned keyframe joints; ``transfer``: plus edge translation; ``full``: plus refinement."""

_COS_MAX_ANGLE = np.cos(np.deg2rad(MAX_ANGLE_DEG))
_LABEL_GAP = 1.0e6  # label axis spacing in the k-d tree: no cross-label neighbour within reach
_K_NEIGHBOURS = 6

# Links meeting at each joint: (J, L) bool.
_INCIDENT = np.zeros((J, L), bool)
_INCIDENT[LINKS[:, 0], np.arange(L)] = True
_INCIDENT[LINKS[:, 1], np.arange(L)] = True
_PART_OF_JOINT = np.zeros(J, np.int64)
_PART_OF_JOINT[LOWER_BODY] = 1


# ----------------------------------------------------------------------------- alignment
def align_head_feet(head_a, feet_a, head_b, feet_b) -> Optional[np.ndarray]:
    """Similarity taking image A's head and mid-feet onto image B's.

    Parameters
    ----------
    head_a, head_b : array_like of shape (2,)
    feet_a, feet_b : array_like of shape (2, 2)
        Left and right foot; only their midpoint is used, so a swap does not matter.

    Returns
    -------
    A : ndarray of shape (2, 3) or None
        ``x_b = A[:, :2] @ x_a + A[:, 2]``; None when either head-feet segment is degenerate
        or not finite.
    """
    a0, b0 = np.asarray(head_a, float), np.asarray(head_b, float)
    a1, b1 = np.asarray(feet_a, float).mean(axis=0), np.asarray(feet_b, float).mean(axis=0)
    va, vb = a1 - a0, b1 - b0
    if not (np.isfinite(va).all() and np.isfinite(vb).all()):
        return None
    if np.hypot(*va) < MIN_HEIGHT_PX or np.hypot(*vb) < MIN_HEIGHT_PX:
        return None
    return segment_similarity(a0, a1, b0, b1)


def _scale(A: np.ndarray) -> float:
    return float(np.sqrt(abs(np.linalg.det(A[:, :2]))))


def body_height(head, feet) -> float:
    """Head-to-mid-feet distance in px (NaN if not finite)."""
    return float(np.hypot(*(np.asarray(feet, float).mean(axis=0) - np.asarray(head, float))))


# ----------------------------------------------------------------------------- keyframe model
def nearest_link(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Index of the link segment nearest to each point; -1 if no link has both ends.

    Parameters
    ----------
    points : ndarray of shape (M, 2)
    joints : ndarray of shape (J, 2), NaN where missing

    Returns
    -------
    ndarray of shape (M,), int
    """
    p, c = joints[LINKS[:, 0]], joints[LINKS[:, 1]]          # (L, 2)
    ok = np.isfinite(p).all(1) & np.isfinite(c).all(1)
    if points.shape[0] == 0 or not ok.any():
        return np.full(points.shape[0], -1, np.int64)
    p, c = p[ok], c[ok]
    seg = c - p
    denom = np.maximum((seg ** 2).sum(1), 1e-9)
    rel = points[:, None, :] - p[None]                        # (M, L', 2)
    u = np.clip((rel * seg[None]).sum(2) / denom[None], 0.0, 1.0)
    d2 = ((rel - u[..., None] * seg[None]) ** 2).sum(2)
    return np.flatnonzero(ok)[np.argmin(d2, axis=1)]


@dataclass
class KeyframeModel:
    """What the transfer needs of one annotated keyframe, kept in memory (keyframes are few).

    Attributes
    ----------
    frame : int
    joints : ndarray of shape (J, 2)
        Annotated joints, NaN where not marked or outside the keyframe image.
    head : ndarray of shape (2,)
    feet : ndarray of shape (2, 2)
    points, tangents : ndarrays of shape (M, 2)
        Edge elements of the keyframe, image px and unit tangents.
    labels, part : ndarrays of shape (M,), int
        Colour region and body part (0 upper, 1 lower) of each edge element.
    pair_joint, pair_edgel : ndarrays of shape (P,), int
        Neighbourhood pairs: edge element ``pair_edgel`` belongs to joint ``pair_joint``'s
        neighbourhood with weight ``pair_weight (P,)``.
    pair_weight : ndarray of shape (P,), float
    crop : ndarray of shape (h, w, 3), uint8
        Keyframe pixels around the subject (for the appearance patches).
    crop_origin : ndarray of shape (2,)
        Image position of ``crop[0, 0]``.
    height : float
        Head-to-feet height of the keyframe in px.
    """
    frame: int
    joints: np.ndarray
    head: np.ndarray
    feet: np.ndarray
    points: np.ndarray
    tangents: np.ndarray
    labels: np.ndarray
    part: np.ndarray
    pair_joint: np.ndarray = field(repr=False, default=None)
    pair_edgel: np.ndarray = field(repr=False, default=None)
    pair_weight: np.ndarray = field(repr=False, default=None)
    crop: np.ndarray = field(repr=False, default=None)
    crop_origin: np.ndarray = field(repr=False, default=None)
    height: float = float("nan")


def keyframe_model(frame: int, image: np.ndarray, edgels, joints: np.ndarray, head, feet) -> KeyframeModel:
    """Prepare one annotated keyframe for transfer.

    Parameters
    ----------
    frame : int
        Keyframe index (for messages).
    image : ndarray of shape (H, W, 3), uint8
        The keyframe's pixels (BGR).
    edgels : object with ``points (M, 2)``, ``tangents (M, 2)``, ``labels (M,)``, ``part (M,)``
        The keyframe's edge elements (:class:`engine.edgels.Edgels`).
    joints : ndarray of shape (J, 2)
        Annotated joints, NaN where not marked.
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
        The keyframe's localisation.

    Returns
    -------
    KeyframeModel

    Raises
    ------
    EngineError
        When the keyframe's head/feet are unusable (naming the frame).
    """
    head = np.asarray(head, float).reshape(2)
    feet = np.asarray(feet, float).reshape(2, 2)
    height = body_height(head, feet)
    if not (np.isfinite(height) and height >= MIN_HEIGHT_PX):
        raise EngineError(f"keyframe {frame}: head/feet localisation unusable (height {height:.1f} px)")
    joints = np.array(joints, float).reshape(J, 2)
    h, w = image.shape[:2]
    outside = ~((joints[:, 0] >= 0) & (joints[:, 0] <= w - 1) & (joints[:, 1] >= 0) & (joints[:, 1] <= h - 1))
    joints[outside] = np.nan  # comparisons with NaN are False, so unmarked joints land here too

    points = np.asarray(edgels.points, float).reshape(-1, 2)
    tangents = np.asarray(edgels.tangents, float).reshape(-1, 2)
    labels = np.asarray(edgels.labels).astype(np.int64).reshape(-1)
    part = np.asarray(edgels.part).astype(np.int64).reshape(-1)
    link = nearest_link(points, joints)

    # Neighbourhood weights, computed once in keyframe pixels (the alignment is a similarity).
    radius = RADIUS * height
    d = np.linalg.norm(points[None, :, :] - joints[:, None, :], axis=2)          # (J, M), NaN rows
    with np.errstate(invalid="ignore"):
        near = d < radius
    w_geo = np.exp(-0.5 * (d / (0.5 * radius)) ** 2)
    w_link = np.where(link[None, :] >= 0,
                      np.where(_INCIDENT[:, np.maximum(link, 0)], 1.0, OTHER_LINK_WEIGHT), OTHER_LINK_WEIGHT)
    w_part = np.where(part[None, :] == _PART_OF_JOINT[:, None], 1.0, OTHER_PART_WEIGHT)
    pj, pe = np.nonzero(near)
    weight = (w_geo * w_link * w_part)[pj, pe]

    # Pixels around the subject only: the joints' box plus the patch margins.
    margin = 2.0 * (PATCH + SEARCH) * height + 4
    marks = np.vstack([joints[np.isfinite(joints).all(1)], head[None], feet])
    x0, y0 = np.floor(marks.min(0) - margin).astype(int)
    x1, y1 = np.ceil(marks.max(0) + margin).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    return KeyframeModel(frame=int(frame), joints=joints, head=head, feet=feet, points=points,
                         tangents=tangents, labels=labels, part=part, pair_joint=pj, pair_edgel=pe,
                         pair_weight=weight, crop=crop, crop_origin=np.array([x0, y0], float),
                         height=height)


# ----------------------------------------------------------------------------- matching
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


# ----------------------------------------------------------------------------- appearance
def refine_ncc(key_crop: np.ndarray, key_origin, A: np.ndarray, key_joints: np.ndarray,
               frame_image: np.ndarray, positions: np.ndarray, half: int, search: int):
    """Move joints to the best normalised cross-correlation of the keyframe's patch.

    Parameters
    ----------
    key_crop : ndarray of shape (h, w, C), uint8
        Keyframe pixels; ``key_origin (2,)`` is the image position of ``key_crop[0, 0]``.
    A : ndarray of shape (2, 3)
        Keyframe -> frame similarity; the patch is warped by it so scale and lean match.
    key_joints : ndarray of shape (n, 2)
        Keyframe joint positions (keyframe image px) the patches are centred on.
    frame_image : ndarray of shape (H, W, C), uint8
    positions : ndarray of shape (n, 2)
        Current estimates in the frame, the centres of the search windows.
    half, search : int
        Patch half-size and search half-size, px.

    Returns
    -------
    refined : ndarray of shape (n, 2)
        Sub-pixel position of the correlation peak (the input where it could not be computed).
    score : ndarray of shape (n,)
        Peak ``TM_CCOEFF_NORMED`` in [-1, 1]; 0 where not computed (non-finite input or a
        patch without texture).
    start : ndarray of shape (n,)
        The correlation at the input position (0 where not computed).
    """
    key_joints = np.asarray(key_joints, float).reshape(-1, 2)
    positions = np.asarray(positions, float).reshape(-1, 2)
    refined = positions.copy()
    score = np.zeros(positions.shape[0])
    start = np.zeros(positions.shape[0])
    half, search = int(max(half, 2)), int(max(search, 1))
    size = 2 * half + 1
    win = size + 2 * search
    Ainv = cv2.invertAffineTransform(A.astype(np.float64))
    origin = np.asarray(key_origin, float)
    for i in range(positions.shape[0]):
        if not (np.isfinite(key_joints[i]).all() and np.isfinite(positions[i]).all()):
            continue
        centre = apply_affine(A, key_joints[i])
        # template pixel (u, v) <- keyframe point Ainv (centre + (u, v) - half) - origin
        W = Ainv.copy()
        W[:, 2] = Ainv[:, :2] @ (centre - half) + Ainv[:, 2] - origin
        tmpl = cv2.warpAffine(key_crop, W, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
        if float(np.max(cv2.meanStdDev(tmpl)[1])) < 2.0:
            continue  # a flat patch correlates with anything: no evidence
        window = cv2.getRectSubPix(frame_image, (win, win), (float(positions[i, 0]), float(positions[i, 1])))
        res = cv2.matchTemplate(window, tmpl, cv2.TM_CCOEFF_NORMED)
        if not np.isfinite(res).all():
            res[~np.isfinite(res)] = -1.0
        # Of the positions scoring within NCC_TIE of the peak, the nearest to the current
        # estimate: along a straight edge the correlation is flat (the aperture problem again)
        # and the patch has no evidence to slide along it.
        near_peak = res >= float(res.max()) - NCC_TIE
        yy, xx = np.nonzero(near_peak)
        k = int(np.argmin((xx - search) ** 2 + (yy - search) ** 2))
        iy, ix = int(yy[k]), int(xx[k])
        dx, dy = _subpixel(res, ix, iy)
        refined[i] = positions[i] + (ix + dx - search, iy + dy - search)
        score[i] = float(res[iy, ix])
        start[i] = float(res[search, search])
    return refined, score, start


def _subpixel(res: np.ndarray, ix: int, iy: int):
    """Parabolic peak offset along x and y (0 at the window border)."""
    def vertex(a, b, c):
        den = a - 2 * b + c
        return 0.0 if den >= 0 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    h, w = res.shape
    dx = vertex(res[iy, ix - 1], res[iy, ix], res[iy, ix + 1]) if 0 < ix < w - 1 else 0.0
    dy = vertex(res[iy - 1, ix], res[iy, ix], res[iy + 1, ix]) if 0 < iy < h - 1 else 0.0
    return dx, dy


# ----------------------------------------------------------------------------- limb lengths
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


# ----------------------------------------------------------------------------- one frame
def transfer_part(model: KeyframeModel, joint_ids, frame_image: Optional[np.ndarray],
                  frame_edgels: Optional[FrameEdgels], head, feet, method: str = "full"):
    """Joints of one body part in one frame from one keyframe.

    Parameters
    ----------
    model : KeyframeModel
    joint_ids : array_like of shape (n,), int
    frame_image : ndarray of shape (H, W, 3) uint8 or None
        Needed for ``method="full"``; None skips the appearance refinement.
    frame_edgels : FrameEdgels or None
        Needed for ``"transfer"`` and ``"full"``; None skips the transfer (plain copy).
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
        The frame's localisation.
    method : {"copy", "transfer", "full"}

    Returns
    -------
    joints : ndarray of shape (n, 2)
        NaN where the keyframe lacks the joint.
    confidence : ndarray of shape (n,)
        0 exactly where ``joints`` is NaN.
    target : ndarray of shape (L,)
        Apparent link lengths of the keyframe scaled into the frame (NaN if unknown).
    """
    if method not in METHODS:
        raise EngineError(f"transfer method must be one of {METHODS}, got {method!r}")
    joint_ids = np.asarray(joint_ids, np.int64)
    n = joint_ids.size
    A = align_head_feet(model.head, model.feet, head, feet)
    if A is None:
        return np.full((n, 2), np.nan), np.zeros(n), np.full(L, np.nan)
    height = body_height(head, feet)
    key = model.joints[joint_ids]
    have = np.isfinite(key).all(1)
    pos = apply_affine(A, key)
    share = np.zeros(n)
    if method != "copy" and frame_edgels is not None:
        shift, share = estimate_translations(model, A, frame_edgels, joint_ids, height)
        pos = pos + shift
    score = np.zeros(n)
    disagree = np.zeros(n)
    if method == "full" and frame_image is not None:
        refined, score, at_start = refine_ncc(model.crop, model.crop_origin, A, key, frame_image, pos,
                                              half=int(round(PATCH * height)), search=int(round(SEARCH * height)))
        # Move only on evidence: a good peak that is clearly better than where the edges put
        # the joint (hidden joints and plain cloth correlate almost as well anywhere).
        accept = (score >= NCC_ACCEPT) & (score - at_start >= NCC_GAIN)
        disagree = np.where(accept, np.linalg.norm(refined - pos, axis=1), 0.0)
        pos = np.where(accept[:, None], refined, pos)
    if method == "copy":
        conf = np.full(n, 0.5)  # no evidence either way: neither trusted nor discarded
    else:
        conf = joint_confidence(share, score, disagree, height)
    pos[~have] = np.nan
    conf[~have] = 0.0
    target = _scale(A) * np.linalg.norm(model.joints[LINKS[:, 1]] - model.joints[LINKS[:, 0]], axis=1)
    return pos, conf, target


def _as_candidates(models) -> list:
    """None, a KeyframeModel, or a sequence of ``(KeyframeModel, prior)`` -> list of pairs."""
    if models is None:
        return []
    if isinstance(models, KeyframeModel):
        return [(models, 1.0)]
    return [(m, float(w)) for m, w in models if m is not None and w > 0]


def transfer_frame(upper, lower, frame_image: Optional[np.ndarray], frame_edgels, head, feet,
                   method: str = "full", enforce: bool = True):
    """All joints of one frame: upper body from ``upper``, lower body from ``lower``.

    Parameters
    ----------
    upper, lower : KeyframeModel, sequence of (KeyframeModel, prior), or None
        The keyframe(s) of each body part.  With several, each joint is the ``prior``-weighted
        mean of the keyframes' transfers (independent annotation errors of similar keyframes
        average out); the first (assigned) keyframe gives the confidence, the limb lengths
        and the appearance refinement, and a joint it lacks stays missing.
        None (no annotated keyframe) leaves that part missing.
    frame_image : ndarray of shape (H, W, 3), uint8, or None
    frame_edgels : edge elements of the frame (``points``, ``tangents``, ``labels``) or
        :class:`FrameEdgels`, or None
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
    method : {"copy", "transfer", "full"}
    enforce : bool
        Apply :func:`enforce_limb_ratios` (only with ``method="full"``).

    Returns
    -------
    joints : ndarray of shape (J, 2)
    confidence : ndarray of shape (J,)
        0 exactly where ``joints`` is NaN; joints outside the image are missing.
    """
    joints = np.full((J, 2), np.nan)
    conf = np.zeros(J)
    target = np.full(L, np.nan)
    if frame_edgels is not None and not isinstance(frame_edgels, FrameEdgels):
        frame_edgels = FrameEdgels(frame_edgels)
    child_part = _PART_OF_JOINT[LINKS[:, 1]]
    for part, (models, ids) in enumerate(((upper, UPPER_BODY), (lower, LOWER_BODY))):
        cands = _as_candidates(models)
        if not cands:
            continue
        wsum = np.zeros(ids.size)
        xsum = np.zeros((ids.size, 2))
        for r, (model, prior) in enumerate(cands):
            # The appearance search only for the assigned keyframe: the others add edge
            # evidence and average annotation errors at a third of the cost.
            m = "transfer" if (r > 0 and method == "full") else method
            pos, c, t = transfer_part(model, ids, frame_image, frame_edgels, head, feet, m)
            if r == 0:
                target[child_part == part] = t[child_part == part]
                conf[ids] = c          # the assigned keyframe's evidence; 0 where it lacks the joint
            w = np.where(c > 0, prior, 0.0)
            wsum += w
            xsum += w[:, None] * np.nan_to_num(pos)
        have = (wsum > 0) & (conf[ids] > 0)
        joints[ids[have]] = xsum[have] / wsum[have, None]
    if method == "full" and enforce:
        joints = enforce_limb_ratios(joints, target, conf)
    if frame_image is not None:
        h, w = frame_image.shape[:2]
        with np.errstate(invalid="ignore"):
            inside = (joints[:, 0] >= 0) & (joints[:, 0] <= w - 1) & (joints[:, 1] >= 0) & (joints[:, 1] <= h - 1)
        joints[~inside] = np.nan
        conf[~inside] = 0.0
    conf[~np.isfinite(joints).all(1)] = 0.0
    joints[conf == 0] = np.nan
    return joints, conf


# ----------------------------------------------------------------------------- whole video
def _inside(joints: np.ndarray, size) -> np.ndarray:
    w, h = size
    with np.errstate(invalid="ignore"):
        return (joints[..., 0] >= 0) & (joints[..., 0] <= w - 1) & (joints[..., 1] >= 0) & (joints[..., 1] <= h - 1)


def _check_keyframes(kset, name: str, n: int):
    if kset is None:
        return None
    assign = np.asarray(kset.assign)
    frames = np.asarray(kset.frames)
    if assign.shape != (n,):
        raise EngineError(f"{name} keyframes assign {assign.shape[0]} frames, the video has {n}")
    if frames.size == 0:
        raise EngineError(f"{name} keyframe set is empty")
    if (assign < 0).any() or (assign >= frames.size).any():
        i = int(np.flatnonzero((assign < 0) | (assign >= frames.size))[0])
        raise EngineError(f"{name} keyframes: frame {i} is assigned to keyframe index {int(assign[i])}, "
                          f"outside 0..{frames.size - 1}")
    return kset


def build_models(source, frames, annotations, head, feet, lost, edgels_of) -> dict:
    """:class:`KeyframeModel` of every annotated keyframe among ``frames``.

    Parameters
    ----------
    source : FrameSource
    frames : iterable of int
        Keyframes wanted.
    annotations : engine.annotations.Annotations
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    lost : ndarray of shape (N,), bool
    edgels_of : callable ``(i, image) -> Edgels``

    Returns
    -------
    dict int -> KeyframeModel
        Keyframes without annotation, with no joint marked, lost by the localisation or
        that fail to decode are left out (their frames' joints come back missing).
    """
    models = {}
    annotated = set(int(f) for f in annotations.frames)
    for k in sorted(set(int(f) for f in frames)):
        if k not in annotated or bool(lost[k]):
            continue
        joints = annotations.joints[annotations.index_of(k)]
        if not np.isfinite(joints).all(axis=1).any():
            continue
        image = source.read(k)
        if image is None:
            continue
        if body_height(head[k], feet[k]) < MIN_HEIGHT_PX or not np.isfinite(body_height(head[k], feet[k])):
            continue
        models[k] = keyframe_model(k, image, edgels_of(k, image), joints, head[k], feet[k])
    return models


def candidate_keyframes(kset, D, n_keyframes: int):
    """The keyframes each frame draws on, with their prior weights.

    Parameters
    ----------
    kset : KeyframeSet
        ``frames (K,)``, ``assign (N,)``, ``beta``.
    D : ndarray of shape (N, N) or None
        The part's distance matrix; None (or ``n_keyframes == 1``) gives the assigned keyframe only.
    n_keyframes : int

    Returns
    -------
    frames : ndarray of shape (N, R), int
        Keyframe frame numbers, the assigned one first, then by increasing ``D(k, i)``.
    prior : ndarray of shape (N, R)
        ``exp(-(D(k, i) - D(assigned, i)) / beta)`` clipped to [0, 1]; 1 for the assigned one,
        0 where a frame has fewer candidates.
    """
    frames = np.asarray(kset.frames, np.int64)
    assign = np.asarray(kset.assign, np.int64)
    n = assign.size
    R = int(max(1, min(n_keyframes, frames.size)))
    if D is None or R == 1:
        return frames[assign][:, None], np.ones((n, 1))
    Dk = np.asarray(D[frames], np.float64)                       # (K, N): only keyframe rows
    # Rank the non-assigned keyframes by distance per frame (vectorised): push the assigned
    # keyframe to the end by giving it +inf distance.
    cols = np.arange(n)
    Dm = Dk.copy()
    Dm[assign, cols] = np.inf
    rest = np.argsort(Dm, axis=0, kind="stable")[:R - 1]         # (R-1, N)
    idx = np.vstack([assign[None], rest]).T                       # (N, R)
    d = Dk[idx, cols[:, None]]
    beta = float(kset.beta) if np.isfinite(kset.beta) and kset.beta > 0 else 1.0
    prior = np.clip(np.exp(-(d - d[:, :1]) / beta), 0.0, 1.0)
    prior[~np.isfinite(prior)] = 0.0
    prior[:, 0] = 1.0
    return frames[idx], prior


def transfer_arrays(source, head, feet, lost, upper, lower, annotations, edgels_of,
                    method: str = "full", enforce: bool = True, progress=None,
                    distances=None, keyframes_per_frame: int = 1):
    """:func:`transfer` on explicit arrays (what :func:`transfer` reads from an Analysis).

    Parameters
    ----------
    source : FrameSource
        Read once in order, plus the keyframes once each beforehand.
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    lost : ndarray of shape (N,), bool
        Localisation per frame; lost frames come back missing.
    upper, lower : engine.keyframes.KeyframeSet
        ``frames (K,)`` and ``assign (N,)`` for each body part.
    annotations : engine.annotations.Annotations
    edgels_of : callable ``(i, image) -> Edgels``
        Edge elements of frame ``i`` (its pixels are given; a cache may ignore them).
    method : {"copy", "transfer", "full"}
        How far to go (for measuring what each step adds); ``"full"`` is the method.
    enforce : bool
        Enforce the limb ratios in ``"full"``.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    distances : dict, optional
        ``{"upper": D, "lower": D}``, (N, N) distance matrices, for ``keyframes_per_frame > 1``.
    keyframes_per_frame : int
        See :data:`KEYFRAMES_PER_FRAME` and :func:`candidate_keyframes`.

    Returns
    -------
    joints_2d : ndarray of shape (N, J, 2)
    confidence : ndarray of shape (N, J)
        0 exactly where ``joints_2d`` is NaN.

    Raises
    ------
    EngineError
        Shapes that disagree with the video, or no keyframe of either set annotated (naming
        the keyframes that need annotations).
    """
    n = len(source)
    head = np.asarray(head, float)
    feet = np.asarray(feet, float)
    lost = np.asarray(lost, bool)
    if head.shape != (n, 2) or feet.shape != (n, 2, 2) or lost.shape != (n,):
        raise EngineError(f"localisation covers {head.shape[0]} frames with shapes {head.shape}, "
                          f"{feet.shape}, {lost.shape}; the video has {n} frames")
    sets = {"upper": _check_keyframes(upper, "upper", n), "lower": _check_keyframes(lower, "lower", n)}
    if annotations.image_size is not None and tuple(annotations.image_size) != tuple(source.size):
        raise EngineError(f"annotations are for {annotations.image_size[0]}x{annotations.image_size[1]} images, "
                          f"the video is {source.size[0]}x{source.size[1]}")
    wanted = np.unique(np.concatenate([np.asarray(s.frames) for s in sets.values() if s is not None]
                                      or [np.zeros(0, np.int64)]))
    report(progress, 0, n, "transfer: keyframes")
    models = build_models(source, wanted, annotations, head, feet, lost, edgels_of)
    if not models:
        raise EngineError("no keyframe can be transferred: annotate keyframes "
                          f"{', '.join(str(int(f)) for f in wanted)} (none is annotated, or all are lost)")
    per_frame = {}
    for name, kset in sets.items():
        if kset is None:
            per_frame[name] = (np.full((n, 1), -1, np.int64), np.zeros((n, 1)))
        else:
            D = None if distances is None else distances.get(name)
            if D is not None and np.shape(D) != (n, n):
                raise EngineError(f"{name} distance matrix has shape {np.shape(D)}, the video has {n} frames")
            per_frame[name] = candidate_keyframes(kset, D, keyframes_per_frame)

    joints_2d = np.full((n, J, 2), np.nan)
    confidence = np.zeros((n, J))
    need_edgels = method != "copy"
    for i, image in source:
        if image is not None and not lost[i]:
            mu, ml = ([(models.get(int(k)), w) for k, w in zip(per_frame[p][0][i], per_frame[p][1][i])
                       if w >= PRIOR_MIN] for p in ("upper", "lower"))
            # The assigned keyframe must be usable; the others only add to it.
            mu = [c for c in mu if c[0] is not None] if mu and mu[0][0] is not None else []
            ml = [c for c in ml if c[0] is not None] if ml and ml[0][0] is not None else []
            if mu or ml:
                edg = edgels_of(i, image) if need_edgels else None
                joints_2d[i], confidence[i] = transfer_frame(mu, ml, image, edg, head[i], feet[i],
                                                             method=method, enforce=enforce)
        if (i + 1) % 10 == 0 or i + 1 == n:
            report(progress, i + 1, n, "transfer")
    return joints_2d, confidence


def propose_arrays(frame: int, source, head, feet, D_upper, D_lower, annotations, edgels_of,
                   method: str = "full"):
    """:func:`propose` on explicit arrays.

    Parameters
    ----------
    frame : int
        The new keyframe to propose joints for.
    source : FrameSource
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    D_upper, D_lower : ndarray of shape (N, N)
        Pose distance matrices of the two body parts; the upper (lower) joints come from the
        annotated keyframe nearest to ``frame`` in ``D_upper`` (``D_lower``).
    annotations : engine.annotations.Annotations
    edgels_of : callable ``(i, image) -> Edgels``
    method : {"copy", "transfer", "full"}

    Returns
    -------
    joints : ndarray of shape (J, 2)
        NaN where nothing could be proposed.
    confidence : ndarray of shape (J,)
        0 exactly where ``joints`` is NaN.

    Raises
    ------
    EngineError
        When ``frame`` is outside the video or cannot be decoded, or no other keyframe is
        annotated (naming the frame).
    """
    n = len(source)
    frame = int(frame)
    if not 0 <= frame < n:
        raise EngineError(f"frame {frame}: outside the video's frames 0..{n - 1}")
    head = np.asarray(head, float)
    feet = np.asarray(feet, float)
    if not (np.isfinite(head[frame]).all() and np.isfinite(feet[frame]).all()):
        raise EngineError(f"frame {frame}: the subject's head and feet are not localised; "
                          "mark the joints by hand")
    have = [int(f) for k, f in enumerate(annotations.frames)
            if int(f) != frame and 0 <= int(f) < n and np.isfinite(annotations.joints[k]).all(axis=1).any()]
    if not have:
        raise EngineError(f"frame {frame}: no other keyframe is annotated to propose joints from")
    image = source.read(frame)
    if image is None:
        raise EngineError(f"frame {frame}: cannot be decoded")
    no_loss = np.zeros(n, bool)
    chosen = []
    for D in (D_upper, D_lower):
        D = np.asarray(D)
        if D.shape != (n, n):
            raise EngineError(f"distance matrix has shape {D.shape}, the video has {n} frames")
        order = np.array(have)[np.argsort(np.asarray(D[frame, have], float), kind="stable")]
        model = None
        for k in order:  # the nearest annotated keyframe that can be used
            model = build_models(source, [k], annotations, head, feet, no_loss, edgels_of).get(int(k))
            if model is not None:
                break
        chosen.append(model)
    joints, conf = transfer_frame(chosen[0], chosen[1], image, edgels_of(frame, image),
                                  head[frame], feet[frame], method=method)
    return joints, conf


# ----------------------------------------------------------------------------- stage entries
def _from_analysis(analysis, source):
    """Localisation, 'missing' frames and an edge-element getter from an :class:`engine.analyse.Analysis`."""
    n = len(source)
    if int(analysis.n_frames) != n:
        raise EngineError(f"the analysis covers {analysis.n_frames} frames, the video has {n}")
    loc = analysis.localisation
    # Flagged frames (decode failure, subject lost, no subject colour) have no edge elements
    # and an unreliable head/feet: their joints are missing.
    missing = np.asarray(analysis.flags) != 0
    return np.asarray(loc.head, float), np.asarray(loc.feet, float), missing, \
        (lambda i, image: analysis.frame_edgels(i))


def transfer(source, analysis, annotations, progress=None, method: str = "full",
             keyframes_per_frame: int = KEYFRAMES_PER_FRAME):
    """2D joints on every frame from the annotated keyframes (paper section 5).

    Parameters
    ----------
    source : FrameSource
        The analysed video; read once in order (and each annotated keyframe once before).
    analysis : engine.analyse.Analysis
        Localisation, ``upper``/``lower`` keyframe sets, per-frame edge elements, flags.
    annotations : engine.annotations.Annotations
        Joints of the keyframes (all 15 joints per keyframe; unmarked joints are NaN).
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    method : {"copy", "transfer", "full"}
        ``"full"`` is the method; the others stop early (to measure what each step adds).
    keyframes_per_frame : int
        Each body part is transferred from the keyframe assigned to the frame and, beyond the
        paper, from up to ``keyframes_per_frame - 1`` further keyframes nearest in the part's
        C, combined with weights ``exp(-(d - d_assigned) / beta)``
        (:func:`candidate_keyframes`, :func:`transfer_frame`); 1 = the paper exactly.

    Returns
    -------
    joints_2d : ndarray of shape (N, J, 2)
        Pixels (x, y).  NaN exactly where ``confidence`` is 0: the joint is missing because
        its keyframe lacks an annotation of it (or it was marked outside the image), the
        keyframe is not annotated at all, the joint lands outside the frame, or the frame is
        flagged by the analysis (undecodable, subject lost, no subject colour).
    confidence : ndarray of shape (N, J)
        In [0, 1]; see :func:`joint_confidence`.

    Raises
    ------
    EngineError
        The analysis is of another video, annotations are for another image size, or none of
        the keyframes is annotated (the message lists them).
    """
    head, feet, missing, edgels_of = _from_analysis(analysis, source)
    # C, not D: frames are assigned their keyframes by C (engine.keyframes), the direct
    # edge-element distance that the transfer itself relies on.
    distances = {p: analysis.matrices[p]["C"] for p in ("upper", "lower")}
    return transfer_arrays(source, head, feet, missing, analysis.upper, analysis.lower, annotations,
                           edgels_of, method=method, progress=progress, distances=distances,
                           keyframes_per_frame=keyframes_per_frame)


def propose(frame: int, source, analysis, annotations):
    """Joints for a new keyframe, transferred from the most similar annotated keyframe.

    The upper-body joints come from the annotated keyframe nearest to ``frame`` in the
    upper-body distance matrix C, the lower-body joints from the nearest in the lower-body C;
    the transfer is the one of :func:`transfer`.

    Parameters
    ----------
    frame : int
    source : FrameSource
    analysis : engine.analyse.Analysis
    annotations : engine.annotations.Annotations
        The keyframes annotated so far (``frame`` itself is ignored if present).

    Returns
    -------
    joints : ndarray of shape (J, 2)
        NaN where nothing could be proposed (confidence 0).
    confidence : ndarray of shape (J,)

    Raises
    ------
    EngineError
        Frame outside the video, undecodable, not localised or flagged, or nothing annotated yet.
    """
    head, feet, missing, edgels_of = _from_analysis(analysis, source)
    frame = int(frame)
    if 0 <= frame < len(source) and missing[frame]:
        reasons = ", ".join(analysis.flagged().get(frame, ["flagged"]))
        raise EngineError(f"frame {frame}: cannot propose joints ({reasons.replace('_', ' ')}); mark them by hand")
    return propose_arrays(frame, source, head, feet, analysis.matrices["upper"]["C"],
                          analysis.matrices["lower"]["C"], annotations, edgels_of)
