"""The keyframe model: a keyframe's alignment onto a frame, its joints, edge elements and patches."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .. import EngineError
from ..geometry import segment_similarity
from ..skeleton import J, LINKS
from .params import (
    MIN_HEIGHT_PX, OTHER_LINK_WEIGHT, OTHER_PART_WEIGHT, PATCH, RADIUS, SEARCH, _INCIDENT, _PART_OF_JOINT)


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
