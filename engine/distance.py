"""All-pairs pose distance matrices A, B, C, D (paper sections 4.1-4.2), vectorised.

For frames i, j and a body part (upper or lower), each edge element of i is matched to the
closest element of j of the same colour region whose orientation differs by less than 45
degrees, after aligning both frames by head and feet.  Matches farther than :data:`TAU`
(a fraction of the head-to-feet distance) are refused.

- ``A(i, j)``: share of elements matched, ``B(i, j)``: mean distance of the matches (in units of
  the head-to-feet distance), both over the two directions together (i's elements in j and j's
  in i, weighted by their counts), so A and B are symmetric.  With no match at all B is TAU.
- ``C = A B + (1 - A) max(B)``.
- ``D``: every row and column of C replaced by the mean of the rows/columns of the frames closer
  than beta (``C < beta``, the frame itself included): ``D = S C S^T``, S the row-normalised
  neighbour matrix (sparse).

How (method-notes section 8): every frame goes into the body-normalised frame (head (0, 0),
feet midpoint (0, 1)) on a grid of :data:`GRID` cells per unit.  Each frame j gets truncated
distance transforms (``cv2.distanceTransform``) per colour region x orientation bin; the map of
bin k holds j's elements whose direction is within 45 degrees of bin k's centre.  An element of
frame i in bin k then finds its match distance by one look-up in j's map (label, k) at its cell.
For all pairs these look-ups are one sparse x dense product: a CSR matrix of i's elements (rows
= frame x part, columns = (label, bin, cell)) times, per block of target frames, the dense
"matched" and "matched distance" maps restricted to the cells some element uses.  Cost grows as
(elements per frame) x N^2; memory as the N^2 float32 outputs plus one bounded block.

The bin approximation: an element at angle phi in bin k (centre c_k, ``|phi - c_k| <= 22.5``)
matches elements at angle theta with ``|theta - c_k| < 45``: always when ``|theta - phi| < 22.5``,
never beyond 67.5 degrees (45 on average), as the exact :func:`engine.edgels.match_edgels` does
with its strict 45.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp

from . import EngineError
from .distance_maps import block_maps, tile_crops
from .edgels import SAMPLES_PER_HEIGHT, EdgelSet
from .keyframes import choose_beta
from .progress import report

GRID = SAMPLES_PER_HEIGHT
"""Cells per body unit (head-to-feet distance): one cell per boundary sample."""
X_RANGE = (-0.8, 0.8)
"""Body-frame extent across: arm span is about the standing height (~1.1 units)."""
Y_RANGE = (-0.5, 1.15)
"""Body-frame extent along the body: hands raised above the head to below the soles."""
TAU = 0.2
"""Matching cut-off in body units: about a forearm (0.146 of standing height ~ 0.16 units)
plus a hand; a contour displaced further belongs to a different pose."""
N_BINS = 8
MAX_ANGLE_DEG = 45.0
PARTS = ("upper", "lower")
_BLOCK_BYTES = 16 << 20  # per block of target frames: bounded memory whatever N


def _workers(workers=None) -> int:
    """Threads for the directed sums: the cores this process may use, at most ``OMP_NUM_THREADS``
    when that is set (a shared machine's way of asking for fewer)."""
    if workers is not None:
        return max(1, int(workers))
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        n = min(n, int(os.environ.get("OMP_NUM_THREADS", n)))
    except ValueError:
        pass
    return max(1, n)


def _in_order(work, store, items, workers: int) -> None:
    """``store(item, work(item))`` for every item, in order; ``work`` on ``workers`` threads.

    At most ``2 * workers`` results wait at a time (bounded memory), and an exception from
    ``store`` (a cancelled progress) stops the pool without running the items not started.
    """
    if workers <= 1:
        for it in items:
            store(it, work(it))
        return
    pool = ThreadPoolExecutor(max_workers=workers)
    pending = []
    try:
        for it in items:
            pending.append((it, pool.submit(work, it)))
            if len(pending) >= 2 * workers:
                done, fut = pending.pop(0)
                store(done, fut.result())
        while pending:
            done, fut = pending.pop(0)
            store(done, fut.result())
    finally:
        for _, fut in pending:
            fut.cancel()
        pool.shutdown(wait=True)


def _grid_shape():
    w = int(round((X_RANGE[1] - X_RANGE[0]) * GRID))
    h = int(round((Y_RANGE[1] - Y_RANGE[0]) * GRID))
    return h, w


def _cells(pts):
    """Grid cell (gx, gy) of body-frame points and whether they fall on the grid."""
    h, w = _grid_shape()
    gx = np.floor((pts[:, 0] - X_RANGE[0]) * GRID).astype(np.int64)
    gy = np.floor((pts[:, 1] - Y_RANGE[0]) * GRID).astype(np.int64)
    inside = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h)
    return gx, gy, inside


def _angles(tan):
    return np.mod(np.arctan2(tan[:, 1], tan[:, 0]), 2 * np.pi)


def directed_sums(edgels: EdgelSet, n_labels: int = None, progress=None, out=None, workers=None):
    """Directed match counts and distance sums for all ordered frame pairs, both parts.

    Parameters
    ----------
    edgels : EdgelSet
        Per-frame elements and body transforms (frames with ``valid`` False have none).
    n_labels : int, optional
        Number of colour regions; default from the data.
    progress : callable, optional
    out : (count, total), optional
        Arrays of shape (2, N, N), float32, to fill (memory maps keep a long video's sums
        on disk); default new arrays.
    workers : int, optional
        Threads computing blocks of target frames (OpenCV and the sparse product release the
        GIL); default :func:`_workers`.  The sums are the same bits for any count.

    Returns
    -------
    count : ndarray of shape (2, N, N), float32
        ``count[p, i, j]``: elements of frame i in part p with a match in frame j.
    total : ndarray of shape (2, N, N), float32
        Sum of those matches' distances, body units.
    n : ndarray of shape (2, N), float32
        Elements of frame i in part p (on the grid).
    """
    N = len(edgels)
    hg, wg = _grid_shape()
    pts, tan, frame = edgels.body_frame()
    labels = edgels.labels.astype(np.int64)
    part = edgels.part.astype(np.int64)
    R = int(n_labels if n_labels is not None else (labels.max() + 1 if labels.size else 1))
    if labels.size and (labels.min() < 0 or labels.max() >= R):
        raise EngineError(f"edge element labels must be in 0..{R - 1}, got {labels.min()}..{labels.max()}")
    gx, gy, inside = _cells(pts)
    pts, frame, labels, part, gx, gy = (a[inside] for a in (pts, frame, labels, part, gx, gy))
    ang = _angles(tan[inside])
    if gx.size:
        # Only the cells some element occupies matter (queries and edges alike): crop the grid
        # to their bounding box, typically a third of the generous full extent.
        gx, gy = gx - gx.min(), gy - gy.min()
        hg, wg = int(gy.max()) + 1, int(gx.max()) + 1
    width = 2 * np.pi / N_BINS
    qbin = np.round(ang / width).astype(np.int64) % N_BINS     # nearest bin centre k * width
    cell = gy * wg + gx
    qcol = (labels * N_BINS + qbin) * (hg * wg) + cell

    if out is None:
        count, total = np.zeros((2, N, N), np.float32), np.zeros((2, N, N), np.float32)
    else:
        count, total = out
        if count.shape != (2, N, N) or total.shape != (2, N, N):
            raise EngineError(f"directed_sums: out arrays must be (2, {N}, {N}), got {count.shape}, {total.shape}")
        count[...] = 0
        total[...] = 0
    n = np.zeros((2, N), np.float32)
    if qcol.size == 0:
        return count, total, n
    used, col = np.unique(qcol, return_inverse=True)
    rows = 2 * frame + part
    E = sp.csr_matrix((np.ones(len(col), np.float32), (rows, col)), shape=(2 * N, len(used)))
    E.sum_duplicates()
    np.add.at(n, (part, frame), 1.0)

    # Target maps: element at theta joins every bin whose centre is < MAX_ANGLE_DEG away.
    diff = np.abs(((ang[:, None] - np.arange(N_BINS) * width) + np.pi) % (2 * np.pi) - np.pi)
    t_el, t_bin = np.nonzero(diff < np.deg2rad(MAX_ANGLE_DEG))
    tau_cells = TAU * GRID
    crops = tile_crops(used, hg, wg, N, R * N_BINS, frame[t_el], labels[t_el] * N_BINS + t_bin, gy[t_el], gx[t_el],
                       tau_cells)
    # Blocks of target frames: bounded memory whatever N (the maps V and the product's
    # (2N, 2m) output); each block's sums are independent of the others and of the block
    # size (a sparse row's products are summed in its own order), so the workers' count
    # cannot change a bit of them.
    nj = int(max(1, min(N, _BLOCK_BYTES // (4 * 2 * max(len(used), 2 * N)))))
    blocks = [(j0, min(N, j0 + nj)) for j0 in range(0, N, nj)]

    def block(b):
        return np.asarray(E @ block_maps(crops, b[0], b[1], tau_cells, GRID))  # (2N, 2m)

    def store(b, res):
        j0, j1 = b
        m = j1 - j0
        count[0, :, j0:j1] = res[0::2, :m]
        count[1, :, j0:j1] = res[1::2, :m]
        total[0, :, j0:j1] = res[0::2, m:]
        total[1, :, j0:j1] = res[1::2, m:]
        report(progress, j1, N, "distance matrices")

    _in_order(block, store, blocks, _workers(workers))
    return count, total, n


def combine(count: np.ndarray, total: np.ndarray, n: np.ndarray, out=None):
    """A, B, C of one part from the directed sums, both directions together.

    Computed in blocks of rows, so the working memory is bounded whatever N (the sums and the
    outputs may be memory maps).

    Parameters
    ----------
    count, total : ndarrays of shape (N, N), float32
    n : ndarray of shape (N,)
    out : (A, B, C), optional
        Arrays of shape (N, N), float32, to fill; default new arrays.

    Returns
    -------
    A, B, C : ndarrays of shape (N, N), float32
    """
    N = count.shape[0]
    A, B, C = out if out is not None else (np.empty((N, N), np.float32) for _ in range(3))
    b_max = 0.0
    for a, b in _blocks(N):
        A[a:b], B[a:b] = _ab_block(count, total, n, a, b)
        b_max = max(b_max, float(B[a:b].max()) if b > a else 0.0)
    for a, b in _blocks(N):
        Ab = np.asarray(A[a:b])
        C[a:b] = Ab * np.asarray(B[a:b]) + (1.0 - Ab) * np.float32(b_max)
    return A, B, C


def combine_c(count: np.ndarray, total: np.ndarray, n: np.ndarray, out: np.ndarray) -> np.ndarray:
    """C alone, the same values as :func:`combine`'s, with no N x N array of A or B.

    Two passes over blocks of rows: the first finds ``max(B)``, the second forms C (A and B
    of a block are recomputed, which costs less than storing them).

    Parameters
    ----------
    count, total : ndarrays of shape (N, N)
        Directed sums (any dtype holding them exactly: count is whole numbers).
    n : ndarray of shape (N,)
    out : ndarray of shape (N, N)
        Filled with C, cast to its dtype (float16 storage rounds here).

    Returns
    -------
    out
    """
    N = count.shape[0]
    b_max = 0.0
    for a, b in _blocks(N):
        Bb = _ab_block(count, total, n, a, b)[1]
        b_max = max(b_max, float(Bb.max()) if Bb.size else 0.0)
    for a, b in _blocks(N):
        Ab, Bb = _ab_block(count, total, n, a, b)
        out[a:b] = Ab * Bb + (1.0 - Ab) * np.float32(b_max)
    return out


def _ab_block(count, total, n, a: int, b: int):
    """Rows ``a:b`` of A and B (float32) from the directed sums, both directions together."""
    n = np.asarray(n, np.float32)
    matched = np.asarray(count[a:b], np.float32) + np.asarray(count[:, a:b], np.float32).T
    dist = np.asarray(total[a:b], np.float32) + np.asarray(total[:, a:b], np.float32).T
    n_pair = n[a:b, None] + n[None, :]
    A = np.divide(matched, n_pair, out=np.zeros_like(matched), where=n_pair > 0)
    # float rounding: a mean of distances < TAU stays < TAU
    B = np.minimum(np.divide(dist, matched, out=np.full_like(matched, TAU), where=matched > 0), TAU)
    return A, B


DENSE_FROM = 0.03
"""Neighbour density (share of frame pairs closer than beta) from which :func:`smooth` multiplies
densely.  A sparse product costs ~ density x N^3 single-threaded, a dense one N^3 through the
multi-threaded BLAS; on the 2-core bench machine they break even at ~3.5% (N = 7200).  Long
videos of repeated actions are dense: every recurrence of a pose adds neighbours."""


def smooth(C: np.ndarray, beta: float, dense=None) -> np.ndarray:
    """D of section 4.2: rows and columns of C averaged over the frames closer than beta.

    Parameters
    ----------
    C : ndarray of shape (N, N)
    beta : float
    dense : bool, optional
        Multiply with dense blocks (BLAS) or sparse; default by the neighbour density
        (:data:`DENSE_FROM`).  Both give the same D.

    Returns
    -------
    D : ndarray of shape (N, N), float32
        ``S C S^T`` with ``S[i] = [C(i, .) < beta or = i] / count``; symmetric when C is.
    """
    N = C.shape[0]
    near = sp.csr_matrix(C < beta, dtype=np.float32)
    near = (near + sp.identity(N, np.float32, format="csr")).astype(bool).astype(np.float32)
    S = (sp.diags(1.0 / np.asarray(near.sum(axis=1)).ravel()) @ near).tocsr().astype(np.float32)
    if dense is None:
        dense = S.nnz >= DENSE_FROM * N * N
    if dense:
        rows = max(1, (64 << 20) // (4 * N))       # 64 MB of S densified at a time
        SC = np.empty((N, N), np.float32)
        for r in range(0, N, rows):
            SC[r:r + rows] = S[r:r + rows].toarray() @ C            # rows averaged
        D = np.empty((N, N), np.float32)
        for r in range(0, N, rows):
            D[:, r:r + rows] = SC @ S[r:r + rows].toarray().T       # then columns
        del SC
    else:
        SC = np.asarray(S @ C, np.float32)                 # rows averaged
        D = np.ascontiguousarray(np.asarray(S @ SC.T, np.float32).T)   # (S (S C)^T)^T = S C S^T
        del SC
    if _symmetric(C):
        _symmetrise(D)
    return D


def _blocks(N: int):
    step = max(1, (16 << 20) // (4 * N))
    return [(a, min(a + step, N)) for a in range(0, N, step)]


def _symmetric(C) -> bool:
    """``allclose(C, C.T)`` block by block: no N x N temporaries."""
    N = C.shape[0]
    return all(np.allclose(np.asarray(C[a:b]), np.asarray(C[:, a:b]).T) for a, b in _blocks(N))


def _symmetrise(D: np.ndarray) -> None:
    """``D = (D + D.T) / 2`` in place, block pair by block pair."""
    bl = _blocks(D.shape[0])
    for i, (a, b) in enumerate(bl):
        for c, d in bl[i:]:
            m = 0.5 * (D[a:b, c:d] + D[c:d, a:b].T)
            D[a:b, c:d] = m
            D[c:d, a:b] = m.T


def distance_matrices(edgels: EdgelSet, n_labels: int = None, beta=None, fps=None, progress=None) -> dict:
    """A, B, C, D for the upper and the lower body.

    Parameters
    ----------
    edgels : EdgelSet
    n_labels : int, optional
    beta : float or dict, optional
        Threshold for D (one value or ``{"upper": b, "lower": b}``); default
        :func:`engine.keyframes.choose_beta` of each part's C.
    fps : float, optional
        Frame rate, for :func:`choose_beta`.
    progress : callable, optional

    Returns
    -------
    dict
        ``{"upper": {"A", "B", "C", "D"}, "lower": {...}, "beta": {"upper": b, "lower": b}}``,
        matrices (N, N) float32.
    """
    if len(edgels) == 0:
        raise EngineError("distance matrices: no frames")
    count, total, n = directed_sums(edgels, n_labels, progress)
    out = {"beta": {}}
    for p, name in enumerate(PARTS):
        A, B, C = combine(count[p], total[p], n[p])
        b = beta.get(name) if isinstance(beta, dict) else beta
        b = choose_beta(C, fps=fps) if b is None else float(b)
        out[name] = {"A": A, "B": B, "C": C, "D": smooth(C, b)}
        out["beta"][name] = b
    return out
