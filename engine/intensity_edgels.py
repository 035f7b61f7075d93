"""Directed edge elements of intensity boundaries inside the subject's region (issue 14, item 2).

The colour-region boundaries (:func:`engine.edgels.extract_edgels`) see only the silhouette of a
person in one-colour clothing: an arm across the torso or the legs inside the trousers are
the same colour region.  Their shading still differs, so Canny edges of the grey image,
masked to the interior of the subject's labelled region and away from the colour boundaries
(those already give elements), add the internal structure.

Each element is one Canny pixel per cell of the sample spacing (the strongest gradient in the
cell), with the unit tangent across the gradient oriented so the BRIGHTER side is on its left
(``(ty, -tx)`` is the gradient direction): the same convention as the colour elements, whose
interior is on the left.  They carry their own label (one past the colour regions), so they
match only each other.
"""
from __future__ import annotations

import cv2
import numpy as np

CANNY_LOW, CANNY_HIGH = 12.0, 28.0
"""Hysteresis thresholds of :func:`cv2.Canny` (L2 gradient of the 3x3 Sobel, which answers a
sharp step of ``h`` grey levels with ``4 h``): a step of about 7 levels starts an edge, 3
continues one; H.264 and denoiser noise on dark cloth stays below."""
BLUR_SIGMA = 1.0
"""Gaussian smoothing (pixels) before the gradient: compression blocks, render noise."""
BORDER_PX = 2
"""Pixels kept clear of the silhouette and of colour boundaries (their elements are there)."""


def interior_mask(labels: np.ndarray, border: int = BORDER_PX) -> np.ndarray:
    """Pixels of the subject at least ``border`` pixels inside one labelled region.

    Parameters
    ----------
    labels : ndarray of shape (h, w), int8
        Region index per pixel, -1 for none (:func:`engine.regions.label_regions`).
    border : int

    Returns
    -------
    ndarray of shape (h, w), bool
        True where every pixel within ``border`` carries the same label >= 0.

    Examples
    --------
    >>> lab = np.full((9, 9), -1, np.int8); lab[1:8, 1:8] = 0
    >>> int(interior_mask(lab, 2).sum())
    9
    """
    lab = np.asarray(labels).astype(np.int16) + 1
    if lab.size == 0:
        return np.zeros(lab.shape, bool)
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * border + 1, 2 * border + 1))
    lab8 = lab.astype(np.uint8)
    hi = cv2.dilate(lab8, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    lo = cv2.erode(lab8, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (lo > 0) & (hi == lo)


def intensity_edgels(image: np.ndarray, labels: np.ndarray, origin, spacing: float,
                     low: float = CANNY_LOW, high: float = CANNY_HIGH):
    """Intensity edge elements inside the labelled subject.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    labels : ndarray of shape (h, w), int8
        The subject's regions in its box (:func:`engine.regions.label_regions`).
    origin : (x0, y0)
        Image position of ``labels[0, 0]`` (the box may reach past the image border).
    spacing : float
        Sample spacing, pixels (one element per ``spacing`` x ``spacing`` cell at most).
    low, high : float
        Canny thresholds.

    Returns
    -------
    points : ndarray of shape (M, 2), float64
        Image pixels (x, y).
    tangents : ndarray of shape (M, 2), float64
        Unit, brighter side on the left.

    Examples
    --------
    A bright square inside a labelled block: elements on its four sides, bright inside.

    >>> img = np.full((40, 40, 3), 40, np.uint8); img[12:28, 12:28] = 90
    >>> lab = np.zeros((40, 40), np.int8)
    >>> p, t = intensity_edgels(img, lab, (0, 0), 4.0)
    >>> len(p) > 8
    True
    """
    H, W = image.shape[:2]
    x0, y0 = int(origin[0]), int(origin[1])
    h, w = labels.shape[:2]
    # The part of the box inside the image.
    ax0, ay0, ax1, ay1 = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    empty = np.zeros((0, 2)), np.zeros((0, 2))
    if ax1 - ax0 < 3 or ay1 - ay0 < 3:
        return empty
    grey = cv2.cvtColor(image[ay0:ay1, ax0:ax1], cv2.COLOR_BGR2GRAY)
    grey = cv2.GaussianBlur(grey, (0, 0), BLUR_SIGMA)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    edges = cv2.Canny(gx.astype(np.int16), gy.astype(np.int16), low, high, L2gradient=True)
    inside = interior_mask(labels[ay0 - y0:ay1 - y0, ax0 - x0:ax1 - x0])
    ys, xs = np.nonzero((edges > 0) & inside)
    if ys.size == 0:
        return empty
    mag = np.hypot(gx[ys, xs], gy[ys, xs])
    # One element per cell: the strongest gradient (stable order, so ties are repeatable).
    s = max(float(spacing), 1.0)
    ncols = int(np.ceil((ax1 - ax0) / s)) + 1
    cell = (ys // s).astype(np.int64) * ncols + (xs // s).astype(np.int64)
    order = np.lexsort((-mag, cell))
    first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
    g = np.column_stack([gx[ys[first], xs[first]], gy[ys[first], xs[first]]]).astype(np.float64)
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    tangents = np.column_stack([-g[:, 1], g[:, 0]])     # left of the tangent = brighter side
    points = np.column_stack([xs[first] + ax0, ys[first] + ay0]).astype(np.float64)
    return points, tangents
