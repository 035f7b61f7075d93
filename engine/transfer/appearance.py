"""Appearance: normalised cross-correlation of the aligned keyframe patch around a joint."""
from __future__ import annotations

import cv2
import numpy as np

from ..geometry import apply_affine
from .params import NCC_TIE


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
