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

import json
from collections import deque
from dataclasses import dataclass, field, fields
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

VERSION = 1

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
TAU = 3.0            # the motion cost saturates at 3 sigma (truncated quadratic)
MISS_SCORE = 0.15    # a candidate weaker than this share of the set-up response is worth
                     # less than declaring the target missing for that frame
FOLLOW_SCORE = 0.5   # the on-line follower trusts only detections this strong
N_CANDIDATES = 8     # per target and frame
MAX_FOOT_SPREAD = 0.9  # feet further apart than 0.9 H in the image are not one person's
LOST_GRACE = 3       # frames of low confidence before the search widens to the whole frame


@dataclass
class HeadFeetModel:
    """What the set-up frame teaches about the subject.

    Attributes
    ----------
    head_hist, feet_hist : ndarray of shape (BL, BA, BB), float32
        P(target | Lab colour) in [0, 255], the target patch against the rest of the frame.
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
        Head or a foot not found; its position is interpolated from the neighbouring frames.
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


def _ratio_histogram(lab: np.ndarray, fg: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """P(fg | colour) from a target patch against background pixels, in [0, 255]."""
    h_fg = cv2.calcHist([lab], [0, 1, 2], fg, list(_LAB_BINS), _LAB_RANGES)
    h_bg = cv2.calcHist([lab], [0, 1, 2], bg, list(_LAB_BINS), _LAB_RANGES)
    # A patch of a few hundred pixels leaves most bins empty: spread each count over its
    # neighbours so that slightly different shading of the same colour still scores.
    h_fg = ndimage.gaussian_filter(h_fg / max(h_fg.sum(), 1.0), 0.7, mode="constant")
    h_bg = ndimage.gaussian_filter(h_bg / max(h_bg.sum(), 1.0), 0.7, mode="constant")
    post = h_fg / (h_fg + h_bg + 1e-12)
    post[h_fg < 1e-4 * h_fg.max()] = 0.0  # colours never seen on the target
    return (255.0 * post).astype(np.float32)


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
    lab = cv2.cvtColor(image, cv2.COLOR_BGR2Lab)
    r_head, r_foot = HEAD_RADIUS * height, FOOT_RADIUS * height
    head_fg = _disc_mask(image.shape, [setup["head"]], 0.8 * r_head)
    feet_fg = _disc_mask(image.shape, [setup["l_foot"], setup["r_foot"]], 0.8 * r_foot)
    # Background: everything but a margin around the marked patch, so that the patch's own
    # rim (partly background, partly target) counts for neither.
    head_bg = cv2.bitwise_not(_disc_mask(image.shape, [setup["head"]], 1.5 * r_head))
    feet_bg = cv2.bitwise_not(_disc_mask(image.shape, [setup["l_foot"], setup["r_foot"]], 1.5 * r_foot))
    model = HeadFeetModel(_ratio_histogram(lab, head_fg, head_bg), _ratio_histogram(lab, feet_fg, feet_bg),
                          height, 1.0, 1.0, dict(setup), (image.shape[1], image.shape[0]))
    # Reference responses: the strongest FRST peak near each mark on the set-up frame.
    cand = detect_candidates(image, model, height)
    marks = {"head": np.asarray([setup["head"]], float),
             "feet": np.asarray([setup["l_foot"], setup["r_foot"]], float)}
    for name, radius in (("head", r_head), ("feet", 2 * r_foot)):
        pos, score = getattr(cand, name), getattr(cand, name + "_score")
        d = np.linalg.norm(pos[None, :, :] - marks[name][:, None, :], axis=2)  # (marks, K)
        near = np.where(d < radius, score[None, :], 0.0).max(axis=1)
        if not np.all(near > 0):
            raise EngineError(f"set-up frame {setup['frame']}: no round {name}-coloured blob at the "
                              f"marked {name} (check the marks sit on the {name})")
        setattr(model, name + "_ref", float(near.mean()))
    return model


# ---------------------------------------------------------------------------------------
# candidates of one frame

def _radii(radius: float) -> list:
    return sorted({max(1, int(round(radius * s))) for s in RADIUS_SPREAD})


def _peaks(S: np.ndarray, radius: float, k: int):
    """Top-k local maxima of S, each refined to the S-weighted centroid around it.

    An ellipse's FRST response has twin maxima at its centres of curvature; mean-shift
    over a box of the expected size pulls them back to the ellipse's centre.
    """
    size = 2 * max(int(round(radius)), 1) + 1
    kernel = np.ones((size, size), np.uint8)  # square: dilation is separable, hence fast
    S32 = S.astype(np.float32)
    is_peak = (S32 >= cv2.dilate(S32, kernel)) & (S32 > 0)
    ys, xs = np.nonzero(is_peak)
    if ys.size == 0:
        return np.zeros((0, 2)), np.zeros(0)
    order = np.argsort(-S32[ys, xs], kind="stable")[:k]
    ys, xs = ys[order], xs[order]
    pos = np.clip(S32, 0, None)
    h, w = S.shape
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    box = (size, size)
    wsum = cv2.boxFilter(pos, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    wx = cv2.boxFilter(pos * gx, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    wy = cv2.boxFilter(pos * gy, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    # A few mean-shift steps: each moves the point to the centroid of the box around it.
    cx, cy = xs.astype(float), ys.astype(float)
    for _ in range(3):
        iy, ix = np.clip(np.rint(cy).astype(np.intp), 0, h - 1), np.clip(np.rint(cx).astype(np.intp), 0, w - 1)
        ws = wsum[iy, ix]
        ok = ws > 0
        cx = np.where(ok, wx[iy, ix] / np.where(ok, ws, 1.0), cx)
        cy = np.where(ok, wy[iy, ix] / np.where(ok, ws, 1.0), cy)
    return np.stack([cx, cy], axis=1), S[ys, xs].astype(float)


def _pad(pos: np.ndarray, score: np.ndarray, k: int):
    out_p, out_s = np.full((k, 2), np.nan), np.zeros(k)
    out_p[:len(pos)], out_s[:len(score)] = pos[:k], score[:k]
    return out_p, out_s


def detect_candidates(image: np.ndarray, model: HeadFeetModel, prev_scale: float,
                      window=None, k: int = N_CANDIDATES) -> FrameCandidates:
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

    Returns
    -------
    FrameCandidates
        Positions in full-image pixels; scores as shares of the set-up responses.
    """
    h, w = image.shape[:2]
    if window is None:
        x0, y0, x1, y1 = 0, 0, w, h
    else:
        x0, y0 = (int(max(0, np.floor(v))) for v in window[:2])
        x1, y1 = int(min(w, np.ceil(window[2]))), int(min(h, np.ceil(window[3])))
    scale = float(prev_scale)
    shrink = max(1.0, FOOT_RADIUS * scale / FOOT_RADIUS_WORK)
    cw, ch = int(round((x1 - x0) / shrink)), int(round((y1 - y0) / shrink))
    r_head, r_foot = HEAD_RADIUS * scale / shrink, FOOT_RADIUS * scale / shrink
    if min(cw, ch) < 2 * r_head + 2:  # window too small to hold a head: nothing to find
        return FrameCandidates.empty(scale, k)
    lab = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2Lab)
    found = {}
    for name, hist, radius, ref in (("head", model.head_hist, r_head, model.head_ref),
                                    ("feet", model.feet_hist, r_foot, model.feet_ref)):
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
        found[name] = _pad(pos, score / ref, k)
    return FrameCandidates(*found["head"], *found["feet"], scale, np.array([x0, y0, x1, y1], float))


# ---------------------------------------------------------------------------------------
# the temporally consistent path

def _unary(score: np.ndarray) -> np.ndarray:
    """Cost of a candidate from its relative score; inf where absent."""
    with np.errstate(divide="ignore"):
        return np.where(score > 0, np.maximum(0.0, -np.log(np.maximum(score, 1e-12))), np.inf)


def _viterbi(pos, unary, sigma, start):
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
    D = np.full(S, np.inf)
    D[start] = 0.0
    P = pos[0].copy()                      # (S, m, 2) last real position along the best path
    V = np.zeros((S, m, 2))                # velocity (px per frame) along the best path
    G = np.zeros((S, m))                   # frames since that position
    back = np.zeros((T, S), np.intp)
    motion = np.zeros((T, S, m))
    tau2 = TAU ** 2
    for t in range(1, T):
        X = pos[t]                                            # (S, m, 2)
        ahead = (G + 1.0)[:, :, None]
        pred = P + DAMPING * V * ahead                        # (S_prev, m, 2)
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
        V = np.where(miss, V[bp], (X - P[bp]) / ahead[bp])
        P = np.where(miss, P[bp], X)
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
    # Both feet on one candidate: feet side by side merge into one blob.  It costs half a
    # 'missing', so two distinct good candidates are preferred and the motion decides.
    unary = np.where((li == ri) & (li < K), u[:, li] - 0.5 * np.log(MISS_SCORE), u[:, li] + u[:, ri])
    scale = np.array([c.scale for c in cands])
    spread = np.linalg.norm(pos[:, :, 0] - pos[:, :, 1], axis=-1)  # NaN if one is missing
    unary = np.where(spread > MAX_FOOT_SPREAD * scale[:, None], np.inf, unary)
    return pos, unary, li, ri


def _run_both_ways(pos, unary, sigma, frame, start_state):
    """Viterbi forward and backward from the set-up frame; the path over all T frames."""
    T, m = len(pos), pos.shape[2]
    path, motion = np.zeros(T, np.intp), np.zeros((T, m))
    path[frame:], motion[frame:] = _viterbi(pos[frame:], unary[frame:], sigma[frame:], start_state)
    if frame > 0:
        bwd, bmotion = _viterbi(pos[frame::-1], unary[frame::-1], sigma[frame::-1], start_state)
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
    cands = list(candidates)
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

    # feet: the set-up pair is (candidate 0 = left mark, candidate 1 = right mark)
    fpos, funary, li, ri = _feet_states(cands)
    start = int(np.flatnonzero((li == 0) & (ri == 1))[0])
    fpath, feet_motion = _run_both_ways(fpos, funary, SIGMA_FOOT * scale * per_frame, frame, start)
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
    confidence = np.minimum(c_head, c_feet.min(axis=1))

    head = _fill(head, head_lost)
    feet = np.stack([_fill(feet[:, j], feet_lost[:, j]) for j in range(2)], axis=1)
    lost = head_lost | feet_lost.any(axis=1)
    bbox = body_box(head, feet, scale, size)
    return Localisation(head, feet, bbox, confidence, lost, scale, head_lost, feet_lost)


# ---------------------------------------------------------------------------------------
# streaming over a video

class _Follower:
    """On-line greedy estimate of head, feet and scale, to place the next search window.

    The final positions come from :func:`track`; this only keeps the search near the
    subject and the FRST radii at the subject's current scale.
    """

    def __init__(self, setup: dict, height: float, fps: float, size):
        self.head = np.asarray(setup["head"], float)
        self.feet = np.array([setup["l_foot"], setup["r_foot"]], float)
        self.height0 = height
        self.scale = height
        self.misses = LOST_GRACE  # start with a full-frame search
        self.per_frame = 30.0 / fps
        self.size = size
        self.recent = deque(maxlen=max(int(round(2 * fps)), 5))  # ~2 s of height measurements

    def window(self):
        if self.misses >= LOST_GRACE:
            return None
        box = body_box(self.head[None], self.feet[None], np.array([self.scale]), self.size)[0]
        pad = 0.25 * self.scale * (1 + self.misses)
        return box + [-pad, -pad, pad, pad]

    def update(self, c: FrameCandidates) -> None:
        g = self.misses + 1
        if self.misses >= LOST_GRACE:
            g *= 10  # after a loss the subject may be anywhere; nearness only breaks ties
        sh = SIGMA_HEAD * self.scale * self.per_frame * g
        sf = SIGMA_FOOT * self.scale * self.per_frame * g

        def cost(score, pos, last, sigma):
            return _unary(score) + np.minimum(((pos - last) ** 2).sum(-1) / sigma ** 2, TAU ** 2)
        uh = cost(c.head_score, c.head, self.head, sh)
        ul = cost(c.feet_score, c.feet, self.feet[0], sf)
        ur = cost(c.feet_score, c.feet, self.feet[1], sf)
        uh, ul, ur = (np.nan_to_num(u, nan=np.inf) for u in (uh, ul, ur))
        pair = ul[:, None] + ur[None, :]
        np.fill_diagonal(pair, np.inf)
        # Follow only clear detections (half the set-up response or more, within 2 sigma of
        # where the target was): a wrong lock would drag the window and the scale with it.
        good_limit = -np.log(FOLLOW_SCORE) + 4.0
        kh = int(np.argmin(uh))
        il, ir = np.unravel_index(int(np.argmin(pair)), pair.shape)
        ok_head = uh[kh] < good_limit and c.head_score[kh] >= FOLLOW_SCORE
        ok_feet = (pair[il, ir] < 2 * good_limit and min(c.feet_score[il], c.feet_score[ir]) >= FOLLOW_SCORE)
        if ok_head:
            self.head = c.head[kh]
        if ok_feet:
            self.feet = c.feet[[il, ir]]
        if ok_head and ok_feet:
            self.misses = 0
            self.recent.append(np.linalg.norm(self.head - self.feet.mean(0)) / HEAD_TO_FEET)
            # Upright frames give the height; crouches shorten head-to-feet, so take a high
            # quantile of the last ~2 s, and let it move at most 2% a frame (zoom is slow).
            h = float(np.quantile(self.recent, 0.75))
            self.scale = float(np.clip(h, self.scale * 0.98, self.scale * 1.02))
            self.scale = float(np.clip(self.scale, 0.5 * self.height0, 2.0 * self.height0))
        else:
            self.misses += 1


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
    model = learn_head_feet(source.read(frame), setup)
    follow = _Follower(setup, model.height, source.fps, source.size)
    cands = []
    label = "localising head and feet"
    report(progress, 0, N, label)
    for i, image in source:
        if image is None:
            c = FrameCandidates.empty(follow.scale)
            follow.misses += 1
        else:
            c = detect_candidates(image, model, follow.scale, follow.window())
            follow.update(c)
        cands.append(c)
        if (i + 1) % 10 == 0 or i + 1 == N:
            report(progress, i + 1, N, label)
    loc = track(cands, setup, source.fps, source.size)
    if cache is not None:
        save_localisation(loc, cache, key)
    return loc
