"""Candidates of one frame: back-projected colour, radial symmetry, the strongest blobs."""
from __future__ import annotations

import cv2
import numpy as np

from ..frst import radial_symmetry
from .support import guard_scores, torso_support
from .common import (
    FOOT_RADIUS, FOOT_RADIUS_WORK, FrameCandidates, HEAD_RADIUS, HeadFeetModel, N_CANDIDATES, RADIUS_SPREAD,
    _LAB_RANGES)


def _radii(radius: float) -> list:
    return sorted({max(1, int(round(radius * s))) for s in RADIUS_SPREAD})


def _peaks(S: np.ndarray, radius: float, k: int):
    """Top-k local maxima of S, each refined by mean-shift on the positive response.

    An ellipse's FRST response has twin maxima at its centres of curvature; a few
    mean-shift steps over a box of the expected size pull them back to its centre.

    Returns
    -------
    pos : ndarray of shape (k', 2)
        x, y in S's pixels, k' <= k.
    value : ndarray of shape (k',)
        S at the maxima.
    """
    size = 2 * max(int(round(radius)), 1) + 1
    S32 = S.astype(np.float32, copy=False)
    # A square neighbourhood: the dilation is separable, hence fast.
    is_peak = (S32 >= cv2.dilate(S32, np.ones((size, size), np.uint8))) & (S32 > 0)
    found = cv2.findNonZero(is_peak.view(np.uint8))
    if found is None:
        return np.zeros((0, 2)), np.zeros(0)
    xs, ys = found[:, 0, 0], found[:, 0, 1]
    order = np.argsort(-S32[ys, xs], kind="stable")[:k]
    xs, ys = xs[order], ys[order]
    h, w = S.shape
    pos = np.clip(S32, 0, None)
    box = dict(ddepth=-1, ksize=(size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
    wsum = cv2.boxFilter(pos, **box)
    wx = cv2.boxFilter(pos * np.arange(w, dtype=np.float32)[None, :], **box)
    wy = cv2.boxFilter(pos * np.arange(h, dtype=np.float32)[:, None], **box)
    cx, cy = xs.astype(float), ys.astype(float)
    for _ in range(3):  # mean-shift: move to the centroid of the box around the point
        iy, ix = np.clip(np.rint(cy).astype(np.intp), 0, h - 1), np.clip(np.rint(cx).astype(np.intp), 0, w - 1)
        ws = wsum[iy, ix]
        ok = ws > 0
        cx = np.where(ok, wx[iy, ix] / np.where(ok, ws, 1.0), cx)
        cy = np.where(ok, wy[iy, ix] / np.where(ok, ws, 1.0), cy)
    return np.stack([cx, cy], axis=1), S32[ys, xs].astype(float)


def _pad(pos: np.ndarray, score: np.ndarray, k: int):
    out_p, out_s = np.full((k, 2), np.nan), np.zeros(k)
    out_p[:len(pos)], out_s[:len(score)] = pos[:k], score[:k]
    return out_p, out_s


def _clip_box(box, w: int, h: int):
    if box is None:
        return 0, 0, w, h
    x0, y0 = int(max(0, np.floor(box[0]))), int(max(0, np.floor(box[1])))
    return x0, y0, int(min(w, np.ceil(box[2]))), int(min(h, np.ceil(box[3])))


def _blobs(image, box, hist, radius_px: float, shrink: float, ref: float, k: int):
    """Top-k FRST blobs of one colour model inside ``box``: (k, 2) centres px, (k,) scores."""
    x0, y0, x1, y1 = box
    cw, ch = int(round((x1 - x0) / shrink)), int(round((y1 - y0) / shrink))
    radius = radius_px / shrink
    if min(cw, ch) < 2 * radius + 2:  # too small to hold the target: nothing to find
        return _pad(np.zeros((0, 2)), np.zeros(0), k)
    lab = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2Lab)
    # A 3-D numpy array would reach OpenCV as a 2-D many-channel Mat: wrap it as 3-D.
    bp = cv2.calcBackProject([lab], [0, 1, 2], cv2.Mat(hist, wrap_channels=False), _LAB_RANGES, scale=1)
    if shrink > 1:
        bp = cv2.resize(bp, (cw, ch), interpolation=cv2.INTER_AREA)
    # Low-pass: speckle in the back-projection (noise, texture) must not vote.
    bp = cv2.GaussianBlur(bp.astype(np.float32), (0, 0), max(radius / 3, 0.5))
    S = radial_symmetry(bp, _radii(radius), alpha=2.0, beta=0.1, mode="bright")
    pos, score = _peaks(S, 1.5 * radius, k)
    # Back to full-image pixels (pixel centres scale about their own centre).
    pos = (pos + 0.5) * [(x1 - x0) / cw, (y1 - y0) / ch] - 0.5 + [x0, y0]
    return _pad(pos, score / ref, k)


def detect_candidates(image: np.ndarray, model: HeadFeetModel, prev_scale: float,
                      window=None, k: int = N_CANDIDATES, head_window=None,
                      feet_window=None) -> FrameCandidates:
    """Head and foot candidates of one frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    model : HeadFeetModel
    prev_scale : float
        Person's image height H (px) expected in this frame.
    window : (x0, y0, x1, y1), optional
        Search only here (clipped to the image); default the whole frame.
    k : int
        Candidates kept per target.
    head_window, feet_window : (x0, y0, x1, y1), optional
        Separate search regions for the head and the feet; each overrides ``window``.

    Returns
    -------
    FrameCandidates
        Positions in full-image pixels; scores as shares of the set-up responses.
    """
    h, w = image.shape[:2]
    scale = float(prev_scale)
    shrink = max(1.0, FOOT_RADIUS * scale / FOOT_RADIUS_WORK)
    hb = _clip_box(window if head_window is None else head_window, w, h)
    fb = _clip_box(window if feet_window is None else feet_window, w, h)
    head = _blobs(image, hb, model.head_hist, HEAD_RADIUS * scale, shrink, model.head_ref, k)
    if model.torso_hist is not None:   # the head guard: no torso beside it, no head
        head = (head[0], guard_scores(head[1], torso_support(image, head[0], model.torso_hist, scale), model.torso_ref))
    feet = _blobs(image, fb, model.feet_hist, FOOT_RADIUS * scale, shrink, model.feet_ref, k)
    union = np.array([min(hb[0], fb[0]), min(hb[1], fb[1]), max(hb[2], fb[2]), max(hb[3], fb[3])], float)
    return FrameCandidates(*head, *feet, scale, union)
