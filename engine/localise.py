"""Subject localisation (paper section 4.1): head and feet in every frame.

Colour models of the head and of the feet are learnt from one set-up frame where the head
and both feet are marked.  In each frame the colours are back-projected, low-pass
filtered, and the fast radial symmetry transform (:mod:`engine.frst`) picks round and
elliptical blobs of the person's head and shoe scale as candidates.  The most temporally
consistent path through the candidates (a Viterbi trellis with a "missing" state and a
truncated-quadratic motion cost, method notes section 4) gives the head, and a second
trellis over ordered candidate pairs gives the left and right foot, their identity carried
by continuity from the set-up frame.  A bounding box follows from the head, the feet and
body proportions.

Every length is a fraction of the person's image height ``H`` (px), first estimated from
the set-up marks and then followed from frame to frame, so nothing depends on a clip's
resolution or on how far the camera is.

Stages: :func:`learn_head_feet` (set-up frame), :func:`detect_candidates` (one frame),
:func:`track` (the whole sequence), and :func:`localise` streaming over a frame source.
"""
from __future__ import annotations

import dataclasses
import json
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Optional, Sequence

import cv2
import numpy as np
from scipy import ndimage

from . import EngineError
from .annotations import SETUP_MARKS
from .fileio import atomic_savez
from .frst import radial_symmetry
from .progress import report

VERSION = 2  # 2: feet keep their sides through a merged blob

# Body proportions as fractions of standing height H (Winter 2009, Fig. 4.1, as in
# skeleton.py): the head spans chin 0.870 H to crown 1.0 H, so its centre sits at ~0.935 H
# and its radius is ~0.065 H; shoes are ~0.055 H wide and 0.152 H long, which seen from an
# elevated camera is a blob of equivalent radius ~0.035 H centred ~0.03 H above the floor.
HEAD_RADIUS = 0.065
FOOT_RADIUS = 0.035
HEAD_TO_FEET = 0.935 - 0.03
# FRST radii around each expected radius: covers a head seen from the side (an ellipse)
# and a shoe seen end-on or side-on, and the scale error of the running height estimate.
RADIUS_SPREAD = (0.75, 1.0, 1.33)
# Working resolution: the image is shrunk so a shoe is this many pixels in radius.  FRST
# cost falls with the square of the shrink, and 4 px still resolves a disc's centre.
FOOT_RADIUS_WORK = 4.0
# Motion per frame at 30 fps, as a fraction of H: a head moves ~1-2 m/s in sport (0.02-
# 0.04 H per frame for a 1.7 m person), a foot up to twice that in a step or a lunge.
SIGMA_HEAD = 0.04
SIGMA_FOOT = 0.06
DAMPING = 0.8        # share of the last velocity expected to go on (feet stop abruptly)
VELOCITY_MEMORY = 0.5  # exponential smoothing of the velocity, per frame
TAU = 3.0            # the motion cost saturates at 3 sigma (truncated quadratic)
MISS_SCORE = 0.15    # a candidate weaker than this share of the set-up response is worth
                     # less than declaring the target missing for that frame
FOLLOW_SCORE = 0.5   # the on-line follower trusts only detections this strong
N_CANDIDATES = 8     # per target and frame
FEET_BELOW_HEAD = 0.4  # a foot's centre lies at least this far (x H) below the head's: hip height
MAX_FOOT_SPREAD = 0.9  # feet further apart than 0.9 H in the image are not one person's
LOST_GRACE = 3       # frames of low confidence before the search widens to the whole frame


@dataclass
class HeadFeetModel:
    """What the set-up frame teaches about the subject.

    Attributes
    ----------
    head_hist, feet_hist : ndarray of shape (BL, BA, BB), float32
        P(target | Lab colour) in [0, 255]: the marked patch against the rest of the frame
        and the rest of the subject.
    height : float
        Person's image height H (px) at the set-up frame.
    head_ref, feet_ref : float
        FRST response at the marked head / mean of the marked feet, on the set-up frame:
        candidate scores are shares of these.
    setup : dict
        ``{"frame", "head", "l_foot", "r_foot"}`` as given.
    image_size : tuple (w, h)
    """
    head_hist: np.ndarray
    feet_hist: np.ndarray
    height: float
    head_ref: float
    feet_ref: float
    setup: dict
    image_size: tuple


@dataclass
class FrameCandidates:
    """Head and foot candidates of one frame, strongest first; rows beyond the found ones are NaN.

    Attributes
    ----------
    head, feet : ndarray of shape (K, 2)
        Candidate centres, px.
    head_score, feet_score : ndarray of shape (K,)
        FRST response as a share of the set-up frame's response (1 = as strong); 0 where absent.
    scale : float
        Person's image height H (px) used for this frame.
    window : ndarray of shape (4,)
        x0, y0, x1, y1 of the searched region.
    """
    head: np.ndarray
    head_score: np.ndarray
    feet: np.ndarray
    feet_score: np.ndarray
    scale: float
    window: np.ndarray

    @classmethod
    def empty(cls, scale: float, k: int = N_CANDIDATES) -> "FrameCandidates":
        """No candidates (a frame that failed to decode)."""
        nan = np.full((k, 2), np.nan)
        return cls(nan, np.zeros(k), nan.copy(), np.zeros(k), float(scale), np.zeros(4))


@dataclass
class Localisation:
    """Head, feet and bounding box of the subject in every frame.

    Attributes
    ----------
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
        Row 0 the left foot, row 1 the right (the subject's own).
    bbox : ndarray of shape (N, 4)
        x0, y0, x1, y1, clipped to the image.
    confidence : ndarray of shape (N,)
        In [0, 1]; 0 where lost.
    lost : ndarray of shape (N,), bool
        The head or both feet not found: positions interpolated from the neighbouring
        frames.  A single hidden foot is flagged in ``feet_lost`` only (and filled likewise).
    scale : ndarray of shape (N,)
        Person's image height H (px) followed over time.
    head_lost : ndarray of shape (N,), bool
    feet_lost : ndarray of shape (N, 2), bool
    """
    head: np.ndarray
    feet: np.ndarray
    bbox: np.ndarray
    confidence: np.ndarray
    lost: np.ndarray
    scale: np.ndarray
    head_lost: np.ndarray
    feet_lost: np.ndarray

    def __len__(self) -> int:
        return len(self.head)

    def arrays(self) -> dict:
        """The fields as a dict of arrays (for ``np.savez``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------------------------
# colour models

_LAB_BINS = (8, 16, 16)  # lightness coarsely (shading varies), chroma finely
_LAB_RANGES = [0, 256, 0, 256, 0, 256]


def _disc_mask(shape, centres, radius) -> np.ndarray:
    mask = np.zeros(shape[:2], np.uint8)
    for c in centres:
        cv2.circle(mask, (int(round(c[0])), int(round(c[1]))), max(int(round(radius)), 1), 255, -1)
    return mask


def _bin_index(lab: np.ndarray) -> np.ndarray:
    """(H, W) flat histogram bin of each pixel, the uniform binning calcBackProject uses."""
    q = lab >> np.array([5, 4, 4], np.uint8)  # 256 / 8 and 256 / 16 levels per bin
    return (q[..., 0].astype(np.intp) * _LAB_BINS[1] + q[..., 1]) * _LAB_BINS[2] + q[..., 2]


def _histogram(bins: np.ndarray, weights: np.ndarray) -> np.ndarray:
    h = np.bincount(bins.ravel(), weights=weights.ravel(), minlength=int(np.prod(_LAB_BINS)))
    h = h.reshape(_LAB_BINS) / max(h.sum(), 1e-12)
    # A patch of a few hundred pixels leaves most bins empty: spread each count over its
    # neighbours in lightness, so that the same colour under other shading still scores;
    # hardly in chroma, where a neighbouring bin is another material (white shoe, cream
    # racket strings) and the patch's own pixels already show its noise.
    return ndimage.gaussian_filter(h, (0.7, 0.35, 0.35), mode="constant")


def _ratio_histogram(bins: np.ndarray, fg: np.ndarray, bg: Sequence[np.ndarray]) -> np.ndarray:
    """P(target | colour) in [0, 255]: target pixel weights against background weights.

    ``bg`` is a list of weight images, each normalised on its own, so that a small but
    telling background (the rest of the subject) counts as much as the whole frame.
    """
    h_fg = _histogram(bins, fg)
    h_bg = np.mean([_histogram(bins, b) for b in bg], axis=0)
    post = h_fg / (h_fg + h_bg + 1e-12)
    post[h_fg < 1e-3 * h_fg.max()] = 0.0  # colours hardly seen on the target
    return (255.0 * post).astype(np.float32)


def _kernel_weights(shape, centres, radius) -> np.ndarray:
    """Epanechnikov weights within ``radius`` of each centre: the patch's middle counts most,
    its rim (partly background, partly a neighbouring body part) least."""
    h, w = shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w))
    for c in centres:
        d2 = ((xs - c[0]) ** 2 + (ys - c[1]) ** 2) / max(radius, 1.0) ** 2
        out += np.clip(1.0 - d2, 0.0, None)
    return out


def _body_strip(shape, setup: dict, height: float) -> np.ndarray:
    """(H, W) uint8 mask of a band from the head to the feet, 0.2 H wide (torso width)."""
    mask = np.zeros(shape[:2], np.uint8)
    feet = (np.asarray(setup["l_foot"], float) + np.asarray(setup["r_foot"], float)) / 2
    a = tuple(int(round(v)) for v in setup["head"])
    b = tuple(int(round(v)) for v in feet)
    cv2.line(mask, a, b, 255, max(int(round(0.2 * height)), 1))
    return mask


def estimate_height(setup: dict) -> float:
    """Person's image height (px) from the set-up marks: head centre to mid-feet / 0.905."""
    head = np.asarray(setup["head"], float)
    feet = (np.asarray(setup["l_foot"], float) + np.asarray(setup["r_foot"], float)) / 2
    return float(np.linalg.norm(head - feet) / HEAD_TO_FEET)


def _check_setup(image: Optional[np.ndarray], setup: dict, where: str = "set-up") -> None:
    if setup is None:
        raise EngineError(f"{where}: no set-up marks (head, l_foot, r_foot) given")
    missing = [m for m in ("frame",) + SETUP_MARKS if m not in setup or setup[m] is None]
    if missing:
        raise EngineError(f"{where}: set-up lacks {missing}")
    frame = setup["frame"]
    if image is None:
        raise EngineError(f"{where}: set-up frame {frame} cannot be decoded")
    h, w = image.shape[:2]
    for m in SETUP_MARKS:
        x, y = (float(v) for v in setup[m])
        if not (np.isfinite(x) and np.isfinite(y) and 0 <= x < w and 0 <= y < h):
            raise EngineError(f"{where}: set-up mark {m} ({x:.1f}, {y:.1f}) of frame {frame} "
                              f"is outside the {w}x{h} image")
    if estimate_height(setup) < 10:
        raise EngineError(f"{where}: set-up marks of frame {frame} put the head and feet "
                          f"only {estimate_height(setup) * HEAD_TO_FEET:.1f} px apart")


def learn_head_feet(image: np.ndarray, setup: dict) -> HeadFeetModel:
    """Learn the head and feet colour models and responses from the set-up frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
        The set-up frame.
    setup : dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}`` px.

    Returns
    -------
    HeadFeetModel

    Raises
    ------
    EngineError
        A mark outside the image (naming the mark and frame), or marks too close together.
    """
    _check_setup(image, setup)
    height = estimate_height(setup)
    bins = _bin_index(cv2.cvtColor(image, cv2.COLOR_BGR2Lab))
    r_head, r_foot = HEAD_RADIUS * height, FOOT_RADIUS * height
    heads, feet = [setup["head"]], [setup["l_foot"], setup["r_foot"]]
    body = _body_strip(image.shape, setup, height) > 0
    hists = []
    for marks, radius in ((heads, r_head), (feet, r_foot)):
        # Background: the frame and, weighted as much, the rest of the subject (a foot
        # patch holds some leg, a head patch some neck), both without a margin around the
        # marked patches, whose rim is partly target and partly not.
        keep = _disc_mask(image.shape, marks, 1.5 * radius) == 0
        hists.append(_ratio_histogram(bins, _kernel_weights(image.shape, marks, radius),
                                      [keep.astype(float), (keep & body).astype(float)]))
    model = HeadFeetModel(hists[0], hists[1], height, 1.0, 1.0, dict(setup), (image.shape[1], image.shape[0]))
    # Reference responses: the strongest FRST peak near each mark on the set-up frame.
    cand = detect_candidates(image, model, height)
    marks = {"head": np.asarray([setup["head"]], float),
             "feet": np.asarray([setup["l_foot"], setup["r_foot"]], float)}
    for name, radius in (("head", r_head), ("feet", 2 * r_foot)):
        pos, score = getattr(cand, name), getattr(cand, name + "_score")
        d = np.linalg.norm(pos[None, :, :] - marks[name][:, None, :], axis=2)  # (marks, K)
        near = np.where(d < radius, score[None, :], 0.0).max(axis=1)
        if not np.any(near > 0):  # one foot merged into a line or the other foot is tolerated
            raise EngineError(f"set-up frame {setup['frame']}: no round {name}-coloured blob at the "
                              f"marked {name}; check the marks sit on the {name}, or choose a set-up "
                              f"frame where the {name} is in plain view")
        setattr(model, name + "_ref", float(near[near > 0].mean()))
    return model


# ---------------------------------------------------------------------------------------
# candidates of one frame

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
    feet = _blobs(image, fb, model.feet_hist, FOOT_RADIUS * scale, shrink, model.feet_ref, k)
    union = np.array([min(hb[0], fb[0]), min(hb[1], fb[1]), max(hb[2], fb[2]), max(hb[3], fb[3])], float)
    return FrameCandidates(*head, *feet, scale, union)


# ---------------------------------------------------------------------------------------
# the temporally consistent path

def _unary(score: np.ndarray) -> np.ndarray:
    """Cost of a candidate from its relative score; inf where absent."""
    with np.errstate(divide="ignore"):
        return np.where(score > 0, np.maximum(0.0, -np.log(np.maximum(score, 1e-12))), np.inf)


def _viterbi(pos, unary, sigma, start, blurred=None, radius=None):
    """Best path through a trellis whose states are tuples of candidate positions.

    Parameters
    ----------
    pos : ndarray of shape (T, S, m, 2)
        Position of each state's m components; NaN for a component declared missing.
    unary : ndarray of shape (T, S)
        Cost of each state (inf where the state does not exist that frame).
    sigma : ndarray of shape (T,)
        Expected per-frame motion (px) of a component.
    start : int
        The only state allowed at t = 0 (the set-up frame's marks).  A missing component
        costs its share of ``unary`` (the 'missing' score) and no motion.
    blurred : ndarray of shape (T, S), bool, optional
        States whose components share one merged blob (both feet on one candidate): the
        blob gives the pair's place, not each component's, so the components keep their
        predicted offsets from the pair's middle (cut to ``radius``) and their common
        velocity.
    radius : ndarray of shape (T,), optional
        Largest offset (px) of a component from a merged blob's centre: one foot radius.

    Returns
    -------
    path : ndarray of shape (T,), int
    motion : ndarray of shape (T, m)
        Motion cost of each component on the chosen path (0 where missing).

    Notes
    -----
    Motion is scored against a damped constant-velocity prediction, so two feet that pass
    each other keep their identities.  Position, velocity and the frames since the last
    detection are carried along the best path into each state (a missing component keeps
    them), so re-acquiring a target after g missing frames costs the motion over g + 1
    frames.  Carrying them is the usual approximation that keeps the trellis first-order.
    """
    T, S, m, _ = pos.shape
    blurred = np.zeros((T, S), bool) if blurred is None else np.asarray(blurred, bool)
    radius = np.zeros(T) if radius is None else np.asarray(radius, float)
    D = np.full(S, np.inf)
    D[start] = 0.0
    P = pos[0].copy()                      # (S, m, 2) last position along the best path
    V = np.zeros((S, m, 2))                # velocity (px per frame) along the best path
    G = np.zeros((S, m))                   # frames since that position
    back = np.zeros((T, S), np.intp)
    motion = np.zeros((T, S, m))
    tau2 = TAU ** 2
    for t in range(1, T):
        X = pos[t]                                            # (S, m, 2)
        bl = blurred[t]                                       # (S,)
        ahead = (G + 1.0)[:, :, None]
        # DAMPING is the share of the velocity that goes on each frame, so over g + 1
        # unseen frames the displacement is V (d + d^2 + ... + d^(g+1)): a hidden foot
        # comes to rest within a few frames instead of drifting off at constant speed.
        pred = P + V * (DAMPING * (1.0 - DAMPING ** ahead) / (1.0 - DAMPING))  # (S_prev, m, 2)
        # A merged blob shows where the pair is, not which foot is on which side.  Its motion
        # cost is still scored at the blob itself (so it is chosen only where both feet's own
        # motion leads onto it, not to explain a foot hidden further off), but each foot is
        # then placed at the blob plus its predicted offset from the pair's middle, cut to
        # one foot radius (both shoes inside one blob): the feet leave the merge on the sides
        # they were on or heading for, not wherever the blob's two halves happen to be.
        off = pred - pred.mean(axis=1, keepdims=True)                # (S_prev, m, 2)
        n_off = np.linalg.norm(off, axis=-1, keepdims=True)
        off = np.nan_to_num(off * np.minimum(1.0, radius[t] / np.maximum(n_off, 1e-9)))
        d2 = ((X[None, :, :, :] - pred[:, None, :, :]) ** 2).sum(-1)  # (S_prev, S, m)
        s = sigma[t] * (G[:, None, :] + 1.0)
        cost = np.minimum(d2 / s ** 2, tau2)
        cost = np.where(np.isnan(X[None, :, :, 0]), 0.0, cost)  # going missing: no motion cost
        # A component never seen on this path (NaN position) re-enters at the truncation cost.
        cost = np.where(np.isnan(cost), tau2, cost)               # (S_prev, S, m)
        tot = D[:, None] + cost.sum(-1)
        bp = tot.argmin(axis=0)
        D = unary[t] + tot[bp, np.arange(S)]
        back[t] = bp
        motion[t] = cost[bp, np.arange(S)]
        miss = np.isnan(X[:, :, 0])[:, :, None]
        Xs = np.where(bl[:, None, None], X + off[bp], X)      # (S, m, 2) positions taken
        # Velocity is smoothed over frames, so that one detection jumping inside a blob does
        # not read as motion while a swing that lasts keeps its velocity.  On a merged blob
        # the pair's common velocity is held (the blob centre wanders between the feet), and
        # their relative velocity is read from the offsets: it dies out once the offset is
        # cut at the blob's rim, i.e. when the feet stay together.
        Vb, Pb = V[bp], P[bp]
        upd = VELOCITY_MEMORY * Vb + (1 - VELOCITY_MEMORY) * (Xs - Pb) / ahead[bp]
        if m > 1:
            common = Vb.mean(axis=1, keepdims=True)
            rel = (VELOCITY_MEMORY * (Vb - common) + (1 - VELOCITY_MEMORY)
                   * (off[bp] - (Pb - Pb.mean(axis=1, keepdims=True))))
            upd = np.where(bl[:, None, None], common + np.nan_to_num(rel), upd)
        V = np.where(miss, Vb, np.nan_to_num(upd))
        P = np.where(miss, Pb, Xs)
        G = np.where(miss[:, :, 0], G[bp] + 1.0, 0.0)
    path = np.zeros(T, np.intp)
    path[-1] = int(np.argmin(D))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, motion[np.arange(T), path]


def _head_states(cands: Sequence[FrameCandidates]):
    """(T, K+1, 1, 2) positions and (T, K+1) unary costs; the last state is 'missing'."""
    pos = np.stack([c.head for c in cands])[:, :, None, :]
    T, K = pos.shape[:2]
    pos = np.concatenate([pos, np.full((T, 1, 1, 2), np.nan)], axis=1)
    u = _unary(np.stack([c.head_score for c in cands]))
    unary = np.concatenate([u, np.full((T, 1), -np.log(MISS_SCORE))], axis=1)
    return pos, unary


def _pair_index(K: int):
    """All ordered (left, right) pairs over K candidates plus 'missing' (index K)."""
    a, b = np.meshgrid(np.arange(K + 1), np.arange(K + 1), indexing="ij")
    return a.ravel(), b.ravel()


def _feet_states(cands: Sequence[FrameCandidates]):
    """(T, S, 2, 2) pair positions and (T, S) unary costs, S = (K+1)^2."""
    feet = np.stack([c.feet for c in cands])                      # (T, K, 2)
    T, K = feet.shape[:2]
    feet = np.concatenate([feet, np.full((T, 1, 2), np.nan)], axis=1)
    u = np.concatenate([_unary(np.stack([c.feet_score for c in cands])),
                        np.full((T, 1), -np.log(MISS_SCORE))], axis=1)
    li, ri = _pair_index(K)
    pos = np.stack([feet[:, li], feet[:, ri]], axis=2)             # (T, S, 2, 2)
    # Both feet on one candidate: feet side by side merge into one blob.  It costs a little
    # less than the second foot going missing, so it is chosen only where the second foot's
    # own motion leads onto the blob (within ~0.6 sigma), never as a cheap resting state.
    unary = np.where((li == ri) & (li < K), u[:, li] - 0.8 * np.log(MISS_SCORE), u[:, li] + u[:, ri])
    scale = np.array([c.scale for c in cands])
    spread = np.linalg.norm(pos[:, :, 0] - pos[:, :, 1], axis=-1)  # NaN if one is missing
    unary = np.where(spread > MAX_FOOT_SPREAD * scale[:, None], np.inf, unary)
    return pos, unary, li, ri


def _run_both_ways(pos, unary, sigma, frame, start_state, blurred=None, radius=None):
    """Viterbi forward and backward from the set-up frame; the path over all T frames."""
    T, m = len(pos), pos.shape[2]
    path, motion = np.zeros(T, np.intp), np.zeros((T, m))
    blurred = np.zeros(unary.shape, bool) if blurred is None else blurred
    radius = np.zeros(T) if radius is None else radius
    path[frame:], motion[frame:] = _viterbi(pos[frame:], unary[frame:], sigma[frame:], start_state, blurred[frame:], radius[frame:])
    if frame > 0:
        bwd, bmotion = _viterbi(pos[frame::-1], unary[frame::-1], sigma[frame::-1], start_state,
                                blurred[frame::-1], radius[frame::-1])
        path[:frame + 1], motion[:frame + 1] = bwd[::-1], bmotion[::-1]
    return path, motion


def _fill(values: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Interpolate (T, 2) positions over missing frames (held constant beyond the ends)."""
    out = values.copy()
    t = np.arange(len(values))
    good = ~missing
    for d in range(values.shape[1]):
        out[missing, d] = np.interp(t[missing], t[good], values[good, d])
    return out


def body_box(head: np.ndarray, feet: np.ndarray, scale: np.ndarray, size=None) -> np.ndarray:
    """Subject bounding boxes from head, feet and body proportions.

    Parameters
    ----------
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    scale : ndarray of shape (N,)
        Person's image height H, px.
    size : (w, h), optional
        Clip to the image.

    Returns
    -------
    ndarray of shape (N, 4)
        x0, y0, x1, y1: the head-and-feet extent widened by an arm's reach (0.45 H, plus a
        little for what the hands hold) on each side, the crown (0.065 H above the head
        centre) plus a margin at the top, and the soles plus a margin at the bottom.
    """
    pts = np.concatenate([head[:, None, :], feet], axis=1)     # (N, 3, 2)
    lo, hi = pts.min(axis=1), pts.max(axis=1)
    H = np.asarray(scale, float)
    box = np.stack([lo[:, 0] - 0.5 * H, lo[:, 1] - 0.15 * H, hi[:, 0] + 0.5 * H, hi[:, 1] + 0.08 * H], axis=1)
    if size is not None:
        box[:, [0, 2]] = np.clip(box[:, [0, 2]], 0, size[0])
        box[:, [1, 3]] = np.clip(box[:, [1, 3]], 0, size[1])
    return box


def track(candidates: Sequence[FrameCandidates], setup: dict, fps: float = 30.0, size=None) -> Localisation:
    """The most temporally consistent head and feet path through the candidates.

    Parameters
    ----------
    candidates : sequence of N FrameCandidates
        One per frame.  At the set-up frame the marks are taken as the only candidates.
    setup : dict
        ``{"frame", "head", "l_foot", "r_foot"}``; the left/right identity of the feet is
        carried from here by continuity.
    fps : float
        Frame rate: the allowed motion per frame scales with 30 / fps.
    size : (w, h), optional
        Image size, to clip the bounding boxes.

    Returns
    -------
    Localisation
    """
    N = len(candidates)
    frame = int(setup["frame"])
    if not 0 <= frame < N:
        raise EngineError(f"set-up frame {frame} is outside the sequence of {N} frames")
    cands = [dataclasses.replace(c) for c in candidates]  # scores are edited below
    K = max(len(c.head) for c in cands)
    s = cands[frame]
    marks_feet = np.array([setup["l_foot"], setup["r_foot"]], float)
    anchor = FrameCandidates(np.full((K, 2), np.nan), np.zeros(K), np.full((K, 2), np.nan), np.zeros(K),
                             s.scale, s.window)
    anchor.head[0], anchor.head_score[0] = setup["head"], 1.0
    anchor.feet[:2], anchor.feet_score[:2] = marks_feet, 1.0
    cands[frame] = anchor
    scale = np.array([c.scale for c in cands], float)
    per_frame = 30.0 / float(fps)

    # head
    pos, unary = _head_states(cands)
    path, head_motion = _run_both_ways(pos, unary, SIGMA_HEAD * scale * per_frame, frame, 0)
    head = pos[np.arange(N), path, 0]                   # (N, 2), NaN where missing
    head_lost = np.isnan(head[:, 0])
    head_score = np.where(head_lost, 0.0, np.exp(-unary[np.arange(N), path]))
    head_motion = head_motion[:, 0]

    # feet: the set-up pair is (candidate 0 = left mark, candidate 1 = right mark).  A foot
    # is below the hips (0.935 - 0.530 = 0.405 H under the head centre): round blobs
    # higher up (the neck, a hand, a racket head) are dropped.  A foot kicked above hip
    # height is lost for those frames and filled in.
    head_filled = _fill(head, head_lost)
    for t, c in enumerate(cands):
        if t != frame:
            c.feet_score = np.where(c.feet[:, 1] < head_filled[t, 1] + FEET_BELOW_HEAD * c.scale, 0.0, c.feet_score)
    fpos, funary, li, ri = _feet_states(cands)
    start = int(np.flatnonzero((li == 0) & (ri == 1))[0])
    # Both feet on one merged blob: no velocity can be read there.
    merged = np.broadcast_to((li == ri) & (li < K), funary.shape)
    fpath, feet_motion = _run_both_ways(fpos, funary, SIGMA_FOOT * scale * per_frame, frame, start, merged, FOOT_RADIUS * scale)
    feet = fpos[np.arange(N), fpath]                    # (N, 2, 2)
    feet_lost = np.isnan(feet[:, :, 0])
    fs = np.concatenate([np.stack([c.feet_score for c in cands]), np.zeros((N, 1))], axis=1)
    feet_score = np.stack([fs[np.arange(N), li[fpath]], fs[np.arange(N), ri[fpath]]], axis=1)

    # Confidence: response strength (capped at the set-up frame's) times the likelihood of
    # the motion under a Gaussian twice as wide as sigma (1 at rest, 0.32 at the 3-sigma cap).
    def conf(score, motion):
        return np.clip(score, 0, 1) * np.exp(-motion / 8.0)
    c_head = np.where(head_lost, 0.0, conf(head_score, head_motion))
    c_feet = np.where(feet_lost, 0.0, conf(feet_score, feet_motion))
    # One foot hidden (behind the other leg, merged with it) halves the feet's share.
    confidence = np.minimum(c_head, c_feet.mean(axis=1))

    head = _fill(head, head_lost)
    feet = np.stack([_fill(feet[:, j], feet_lost[:, j]) for j in range(2)], axis=1)
    lost = head_lost | feet_lost.all(axis=1)
    bbox = body_box(head, feet, scale, size)
    return Localisation(head, feet, bbox, confidence, lost, scale, head_lost, feet_lost)


# ---------------------------------------------------------------------------------------
# streaming over a video

class _Follower:
    """On-line greedy estimate of head, feet and scale, to place the next search window.

    The final positions come from :func:`track`; this only keeps the search near the
    subject and the FRST radii at the subject's current scale.
    """

    def __init__(self, model: HeadFeetModel, fps: float, size):
        setup = model.setup
        self.head = np.asarray(setup["head"], float)
        self.feet = np.array([setup["l_foot"], setup["r_foot"]], float)
        self.height0 = self.scale = model.height
        self.misses = LOST_GRACE  # start with a full-frame search
        self.per_frame = 30.0 / fps
        self.size = size
        self.recent = deque(maxlen=max(int(round(2 * fps)), 5))  # ~2 s of height measurements

    def windows(self):
        """(head box, feet box) to search next, or (None, None) for the whole frame."""
        if self.misses >= LOST_GRACE:
            return None, None
        H = self.scale
        pad = 0.1 * H * self.misses  # widen while detections are missing
        hx, hy = self.head
        head = (hx - 0.3 * H - pad, hy - 0.3 * H - pad, hx + 0.3 * H + pad, hy + 0.3 * H + pad)
        # The feet: anywhere below the head within an arm's reach sideways, down to a full
        # body height under the head even if the last feet estimate is stale.
        xs = np.r_[self.feet[:, 0], hx]
        feet = (xs.min() - 0.45 * H - pad, hy + (FEET_BELOW_HEAD - FOOT_RADIUS * 2) * H,
                xs.max() + 0.45 * H + pad, max(self.feet[:, 1].max(), hy + 0.95 * H) + 0.2 * H + pad)
        return head, feet

    def update(self, c: FrameCandidates) -> None:
        g = self.misses + 1
        if self.misses >= LOST_GRACE:
            g *= 10  # after a loss the subject may be anywhere; nearness only breaks ties
        sh = SIGMA_HEAD * self.scale * self.per_frame * g
        sf = SIGMA_FOOT * self.scale * self.per_frame * g

        def cost(score, pos, last, sigma):
            return _unary(score) + np.minimum(((pos - last) ** 2).sum(-1) / sigma ** 2, TAU ** 2)
        uh = cost(c.head_score, c.head, self.head, sh)
        feet_score = np.where(c.feet[:, 1] < self.head[1] + FEET_BELOW_HEAD * self.scale, 0.0, c.feet_score)
        ul = cost(feet_score, c.feet, self.feet[0], sf)
        ur = cost(feet_score, c.feet, self.feet[1], sf)
        uh, ul, ur = (np.where(np.isnan(u), np.inf, u) for u in (uh, ul, ur))
        pair = ul[:, None] + ur[None, :]
        np.fill_diagonal(pair, np.inf)
        # Follow only clear detections (half the set-up response or more, within 2 sigma of
        # where the target was): a wrong lock would drag the window and the scale with it.
        good_limit = -np.log(FOLLOW_SCORE) + 4.0
        kh = int(np.argmin(uh))
        il, ir = np.unravel_index(int(np.argmin(pair)), pair.shape)
        ok_head = uh[kh] < good_limit and c.head_score[kh] >= FOLLOW_SCORE
        ok_feet = (pair[il, ir] < 2 * good_limit and min(feet_score[il], feet_score[ir]) >= FOLLOW_SCORE)
        if ok_head:
            self.head = c.head[kh]
        if ok_feet:
            self.feet = c.feet[[il, ir]]
        # The feet are searched under the head, so following the head is what matters.
        self.misses = 0 if ok_head else self.misses + 1
        if ok_head and ok_feet:
            self.recent.append(np.linalg.norm(self.head - self.feet.mean(0)) / HEAD_TO_FEET)
            # Upright frames give the height; crouches and bends shorten head-to-feet, so
            # take a high quantile of the last ~2 s, and let it move at most 2% a frame
            # (a zoom is slow).  The FRST radii spread (0.75-1.33) absorbs what is left.
            h = float(np.quantile(self.recent, 0.9))
            self.scale = float(np.clip(h, self.scale * 0.98, self.scale * 1.02))
            self.scale = float(np.clip(self.scale, 0.6 * self.height0, 1.6 * self.height0))


def _cache_key(source, setup: dict) -> str:
    path = Path(getattr(source, "path", ""))
    try:
        stamp = path.stat().st_mtime if path.is_file() else max(
            (f.stat().st_mtime for f in path.iterdir()), default=0.0)
    except OSError:
        stamp = 0.0
    return json.dumps({"version": VERSION, "path": str(path), "mtime": stamp, "n": len(source),
                       "start": getattr(source, "start", 0), "size": list(source.size),
                       "fps": float(source.fps),
                       "setup": {k: (v if k == "frame" else [float(x) for x in v]) for k, v in setup.items()
                                 if k in ("frame",) + SETUP_MARKS}}, sort_keys=True)


def load_localisation(path, key: Optional[str] = None) -> Optional[Localisation]:
    """A saved :class:`Localisation`, or None if absent, unreadable or made for another ``key``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if key is not None and str(z["key"]) != key:
                return None
            return Localisation(**{f.name: z[f.name] for f in fields(Localisation)})
    except (OSError, KeyError, ValueError):
        return None


def save_localisation(loc: Localisation, path, key: str = "") -> Path:
    """Write a :class:`Localisation` atomically as ``.npz``."""
    return atomic_savez(path, key=np.array(key), **loc.arrays())


def localise(source, setup: dict, progress=None, cache=None) -> Localisation:
    """Localise the subject's head and feet in every frame of a source.

    Parameters
    ----------
    source : FrameSource
        See :func:`engine.frames.open_frames`.
    setup : dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}``, px, with
        ``frame`` indexing ``source``.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    cache : str or Path, optional
        An ``.npz`` file: reused when it was made from the same source and set-up, else
        (re)written.

    Returns
    -------
    Localisation

    Raises
    ------
    EngineError
        Set-up frame outside the source or undecodable, marks outside the image.
    """
    N = len(source)
    if setup is None:
        raise EngineError(f"{getattr(source, 'path', 'video')}: no set-up marks (head, l_foot, r_foot) given")
    frame = int(setup.get("frame", -1))
    if not 0 <= frame < N:
        raise EngineError(f"{getattr(source, 'path', 'video')}: set-up frame {frame} is outside 0..{N - 1}")
    key = _cache_key(source, setup) if cache is not None else None
    if cache is not None:
        hit = load_localisation(cache, key)
        if hit is not None:
            return hit
    from .setup_check import learn_subject, person_gate  # local surround when the frame-wide colours fail
    model, notes, _ = learn_subject(source.read(frame), setup)
    gate = person_gate(model, notes, source.size)   # cluttered footage: candidates inside the person's box
    follow = _Follower(model, source.fps, source.size)
    cands = []
    label = "localising head and feet"
    report(progress, 0, N, label)
    for i, image in source:
        if image is None:
            c = FrameCandidates.empty(follow.scale)
            follow.misses += 1
        else:
            hw, fw = follow.windows()
            if gate is not None:
                hw, fw = gate.windows(i, image, hw, fw)
            c = detect_candidates(image, model, follow.scale, head_window=hw, feet_window=fw)
            follow.update(c)
        cands.append(c)
        if (i + 1) % 10 == 0 or i + 1 == N:
            report(progress, i + 1, N, label)
    loc = track(cands, setup, source.fps, source.size)
    if cache is not None:
        save_localisation(loc, cache, key)
    return loc
