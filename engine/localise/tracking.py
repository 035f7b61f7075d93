"""The temporally consistent path through the candidates: Viterbi trellises for head and feet."""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from .. import EngineError
from .common import (
    DAMPING, FEET_BELOW_HEAD, FOOT_RADIUS, FrameCandidates, Localisation, MAX_FOOT_SPREAD, MISS_SCORE,
    SIGMA_FOOT, SIGMA_HEAD, TAU, VELOCITY_MEMORY)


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
