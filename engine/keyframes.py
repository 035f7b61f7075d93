"""Keyframe selection from a pose distance matrix (paper section 4.3) and each frame's keyframe (4.4).

A frame ``i`` is *well-represented* by a keyframe ``k`` when ``D(k, i) < beta``; the set of
well-represented frames is W.  Frames between two well-represented frames fewer than ``T``
frames apart can be interpolated (the set J).  Keyframes are added greedily, each time the one
that minimises the cost ``C_K`` of equation (2) (every frame's distance to its previous plus its
next well-represented frame), until ``|W u J| >= alpha * N`` (equation (1)).

Ends of the sequence in ``C_K``: a frame with no well-represented frame before it (after it)
counts its distance to a virtual well-represented frame at index ``-1`` (at ``N``).  An uncovered
stretch of ``e`` frames at either end then costs about ``e**2``, the same as an uncovered gap of
``e`` frames in the middle, so the greedy neither neglects nor over-weights the ends; with no
keyframes ``C_K = N (N + 1)``, the largest it can be.  The virtual frames count only in the cost,
never in J (criterion (1) is the paper's, unchanged).

Beyond the paper: every annotated frame has all its joints marked, so a frame chosen for one
body part is a keyframe of the other at no extra cost.  :func:`pool_keyframes` lets each part
draw on both parts' selections (what the analysis does), and :func:`select_shared_keyframes`
picks one set of frames for both parts together (fewer frames, fewer key poses).  The analysis
takes each frame's keyframe as the closest by C, the direct edge-element distance that the
joint transfer relies on, rather than by its neighbourhood average D (which stays the
selection's "same pose" test, as in the paper).
"""
from __future__ import annotations

import numpy as np

from . import EngineError

REFERENCE_FPS = 25.0
"""The frame rate at which the paper's T = 10 was set."""
_CHUNK_ELEMENTS = 1 << 22  # rows x N of D compared with beta at a time: bounded memory for large N


from .keyframeset import REFERENCE_T, KeyframeSet, from_arrays  # noqa: F401  (the public names stay here)


def scaled_T(fps=None, T=None) -> int:
    """Interpolation span in frames: ``T`` if given, else the paper's 10 frames at 25 fps scaled to ``fps``."""
    if T is not None:
        T = int(T)
        if T < 1:
            raise EngineError(f"T must be at least 1 frame, got {T}")
        return T
    fps = REFERENCE_FPS if fps is None or not np.isfinite(fps) or fps <= 0 else float(fps)
    return max(1, int(round(REFERENCE_T * fps / REFERENCE_FPS)))


BETA_PERCENTILE = 90
"""beta admits this share of the distances between frames 1/25 s apart."""


def choose_beta(C: np.ndarray, fps=None, valid=None) -> float:
    """The well-represented threshold beta, from the data.

    The paper wants ``C(i, j) < beta`` to mean "extremely likely the same pose" (section 4.2).
    Frames 1/25 s apart (``s = max(1, round(fps / 25))`` frames; one frame at 25 or 30 fps)
    show the same pose up to measurement noise and a sliver of motion, so beta is the
    :data:`BETA_PERCENTILE`-th percentile of ``C(i, i + s)`` over the sequence: a pair of frames
    counts as the same pose when it is as close as near-simultaneous frames nearly always are.
    The rule follows the distance's own units and noise, the person's scale (distances are in
    head-to-feet units) and the frame rate; a still subject gets beta at its noise level.

    Parameters
    ----------
    C : ndarray of shape (N, N)
        Distance matrix (C or D of section 4.2), finite.
    fps : float, optional
        Frame rate (default 25).
    valid : ndarray of shape (N,), bool, optional
        Frames that were measured; pairs with a flagged frame are left out (their C sits at
        the cap, and enough of them would push beta up to it: one keyframe for everything).

    Returns
    -------
    beta : float
        Positive threshold.
    """
    C = _check_square(C, "C")
    n = C.shape[0]
    fps = REFERENCE_FPS if fps is None or not np.isfinite(fps) or fps <= 0 else float(fps)
    s = min(max(1, int(round(fps / REFERENCE_FPS))), n - 1)
    if s < 1:
        return 1.0  # one frame: any positive beta makes it well-represented by itself
    band = 0.5 * (np.diagonal(C, offset=s).astype(np.float64) + np.diagonal(C, offset=-s))
    if valid is not None:
        valid = np.asarray(valid, bool).reshape(n)
        both = valid[:-s] & valid[s:]
        if both.any():
            band = band[both]
    beta = float(np.percentile(band, BETA_PERCENTILE))
    if not beta > 0:
        # Identical frames: beta must still admit D(k, k) = 0 and exact repeats.
        positive = C[C > 0]
        beta = float(positive.min()) if positive.size else 1.0
    return beta


def _check_square(D, name: str) -> np.ndarray:
    D = np.asarray(D)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape[0] == 0:
        raise EngineError(f"{name} must be a non-empty square (N, N) matrix, got shape {D.shape}")
    bad = np.argwhere(~np.isfinite(D))
    if bad.size:
        i, j = bad[0]
        raise EngineError(f"{name} is not finite at frames ({i}, {j})")
    return D


def _prev_next(W: np.ndarray):
    """Nearest well-represented frame strictly before / after each frame, per row.

    Parameters
    ----------
    W : ndarray of shape (R, N), bool

    Returns
    -------
    prev, nxt : ndarrays of shape (R, N), int32
        ``prev[r, i]`` = largest f < i with W[r, f], else -1; ``nxt[r, i]`` = smallest f > i, else N.
    """
    R, n = W.shape
    idx = np.arange(n, dtype=np.int32)
    last = np.maximum.accumulate(np.where(W, idx, -1).astype(np.int32), axis=1)   # largest f <= i
    first = np.minimum.accumulate(np.where(W, idx, n).astype(np.int32)[:, ::-1], axis=1)[:, ::-1]  # smallest f >= i
    prev = np.empty_like(last)
    prev[:, 0] = -1
    prev[:, 1:] = last[:, :-1]
    nxt = np.empty_like(first)
    nxt[:, -1] = n
    nxt[:, :-1] = first[:, 1:]
    return prev, nxt


def _gap_cost(W: np.ndarray) -> int:
    """C_K of equation (2) for one W (N,), from its gaps.

    With ``w`` the sorted frames of W between the virtual ends -1 and N and ``g`` the gaps
    between consecutive ones, the frames strictly inside a gap each cost ``g`` and a frame of W
    costs its two gaps, so ``C = sum(g**2) + N + 1 - g_first - g_last``.
    """
    n = W.shape[0]
    w = np.concatenate([[-1], np.flatnonzero(W), [n]])
    g = np.diff(w).astype(np.int64)
    return int((g * g).sum() + n + 1 - g[0] - g[-1])


def _neighbours(D: np.ndarray, beta: float, valid: np.ndarray):
    """(row, col) of every ``D(k, i) < beta`` with i valid, plus (k, k); sorted by row then col."""
    n = D.shape[0]
    rows, cols = [], []
    block = max(1, _CHUNK_ELEMENTS // n)
    for start in range(0, n, block):
        near = (D[start:start + block] < beta) & valid
        near[np.arange(near.shape[0]), np.arange(start, start + near.shape[0])] = True
        r, c = np.nonzero(near)
        rows.append((r + start).astype(np.int32))
        cols.append(c.astype(np.int32))
    # int32: a long video has tens of millions of pairs (N < 2^31 frames).
    return np.concatenate(rows), np.concatenate(cols)


def _candidate_costs(rows: np.ndarray, cols: np.ndarray, W: np.ndarray, n_rows: int, cost: int) -> np.ndarray:
    """C_K of W plus each candidate's frames (:func:`_cost_changes`), in chunks of whole
    rows so the working memory stays bounded however many pairs there are."""
    out = np.full(n_rows, cost, np.int64)
    bounds = np.searchsorted(rows, np.arange(0, n_rows + 1, max(1, n_rows * _CHUNK_ELEMENTS // max(rows.size, 1))))
    bounds = np.unique(np.r_[bounds, rows.size])
    for s, e in zip(bounds[:-1], bounds[1:]):
        out += _cost_changes(rows[s:e], cols[s:e], W, n_rows)
    return out


def _cost_changes(rows: np.ndarray, cols: np.ndarray, W: np.ndarray, n_rows: int) -> np.ndarray:
    """Change of C_K when each candidate's frames join W, for all candidates at once, from the gaps they split.

    Only frames not yet in W change anything: each lands in a gap ``(a, b)`` of the current W
    and the gap's ``g**2`` is replaced by the squares of its pieces (with the end terms of
    :func:`_gap_cost` updated when the gap is the first or last).  O(number of entries).

    Returns
    -------
    ndarray of shape (n_rows,), int64
    """
    n = W.shape[0]
    new = ~W[cols]
    r, c = rows[new].astype(np.int64), cols[new].astype(np.int64)
    if r.size == 0:
        return np.zeros(n_rows, np.int64)
    w = np.concatenate([[-1], np.flatnonzero(W), [n]]).astype(np.int64)
    gi = np.searchsorted(w, c)                     # c lies in the gap (w[gi - 1], w[gi])
    key = r * len(w) + gi
    start = np.ones(r.size, bool)
    start[1:] = key[1:] != key[:-1]
    end = np.ones(r.size, bool)
    end[:-1] = start[1:]
    a, b = w[gi - 1], w[gi]
    left = np.where(start, c - a, np.diff(c, prepend=0))   # piece ending at c
    right = b - c                                          # last piece of the gap (used at ends)
    g = b - a
    delta = np.bincount(r, weights=(left * left).astype(np.float64), minlength=n_rows)
    delta += np.bincount(r[end], weights=(right[end] ** 2 - g[end] ** 2).astype(np.float64), minlength=n_rows)
    # End terms: -g_first - g_last change when the first / last gap is split.
    first = start & (gi == 1)
    last = end & (gi == len(w) - 1)
    delta -= np.bincount(r[first], weights=(left[first] - g[first]).astype(np.float64), minlength=n_rows)
    delta -= np.bincount(r[last], weights=(right[last] - g[last]).astype(np.float64), minlength=n_rows)
    return np.rint(delta).astype(np.int64)


def _interpolatable(W: np.ndarray, T: int) -> np.ndarray:
    """J for one W (N,): frames not in W between two W frames fewer than T apart."""
    prev, nxt = _prev_next(W[None])
    n = W.shape[0]
    return (~W) & (prev[0] >= 0) & (nxt[0] < n) & ((nxt[0] - prev[0]) < T)


def select_keyframes(D: np.ndarray, alpha: float = 0.95, T=None, beta=None, fps=None,
                     valid=None, progress=None, assign_by=None, seed=None) -> KeyframeSet:
    """Greedy keyframe selection of equations (1)-(4), for one body part (the paper exactly).

    Parameters
    ----------
    D : ndarray of shape (N, N)
        Pose distance matrix (section 4.2), finite, ``D(k, i)`` = distance of frame i from k.
    alpha : float
        Share of frames that must be in W u J, in (0, 1].
    T : int, optional
        Interpolation span in frames of this sequence.  Default: 10 frames at 25 fps, scaled
        to ``fps`` (:func:`scaled_T`).
    beta : float, optional
        Well-represented threshold; default :func:`choose_beta` on ``D``.
    fps : float, optional
        Frame rate, used only to scale the default T.
    valid : ndarray of shape (N,), bool, optional
        Frames that were measured.  The others (decode failure, subject lost) never become
        keyframes nor well-represented, but still count in N and can be interpolated (J).
        If alpha * N cannot be reached with them excluded, selection stops once every valid
        frame is well-represented (check ``covered.sum()`` against ``alpha * N``).
    progress : callable, optional
        ``progress(done, total, label)`` per keyframe added (total = frames to cover).
    assign_by : ndarray of shape (N, N), optional
        The matrix each frame's closest keyframe is taken by (:func:`assign_keyframes`);
        default ``D``.
    seed : array_like of int, optional
        Keyframes chosen beforehand (:func:`select_shared_keyframes`).

    Returns
    -------
    KeyframeSet

    Notes
    -----
    Each step evaluates every candidate at once from the gaps of W its frames would split
    (:func:`_candidate_costs`): O(number of pairs with ``D < beta``) per keyframe, not O(N^2).
    Ties go to the lowest frame.
    A keyframe always well-represents itself, so every step grows W and the loop ends after at
    most N steps.
    """
    sets = select_shared_keyframes({"part": D}, alpha=alpha, T=T, beta=None if beta is None else {"part": beta},
                                   fps=fps, valid=valid, progress=progress, seed=seed,
                                   assign_by=None if assign_by is None else {"part": assign_by})
    return sets["part"]


def select_shared_keyframes(D: dict, alpha: float = 0.95, T=None, beta=None, fps=None, valid=None,
                            progress=None, assign_by=None, seed=None) -> dict:
    """One set of keyframes that serves several body parts at once.

    A person annotating a keyframe marks all its joints (paper section 5), so a frame chosen
    for one part is a keyframe of the others at no extra cost: what costs is frames.  The
    greedy of equations (2)-(4) therefore runs over the parts together: each step adds the
    frame that minimises the sum of ``C_K`` over the parts that do not yet meet equation (1),
    each part with its own D and beta, until every part does.  With one part this is
    :func:`select_keyframes`, step for step.

    Parameters
    ----------
    D : dict of str -> ndarray of shape (N, N)
        Each part's pose distance matrix.
    alpha, T, fps, valid, progress
        As in :func:`select_keyframes` (progress counts the least-covered part).
    beta : dict of str -> float, optional
        Each part's threshold; a missing part gets :func:`choose_beta` on its D.
    assign_by : dict of str -> ndarray of shape (N, N), optional
        Per part, the matrix each frame's closest keyframe is taken by; default its D.
    seed : array_like of int, optional
        Keyframes chosen beforehand (frames already annotated), measured frames: the greedy
        starts from them and adds only what equation (1) still needs.

    Returns
    -------
    dict of str -> KeyframeSet
        Per part, the same ``frames`` and ``order``; its own ``assign``, ``well``, ``interp``,
        ``beta`` and ``cost``.
    """
    from .progress import report

    parts = list(D)
    if not parts:
        raise EngineError("no distance matrix given: no keyframes")
    label = (lambda p: "D") if len(parts) == 1 else (lambda p: f"D ({p})")
    mats = {p: _check_square(D[p], label(p)) for p in parts}
    n = mats[parts[0]].shape[0]
    if any(m.shape[0] != n for m in mats.values()):
        raise EngineError(f"the parts' distance matrices differ in size: "
                          f"{', '.join(f'{p} {m.shape}' for p, m in mats.items())}")
    if not (0.0 < float(alpha) <= 1.0):
        raise EngineError(f"alpha must be in (0, 1], got {alpha}")
    T = scaled_T(fps, T)
    beta = dict(beta or {})
    valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
    betas = {p: choose_beta(mats[p], fps=fps, valid=valid) if beta.get(p) is None else float(beta[p]) for p in parts}
    for p, b in betas.items():
        if not np.isfinite(b) or b <= 0:
            raise EngineError(f"beta{'' if len(parts) == 1 else f' ({p})'} must be a positive number, got {b}")
    need = int(np.ceil(alpha * n - 1e-9))
    if not valid.any():
        raise EngineError("no frame was measured (all failed to decode or lost the subject): no keyframes")
    # The most W u J can ever be: every valid frame well-represented.
    need = min(need, int((valid | _interpolatable(valid, T)).sum()))
    barred = ~valid

    # Who each candidate would well-represent: sparse rows of D < beta (valid frames, itself).
    near = {p: _neighbours(mats[p], betas[p], valid) for p in parts}
    W = {p: np.zeros(n, bool) for p in parts}
    chosen: list[int] = []
    # Frames the person already annotated come first: the greedy adds only what they leave.
    for k in dict.fromkeys(int(f) for f in (() if seed is None else np.asarray(seed).ravel())):
        if not 0 <= k < n or barred[k]:
            raise EngineError(f"seed keyframe {k} is {'outside 0..' + str(n - 1) if not 0 <= k < n else 'flagged'}")
        chosen.append(k)
        for p in parts:
            rows, cols = near[p]
            lo, hi = np.searchsorted(rows, [k, k + 1])
            W[p][cols[lo:hi]] = True
    cost = {p: _gap_cost(W[p]) for p in parts}
    while True:
        covered = {p: int((W[p] | _interpolatable(W[p], T)).sum()) for p in parts}
        report(progress, min(min(covered.values()), need), need, "keyframes")
        short = [p for p in parts if covered[p] < need]
        if not short:
            break
        c = {p: _candidate_costs(*near[p], W[p], n, cost[p]) for p in parts}
        total = np.sum([c[p] for p in short], axis=0, dtype=np.int64)
        total[chosen] = np.iinfo(np.int64).max
        total[barred] = np.iinfo(np.int64).max
        best_k = int(np.argmin(total))
        chosen.append(best_k)
        for p in parts:
            rows, cols = near[p]
            lo, hi = np.searchsorted(rows, [best_k, best_k + 1])   # rows are sorted
            W[p][cols[lo:hi]] = True
            cost[p] = int(c[p][best_k])

    frames = np.array(sorted(chosen), dtype=np.int64)
    order = np.array(chosen, dtype=np.int64)
    by = dict(assign_by or {})
    return {p: KeyframeSet(frames=frames.copy(), assign=assign_keyframes(by.get(p, mats[p]), frames, valid),
                           well=W[p].copy(), interp=_interpolatable(W[p], T), beta=betas[p],
                           cost=float(cost[p]), T=T, alpha=float(alpha), order=order.copy())
            for p in parts}


def pool_keyframes(sets: dict, D: dict, assign_by=None, valid=None) -> dict:
    """Every part's keyframes become every part's: each part draws on the union of the frames.

    An annotated frame has all its joints marked, so a frame chosen for the upper body is a
    lower-body keyframe too, at no extra cost to the person.

    Parameters
    ----------
    sets : dict of str -> KeyframeSet
        Each part's own selection (:func:`select_keyframes`).
    D : dict of str -> ndarray of shape (N, N)
        Each part's matrix the selection used (W is recomputed with its beta).
    assign_by : dict of str -> ndarray of shape (N, N), optional
        Per part, the matrix frames are assigned by (:func:`assign_keyframes`); default its D.
    valid : ndarray of shape (N,), bool, optional
        Measured frames.

    Returns
    -------
    dict of str -> KeyframeSet
        Per part: ``frames`` the union, ``chosen`` its own among them, ``order`` its own picks
        then the others' in theirs, ``assign``, ``well``, ``interp`` and ``cost`` over the
        union; ``beta``, ``T``, ``alpha`` kept.
    """
    frames = np.unique(np.concatenate([np.asarray(ks.frames, np.int64) for ks in sets.values()]))
    by = dict(assign_by or {})
    out = {}
    for p, ks in sets.items():
        n = ks.n_frames
        ok = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
        W = np.zeros(n, bool)
        step = max(1, _CHUNK_ELEMENTS // n)
        for start in range(0, frames.size, step):
            W |= (np.asarray(D[p][frames[start:start + step]]) < ks.beta).any(axis=0)
        W &= ok
        W[frames] = True
        # Its own picks first, then the other parts' in theirs.
        picks = [ks] + [other for q, other in sets.items() if q != p]
        order = list(dict.fromkeys(int(f) for k in picks for f in (k.order if k.order is not None else k.frames)))
        out[p] = KeyframeSet(frames=frames.copy(), assign=assign_keyframes(by.get(p, D[p]), frames, ok),
                             well=W, interp=_interpolatable(W, ks.T), beta=ks.beta, cost=float(_gap_cost(W)),
                             T=ks.T, alpha=ks.alpha, order=np.array(order, np.int64),
                             chosen=np.isin(frames, ks.own_frames))
    return out


def assign_keyframes(M: np.ndarray, frames, valid=None) -> np.ndarray:
    """Each frame's closest keyframe (section 4.4).

    Parameters
    ----------
    M : ndarray of shape (N, N)
        Distance matrix, ``M(k, i)`` = distance of frame i from keyframe k.
    frames : ndarray of shape (K,), int
        Keyframes, K >= 1.
    valid : ndarray of shape (N,), bool, optional
        Measured frames.  M says nothing about the others: each takes the keyframe of the
        nearest measured frame in time (the earlier one on a tie).

    Returns
    -------
    ndarray of shape (N,), int
        Index into ``frames``.
    """
    frames = np.asarray(frames, np.int64)
    if frames.size == 0:
        raise EngineError("no keyframes to assign frames to")
    M = np.asarray(M)
    n = M.shape[1]
    assign = np.argmin(np.asarray(M[frames]), axis=0).astype(np.int64)
    barred = np.zeros(n, bool) if valid is None else ~np.asarray(valid, bool).reshape(n)
    if barred.any() and not barred.all():
        prev, nxt = _prev_next((~barred)[None])
        prev, nxt = prev[0], nxt[0]
        idx = np.arange(n)
        nearest = np.where((prev >= 0) & ((nxt >= n) | (idx - prev <= nxt - idx)), prev, nxt)
        assign[barred] = assign[nearest[barred]]
    return assign
