"""Verification pictures (the paper's Fig. 11) from arrays: no bpy here.

Each verification frame is, left to right, the reference video frame (when there is one),
the render of the reconstruction from the reference camera, and the input frame with the
2D joints the reconstruction was fitted to.  :func:`contact_sheet` tiles them.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..engine.skeleton import LINKS, UPPER_BODY

_UPPER_BGR = (60, 200, 255)   # orange-yellow: upper-body links
_LOWER_BGR = (255, 160, 60)   # blue: lower-body links
_LOW_CONF_BGR = (0, 0, 255)   # red rings: joints below the confidence threshold


def draw_joints(image: np.ndarray, joints_2d: np.ndarray, confidence=None, low: float = 0.5) -> np.ndarray:
    """Draw the stick figure on a copy of ``image``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) uint8 BGR
    joints_2d : ndarray of shape (J, 2)
        Pixels (x, y) from the top-left; NaN joints and their links are skipped.
    confidence : ndarray of shape (J,), optional
        Joints below ``low`` get a red ring.
    """
    out = image.copy()
    scale = max(1, round(max(image.shape[:2]) / 360))
    upper = set(int(j) for j in UPPER_BODY)
    pts = np.asarray(joints_2d, float)
    for p, c in LINKS:
        if np.isfinite(pts[[p, c]]).all():
            colour = _UPPER_BGR if int(c) in upper else _LOWER_BGR
            cv2.line(out, tuple(np.round(pts[p]).astype(int)), tuple(np.round(pts[c]).astype(int)),
                     colour, scale, cv2.LINE_AA)
    for j, xy in enumerate(pts):
        if not np.isfinite(xy).all():
            continue
        centre = tuple(np.round(xy).astype(int))
        cv2.circle(out, centre, 2 * scale, (255, 255, 255), -1, cv2.LINE_AA)
        if confidence is not None and confidence[j] < low:
            cv2.circle(out, centre, 5 * scale, _LOW_CONF_BGR, scale, cv2.LINE_AA)
    return out


def over_background(rgba: np.ndarray, colour=(235, 235, 235)) -> np.ndarray:
    """(H, W, 4) BGRA render with transparent film -> (H, W, 3) BGR over a flat colour."""
    if rgba.shape[2] == 3:
        return rgba
    alpha = rgba[..., 3:4].astype(np.float32) / 255.0
    bg = np.empty_like(rgba[..., :3])
    bg[:] = colour
    return (rgba[..., :3] * alpha + bg * (1.0 - alpha)).round().astype(np.uint8)


def side_by_side(panels, height: int, labels=None) -> np.ndarray:
    """Scale each (H_i, W_i, 3) panel to ``height`` rows and concatenate them horizontally."""
    scaled = []
    for k, img in enumerate(panels):
        if img is None:
            continue
        w = max(1, round(img.shape[1] * height / img.shape[0]))
        tile = cv2.resize(img, (w, height), interpolation=cv2.INTER_AREA)
        if labels is not None:
            cv2.putText(tile, labels[k], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(tile, labels[k], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        scaled.append(tile)
    return np.concatenate(scaled, axis=1)


def contact_sheet(images, columns: int = 3, width: int = 1200) -> np.ndarray:
    """Tile equally sized (H, W, 3) images in rows of ``columns``, the sheet ``width`` px wide."""
    images = list(images)
    if not images:
        raise ValueError("contact_sheet needs at least one image")
    columns = max(1, min(columns, len(images)))
    tw = width // columns
    th = max(1, round(images[0].shape[0] * tw / images[0].shape[1]))
    rows = -(-len(images) // columns)
    sheet = np.full((rows * th, columns * tw, 3), 255, np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, columns)
        sheet[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
    return sheet
