"""Directed edge elements of the subject's colour regions (paper section 4.1, Fig. 2(e)).

Each region's boundary (:func:`cv2.findContours`) is resampled at regular arc-length
intervals.  Every sample is a point with the unit tangent of the boundary there, oriented so
that the region's interior is on its LEFT as the image is viewed (pixel y points down, so the
left of a tangent ``(tx, ty)`` is ``(ty, -tx)``; outer boundaries run counter-clockwise on
screen, holes clockwise), its region label, and its body part (0 upper, 1 lower; by the hip
line, :func:`engine.regions.part_of`).

:func:`body_transform` maps the image to a body-normalised frame (head at (0, 0), feet midpoint
at (0, 1)), the alignment of section 4.1; :func:`match_edgels` finds, for each element, the
closest element of another set with the same label and an orientation less than 45 degrees
away (exact, by k-d tree).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np
from scipy.spatial import cKDTree

from . import EngineError
from .geometry import unit_segment_similarity
from .regions import RegionModel, head_feet_distance, label_regions, part_of

SAMPLES_PER_HEIGHT = 48
"""Boundary sample spacing: the head-to-feet distance over this (one cell of the distance grid)."""
MIN_CONTOUR_SAMPLES = 4
"""Boundaries shorter than this many spacings (specks) give no elements."""
INTENSITY_EDGES = True
"""Add the intensity edges inside the subject (:mod:`engine.intensity_edgels`) under the label
one past the colour regions (BENCHMARKS.md, "Hard preset"), when the clothing gives few colour
regions (:data:`INTENSITY_MAX_REGIONS`)."""
INTENSITY_MAX_REGIONS = 3
"""Intensity edges by default only for a subject of at most this many colour regions (one-colour
clothing, skin and shoes): there the colour boundaries give only the silhouette; with more colours
they already mark the limbs inside it, and the intensity edges added nothing (BENCHMARKS.md)."""


@dataclass
class Edgels:
    """Directed edge elements of one frame.

    Attributes
    ----------
    points : ndarray of shape (M, 2), float32
        Positions, image pixels (x, y).
    tangents : ndarray of shape (M, 2), float32
        Unit tangents, region interior on the left (``(ty, -tx)`` points inside).
    labels : ndarray of shape (M,), int8
        Colour region index (:class:`engine.regions.RegionModel`).
    part : ndarray of shape (M,), int8
        0 upper body, 1 lower body.
    transform : ndarray of shape (2, 3) or None
        Image -> body-normalised frame of this frame (:func:`body_transform`).
    """
    points: np.ndarray
    tangents: np.ndarray
    labels: np.ndarray
    part: np.ndarray
    transform: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def empty(cls, transform=None) -> "Edgels":
        return cls(np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32),
                   np.zeros(0, np.int8), np.zeros(0, np.int8), transform)

    def transformed(self, A: np.ndarray) -> "Edgels":
        """These elements under the similarity ``A`` (2, 3) (points moved, tangents rotated).

        A similarity with positive determinant keeps the interior on the left.
        """
        A = np.asarray(A, float)
        pts = self.points @ A[:, :2].T + A[:, 2]
        tan = self.tangents @ A[:, :2].T
        tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
        return Edgels(pts.astype(np.float32), tan.astype(np.float32), self.labels, self.part, None)

    def in_body_frame(self) -> "Edgels":
        """The elements in the body-normalised frame (needs :attr:`transform`)."""
        if self.transform is None:
            raise EngineError("edge elements have no body transform (frame without head/feet)")
        return self.transformed(self.transform)


def body_transform(head, feet) -> np.ndarray:
    """The similarity taking the image to the body-normalised frame.

    Head centre goes to (0, 0), the midpoint of the feet to (0, 1); rotation, uniform scale and
    translation only (determinant > 0, so left stays left).

    Parameters
    ----------
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)

    Returns
    -------
    A : ndarray of shape (2, 3)
        ``body = A[:, :2] @ image + A[:, 2]``.

    Raises
    ------
    EngineError
        When head and feet coincide (no scale) or are not finite.
    """
    head = np.asarray(head, float).reshape(2)
    mid = np.asarray(feet, float).reshape(2, 2).mean(axis=0)
    if not (np.isfinite(head).all() and np.isfinite(mid).all()):
        raise EngineError("body transform: head or feet position is not finite")
    ux, uy = mid - head
    n2 = ux * ux + uy * uy
    if n2 < 1.0:
        raise EngineError(f"body transform: head {head.tolist()} and feet midpoint {mid.tolist()} coincide")
    return unit_segment_similarity(head, ux, uy, n2)


def contour_edgels(mask: np.ndarray, spacing: float):
    """Directed samples along the boundaries of a binary mask.

    Parameters
    ----------
    mask : ndarray of shape (H, W), bool or uint8
    spacing : float
        Arc length between samples, pixels.

    Returns
    -------
    points : ndarray of shape (M, 2), float64
        On the boundary between region and outside (half a pixel out from the region's edge pixels).
    tangents : ndarray of shape (M, 2), float64
        Unit, interior on the left.
    """
    m = np.ascontiguousarray(mask, np.uint8)
    # Pad so regions touching the crop border still get closed boundaries there.
    m = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    pts_out, tan_out = [], []
    for c, (_, _, _, parent) in zip(contours, hier[0] if hier is not None else []):
        c = c[:, 0, :].astype(np.float64) - 1.0  # undo the pad
        if len(c) < 3:
            continue
        seg = np.roll(c, -1, axis=0) - c
        seglen = np.hypot(seg[:, 0], seg[:, 1])
        total = seglen.sum()
        if total < MIN_CONTOUR_SAMPLES * spacing:
            continue
        # Shoelace area in y-down pixels: negative = counter-clockwise on screen.
        area = 0.5 * np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
        hole = parent >= 0  # RETR_CCOMP: second-level contours are holes
        # Interior on the left <=> outer boundary counter-clockwise on screen, hole clockwise.
        if (area > 0) != hole:
            c = c[::-1]
            seg = np.roll(c, -1, axis=0) - c
            seglen = np.hypot(seg[:, 0], seg[:, 1])
        s = np.concatenate([[0.0], np.cumsum(seglen)])
        closed = np.vstack([c, c[:1]])
        n = max(int(total // spacing), MIN_CONTOUR_SAMPLES)
        t = (np.arange(n) + 0.5) * (total / n)
        p = np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])
        # Tangent from the boundary one spacing either side (smooths the 8-connected staircase).
        h = min(spacing, total / 4)
        ahead = np.column_stack([np.interp((t + h) % total, s, closed[:, 0]), np.interp((t + h) % total, s, closed[:, 1])])
        back = np.column_stack([np.interp((t - h) % total, s, closed[:, 0]), np.interp((t - h) % total, s, closed[:, 1])])
        tan = ahead - back
        norm = np.linalg.norm(tan, axis=1)
        keep = norm > 1e-9
        tan = tan[keep] / norm[keep, None]
        p = p[keep]
        # Boundary pixels are inside the region: the edge lies half a pixel out (to the right).
        p = p - 0.5 * np.column_stack([tan[:, 1], -tan[:, 0]])
        pts_out.append(p)
        tan_out.append(tan)
    if not pts_out:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(pts_out), np.vstack(tan_out)


def extract_edgels(image: np.ndarray, regions_model: RegionModel, head, feet,
                   spacing: Optional[float] = None, intensity: Optional[bool] = None) -> Edgels:
    """Directed edge elements of the subject's colour regions in one frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    regions_model : RegionModel
        From :func:`engine.regions.learn_regions`.
    head : array_like of shape (2,)
        Localised head centre, pixels.
    feet : array_like of shape (2, 2)
        Localised feet (left, right), pixels.
    spacing : float, optional
        Sample spacing in pixels; default the head-to-feet distance / :data:`SAMPLES_PER_HEIGHT`.
    intensity : bool, optional
        Also the intensity edges inside the subject, label ``regions_model.n_regions``
        (:func:`engine.intensity_edgels.intensity_edgels`); default :data:`INTENSITY_EDGES` for
        a subject of at most :data:`INTENSITY_MAX_REGIONS` colour regions.

    Returns
    -------
    Edgels
        With ``transform = body_transform(head, feet)``.
    """
    A = body_transform(head, feet)
    if spacing is None:
        spacing = max(1.0, head_feet_distance(head, feet) / SAMPLES_PER_HEIGHT)
    labels, (x0, y0) = label_regions(image, regions_model, head, feet)
    pts, tans, labs = [], [], []
    for r in range(regions_model.n_regions):
        mask = labels == r
        if not mask.any():
            continue
        p, t = contour_edgels(mask, spacing)
        if len(p):
            pts.append(p + (x0, y0))
            tans.append(t)
            labs.append(np.full(len(p), r, np.int8))
    if intensity is None:
        intensity = INTENSITY_EDGES and regions_model.n_regions <= INTENSITY_MAX_REGIONS
    if pts and intensity:
        from .intensity_edgels import intensity_edgels
        p, t = intensity_edgels(image, labels, (x0, y0), spacing)
        pts.append(p)
        tans.append(t)
        labs.append(np.full(len(p), regions_model.n_regions, np.int8))
    if not pts:
        return Edgels.empty(A)
    points = np.vstack(pts)
    return Edgels(points.astype(np.float32), np.vstack(tans).astype(np.float32), np.concatenate(labs),
                  part_of(points, head, feet), A)


def match_edgels(a: Edgels, b: Edgels, max_angle_deg: float = 45.0, max_distance: float = np.inf):
    """For each element of ``a``, the closest element of ``b`` of the same region label whose
    orientation differs by less than ``max_angle_deg``.

    Both sets must be in the same coordinates (align them first, e.g. both
    :meth:`Edgels.in_body_frame`, or one moved with :meth:`Edgels.transformed`).
    Orientation is directed: opposite tangents (interior on the other side) differ by 180 degrees.

    Parameters
    ----------
    a, b : Edgels
    max_angle_deg : float
        Strict upper bound on the angle between tangents.
    max_distance : float
        Matches farther than this are refused (same units as the points).

    Returns
    -------
    index : ndarray of shape (Ma,), int64
        Index into ``b`` of each element's match, -1 where none.
    distance : ndarray of shape (Ma,), float64
        Distance to the match, ``inf`` where none.
    """
    na = len(a)
    index = np.full(na, -1, np.int64)
    dist = np.full(na, np.inf)
    if na == 0 or len(b) == 0:
        return index, dist
    cos_max = np.cos(np.deg2rad(max_angle_deg))
    bound = max_distance if np.isfinite(max_distance) else np.inf
    for lab in np.intersect1d(np.unique(a.labels), np.unique(b.labels)):
        ia = np.flatnonzero(a.labels == lab)
        ib = np.flatnonzero(b.labels == lab)
        tree = cKDTree(b.points[ib])
        todo = ia
        k = min(8, len(ib))
        while todo.size:
            dd, jj = tree.query(a.points[todo], k=k, distance_upper_bound=bound)
            dd, jj = dd.reshape(len(todo), k), jj.reshape(len(todo), k)
            found = np.isfinite(dd)
            jj_safe = np.where(found, jj, 0)
            cosang = np.einsum("mkc,mc->mk", b.tangents[ib][jj_safe], a.tangents[todo])
            ok = found & (cosang > cos_max)
            first = np.argmax(ok, axis=1)
            hit = ok[np.arange(len(todo)), first]
            rows = todo[hit]
            index[rows] = ib[jj[hit, first[hit]]]
            dist[rows] = dd[hit, first[hit]]
            # Not resolved yet: every neighbour so far was in range but at the wrong angle.
            more = ~hit & found[:, -1]
            if k >= len(ib) or not more.any():
                break
            todo = todo[more]
            k = min(4 * k, len(ib))
    return index, dist


@dataclass
class EdgelSet:
    """The edge elements of every frame of a sequence, packed (the cached per-frame features).

    Attributes
    ----------
    points, tangents : ndarrays of shape (M, 2), float32
        All frames' elements, frame after frame, image pixels.
    labels, part : ndarrays of shape (M,), int8
    offsets : ndarray of shape (N + 1,), int64
        Frame ``i`` owns elements ``offsets[i]:offsets[i + 1]``.
    transforms : ndarray of shape (N, 2, 3), float64
        Image -> body frame per frame; all zero where the frame has no head/feet.
    valid : ndarray of shape (N,), bool
        Frames that were measured (decoded, subject found); the others have no elements.
    """
    points: np.ndarray
    tangents: np.ndarray
    labels: np.ndarray
    part: np.ndarray
    offsets: np.ndarray
    transforms: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def __getitem__(self, i: int) -> Edgels:
        i = int(i)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} is outside 0..{len(self) - 1}")
        s = slice(int(self.offsets[i]), int(self.offsets[i + 1]))
        A = self.transforms[i] if self.valid[i] else None
        return Edgels(self.points[s], self.tangents[s], self.labels[s], self.part[s], A)

    def counts(self) -> np.ndarray:
        """(N,) number of elements per frame."""
        return np.diff(self.offsets)

    @classmethod
    def pack(cls, frames) -> "EdgelSet":
        """Pack a sequence of :class:`Edgels` or None (frame not measured)."""
        frames = list(frames)
        n = len(frames)
        valid = np.array([e is not None and e.transform is not None for e in frames], bool)
        sizes = np.array([len(e) if e is not None else 0 for e in frames], np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        pick = [e for e in frames if e is not None and len(e)]
        cat = lambda name, shape, dt: (np.concatenate([getattr(e, name) for e in pick]).astype(dt)  # noqa: E731
                                       if pick else np.zeros(shape, dt))
        transforms = np.zeros((n, 2, 3))
        for i, e in enumerate(frames):
            if valid[i]:
                transforms[i] = e.transform
        return cls(cat("points", (0, 2), np.float32), cat("tangents", (0, 2), np.float32),
                   cat("labels", (0,), np.int8), cat("part", (0,), np.int8), offsets, transforms, valid)

    def to_arrays(self) -> dict:
        return {"edgel_points": self.points, "edgel_tangents": self.tangents, "edgel_labels": self.labels,
                "edgel_part": self.part, "edgel_offsets": self.offsets, "edgel_transforms": self.transforms,
                "edgel_valid": self.valid}

    @classmethod
    def from_arrays(cls, arrays) -> "EdgelSet":
        return cls(*(np.asarray(arrays[k]) for k in (
            "edgel_points", "edgel_tangents", "edgel_labels", "edgel_part", "edgel_offsets",
            "edgel_transforms", "edgel_valid")))

    def body_frame(self):
        """All elements in their own frame's body-normalised frame.

        Returns
        -------
        points : ndarray of shape (M, 2), float32
        tangents : ndarray of shape (M, 2), float32
        frame : ndarray of shape (M,), int64
        """
        frame = np.repeat(np.arange(len(self)), self.counts())
        A = self.transforms[frame]
        pts = np.einsum("mij,mj->mi", A[:, :, :2], self.points.astype(np.float64)) + A[:, :, 2]
        tan = np.einsum("mij,mj->mi", A[:, :, :2], self.tangents.astype(np.float64))
        tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
        return pts.astype(np.float32), tan.astype(np.float32), frame
