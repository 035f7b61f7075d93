"""Frame-to-anchor homographies of the background (issue 13): the measurement behind
:mod:`engine.camera_motion`.

Per frame the person's box (dilated) is masked out.  Corners detected on an *anchor* frame
(``cv2.goodFeaturesToTrack``) are tracked frame to frame by pyramidal Lucas-Kanade
(forward-backward checked), and the homography anchor -> frame is fitted robustly to the
anchor's own corners (``cv2.findHomography``, RANSAC); that starts an intensity alignment
against the anchor (:mod:`engine.align_ic`, homography, masked), which uses every line pixel
and so also holds on a flat court whose few corners slide along its lines.  Each frame is
measured against the anchor directly, so errors do not add up from frame to frame.  The anchor moves
on (to the current frame, already placed) when the intensity alignment weakens or the anchor's
textured pixels leave the view (with ``ALIGNMENT = "ecc"``: also when its corners thin out),
which is the only place drift enters.  The alignment starts from the corners' homography while
enough corners live, else from the constant-velocity prediction.
"""
from __future__ import annotations

import cv2
import numpy as np
import scipy.linalg

from .align_ic import Template
from .progress import report

MAX_WIDTH = 640
"""Frames wider than this are tracked at this width (the homographies are rescaled)."""
ECC_WIDTH = 640
MIN_WIDTH = 480
"""Narrower frames are upsampled to MAX_WIDTH: thin court lines align better (measured)."""
"""Width of the intensity alignment (its cost grows with the pixel count)."""
BOX_DILATE = 0.25
"""The person's box grows by this share of its size on each side before masking."""
MIN_BACKGROUND = 0.08
"""Least share of the image that must be background for a frame to be measured."""
MIN_TRACKS = 15
"""Fewest surviving anchor corners for a corner-based homography."""
REANCHOR_SHARE = 0.5
"""A new anchor when fewer than this share of the anchor's corners survive."""
MIN_CORRELATION = 0.6
"""Intensity alignment below this correlation is not trusted (the frame is flagged)."""
REANCHOR_CORRELATION = 0.85
"""Intensity alignment below this correlation moves the anchor on."""
REANCHOR_OVERLAP = 0.6
"""The anchor moves on when fewer than this share of its textured pixels are in view."""
MAX_CORNERS = 300
MAX_SURPRISE = 0.02
"""Largest departure from the constant-velocity prediction of the background's motion, share of
the image width: an alignment caught on the next line of a flat court jumps ~25 px in one
frame of a smooth pan (cmu_002_07 frame 326) and is rejected (the frame is interpolated)."""
MAX_STEP = 0.05
"""Largest background motion between consecutive frames, share of the image width: a
homography implying more (RANSAC on corners sliding along lines, an alignment caught on the
next line of a court) is rejected."""


def background_mask(shape, box, scale=1.0, dilate=BOX_DILATE) -> np.ndarray:
    """(H, W) uint8, 255 outside the person's dilated box (``box`` in original pixels).

    Parameters
    ----------
    shape : tuple (H, W)
    box : array_like of shape (4,) or None
        (x0, y0, x1, y1); None or NaN masks nothing.
    scale : float
        Working size / original size.
    """
    h, w = shape
    mask = np.full((h, w), 255, np.uint8)
    if box is None or not np.all(np.isfinite(box)):
        return mask
    x0, y0, x1, y1 = np.asarray(box, float) * scale
    dx, dy = dilate * (x1 - x0), dilate * (y1 - y0)
    c0, r0 = int(max(0, np.floor(x0 - dx))), int(max(0, np.floor(y0 - dy)))
    c1, r1 = int(min(w, np.ceil(x1 + dx) + 1)), int(min(h, np.ceil(y1 + dy) + 1))
    mask[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = 0
    return mask


def _scaled(H, s):
    """A homography between images of one size -> the same between images scaled by ``s``."""
    o = 0.5 * s - 0.5
    S = np.array([[s, 0, o], [0, s, o], [0, 0, 1.0]])
    return S @ H @ np.linalg.inv(S)


ALIGNMENT = "sparse"
"""The intensity alignment: "sparse" (:mod:`engine.align_ic`) or "ecc" (``cv2.findTransformECC``,
the earlier method, ~20x slower and less accurate on line-only grounds; BENCHMARKS.md)."""
ECC_ITERATIONS = 20
ECC_EPS = 1e-4
ECC_BLUR = 5


def _ecc(template, image, mask, H0):
    """Refine ``H0`` (template -> image) by ECC; (H, correlation) or (None, 0)."""
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, ECC_ITERATIONS, ECC_EPS)
    warp = (np.asarray(H0) / H0[2, 2]).astype(np.float32)
    try:
        rho, warp = cv2.findTransformECC(template, image, warp, cv2.MOTION_HOMOGRAPHY, crit, mask, ECC_BLUR)
    except cv2.error:
        return None, 0.0
    if not np.all(np.isfinite(warp)):
        return None, 0.0
    return warp.astype(np.float64), float(rho)


class _Anchor:
    """A reference frame: its index, homography from frame 0, images and corners."""

    def __init__(self, index, H0, gray, small, mask, small_mask):
        self.index, self.H0, self.gray, self.small, self.small_mask = index, H0, gray, small, small_mask
        self.template = Template(small, small_mask) if ALIGNMENT == "sparse" else None
        pts = cv2.goodFeaturesToTrack(gray, maxCorners=MAX_CORNERS, qualityLevel=0.01,
                                      minDistance=7, mask=mask, blockSize=7)
        self.pts = np.zeros((0, 2), np.float32) if pts is None else pts[:, 0]
        self.cur = self.pts.copy()          # where the corners are in the last measured frame
        self.alive = np.ones(len(self.pts), bool)
        self.H_last = np.eye(3)             # anchor -> last measured frame
        self.H_before = None                # anchor -> the frame before it, when measured
        self.last_frame = index


def _track(anchor, prev_gray, gray, mask):
    """Carry the anchor's live corners from the previous frame into this one."""
    idx = np.flatnonzero(anchor.alive)
    if len(idx) == 0:
        return
    p0 = anchor.cur[idx].reshape(-1, 1, 2)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, p0, None, winSize=(21, 21), maxLevel=3)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, p1, None, winSize=(21, 21), maxLevel=3)
    good = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(pb - p0, axis=2)[:, 0] < 0.5)
    q = p1[:, 0]
    h, w = gray.shape
    inside = (q[:, 0] >= 0) & (q[:, 0] < w - 1) & (q[:, 1] >= 0) & (q[:, 1] < h - 1)
    xi, yi = np.clip(q[:, 0], 0, w - 1).astype(int), np.clip(q[:, 1], 0, h - 1).astype(int)
    good &= inside & (mask[yi, xi] > 0)
    anchor.cur[idx] = q
    anchor.alive[idx[~good]] = False


def _shift(Ha, Hb, shape) -> float:
    """Median distance (px) between where two homographies send a grid of the image."""
    h, w = shape
    ys, xs = np.mgrid[0:h:32, 0:w:32]
    p = np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)]
    qa, qb = p @ Ha.T, p @ Hb.T
    return float(np.median(np.linalg.norm(qa[:, :2] / qa[:, 2:] - qb[:, :2] / qb[:, 2:], axis=1)))


def _from_corners(anchor):
    idx = np.flatnonzero(anchor.alive)
    if len(idx) < MIN_TRACKS:
        return None
    H, inl = cv2.findHomography(anchor.pts[idx], anchor.cur[idx], cv2.RANSAC, 1.0)
    if H is None or inl.sum() < MIN_TRACKS:
        return None
    anchor.alive[idx[inl[:, 0] == 0]] = False
    return H


def _from_intensity(anchor, small, small_mask, s, i):
    """ECC of the anchor onto this frame at the ECC width; (H at working width, rho)."""
    init = _scaled(anchor.H_last, s)
    if anchor.template is not None:
        if anchor.H_before is not None and anchor.last_frame == i - 1:   # constant velocity: thin lines have a narrow basin
            init = _scaled(anchor.H_last @ scipy.linalg.solve(anchor.H_before, anchor.H_last), s)
        H, rho = anchor.template.align(small, small_mask, init)
        return (None, rho) if H is None else (_scaled(H, 1.0 / s), rho)
    carried = cv2.warpPerspective(anchor.small_mask, init, small.shape[::-1], flags=cv2.INTER_NEAREST)
    H, rho = _ecc(anchor.small, small, cv2.bitwise_and(small_mask, carried), init)
    return (None, rho) if H is None else (_scaled(H, 1.0 / s), rho)


def _renew(anchor, rho) -> bool:
    """Whether the anchor moves on after a placed frame aligned with correlation ``rho``."""
    if anchor.template is not None:
        # the intensity alignment carries on without corners: a new anchor only when it
        # weakens or the anchor's pixels leave the view (each new anchor adds drift)
        return rho < REANCHOR_CORRELATION or anchor.template.overlap < REANCHOR_OVERLAP
    return anchor.alive.sum() < max(MIN_TRACKS, REANCHOR_SHARE * len(anchor.pts)) or rho < REANCHOR_CORRELATION


def measure_homographies(source, boxes, progress=None):
    """Homographies frame 0 -> frame i of the background.

    Parameters
    ----------
    source : FrameSource
    boxes : ndarray of shape (N, 4)
        The person's box (x0, y0, x1, y1) per frame, original pixels; NaN rows mask nothing.
    progress : callable, optional

    Returns
    -------
    H : ndarray of shape (N, 3, 3)
        Pixels of the video's own size; identity on frames not measured.
    ok : ndarray of shape (N,) bool
    reasons : dict
        Frame -> why it was not measured.
    """
    n = len(source)
    w, _ = source.size
    scale = MAX_WIDTH / float(w) if w < MIN_WIDTH else min(1.0, MAX_WIDTH / float(w))
    s_ecc = min(1.0, ECC_WIDTH / (w * scale))
    H = np.repeat(np.eye(3)[None], n, axis=0)
    ok = np.zeros(n, bool)
    reasons, anchor, prev_gray = {}, None, None
    placed = []                         # (frame, H from frame 0) of the last measured frames
    label = "camera motion"
    report(progress, 0, n, label)
    for i, image in source:
        if (i + 1) % 10 == 0:
            report(progress, i, n, label)
        if image is None:
            reasons[i] = "does not decode"
            continue
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if scale != 1.0:
            gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        mask = background_mask(gray.shape, boxes[i], scale)
        small = cv2.resize(gray, None, fx=s_ecc, fy=s_ecc, interpolation=cv2.INTER_AREA) \
            if s_ecc != 1.0 else gray
        small_mask = cv2.resize(mask, small.shape[::-1], interpolation=cv2.INTER_NEAREST)
        if mask.mean() / 255.0 < MIN_BACKGROUND:
            reasons[i] = "the person fills the frame (too little background)"
            continue
        if anchor is None:
            if i > 0:
                reasons[i] = "no measured frame before it"
                continue
            ok[i] = True
            anchor, prev_gray = _Anchor(i, np.eye(3), gray, small, mask, small_mask), gray
            continue
        if anchor.template is None or anchor.alive.sum() >= MIN_TRACKS:
            _track(anchor, prev_gray, gray, mask)   # too few corners left to give a homography
        corners = _from_corners(anchor)
        step = MAX_STEP * gray.shape[1]
        if corners is not None and _shift(corners, anchor.H_last, gray.shape) > step:
            corners = None
        last = anchor.H_last
        if corners is not None:
            anchor.H_last = corners
        # Corners alone slide along the lines of a flat court (aperture): the intensity
        # alignment, started from them, has the last word.
        H_ai, rho = _from_intensity(anchor, small, small_mask, s_ecc, i)
        if H_ai is None or rho < MIN_CORRELATION or _shift(H_ai, last, gray.shape) > step:
            H_ai, rho = corners, 1.0
        anchor.H_last = last
        if H_ai is None:
            reasons[i] = f"background not aligned (intensity correlation {rho:.2f}, too few corners)"
            prev_gray = gray
            continue
        H0i = H_ai @ anchor.H0
        H0i /= H0i[2, 2]
        if len(placed) == 2 and placed[1][0] == i - 1 and placed[0][0] == i - 2:
            predicted = placed[1][1] @ np.linalg.solve(placed[0][1], placed[1][1])
            if _shift(H0i, predicted, gray.shape) > MAX_SURPRISE * gray.shape[1]:
                reasons[i] = "the background jumped against the motion so far (alignment slipped)"
                prev_gray = gray            # the corners were tracked into this frame
                continue
        H[i], ok[i] = H0i, True
        placed = (placed + [(i, H0i)])[-2:]
        anchor.H_before = anchor.H_last if anchor.last_frame == i - 1 else None
        anchor.H_last, anchor.last_frame, prev_gray = H_ai, i, gray
        if _renew(anchor, rho):
            anchor = _Anchor(i, H[i].copy(), gray, small, mask, small_mask)
    report(progress, n, n, label)
    if scale != 1.0:
        H = np.stack([_scaled(h_, 1.0 / scale) for h_ in H])
        H /= H[:, 2:3, 2:3]
    return H, ok, reasons
