"""The least-squares solver (``solver="lsq"``): robust Levenberg-Marquardt over windows.

Variables: every link's direction as two tangent-plane coordinates about the initial
direction (so lengths are exact and there is no gauge freedom), the log-scale and the image
translation of every frame.  Residuals: the blocks of :mod:`engine.refine.terms` (data,
smoothness, prior, and any ``extra_terms``).  Huber loss on each 2D joint; an analytic,
banded sparse Jacobian; Levenberg-Marquardt steps solved by a banded Cholesky factorisation
(:func:`scipy.linalg.solveh_banded`).  Solved in overlapping windows so cost and memory grow
linearly with N.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import solveh_banded

from .. import EngineError
from ..lift import check_lengths, forward_kinematics, link_directions
from ..progress import report
from ..skeleton import J, L, ROOT
from .blas import _single_threaded_blas
from .common import (DEFAULT_FPS, HUBER_Z, PRIOR_WEIGHT, WINDOW, _ANCESTOR, _check, _lowpass, fit_placement,
                     noise_level, person_height, smoothness_weight)
from .terms import default_terms


def _tangent_basis(d):
    """Two unit vectors orthogonal to each unit vector ``d`` (..., 3), and to each other."""
    helper = np.where(np.abs(d[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(d, e1)


class State:
    """The pose at one point of the search, what the terms read (:mod:`engine.refine.terms`)."""

    def __init__(self, prob, theta, jacobian: bool = False):
        self.ab, self.ls, self.dt = prob.unpack(theta)
        self.d, norm = prob.directions(self.ab)
        if jacobian:
            # dd/da = (I - d d^T) e1 / |v|, likewise for b: (n, L, 2 params, 3)
            dd = []
            for e in (prob.e1, prob.e2):
                dd.append((e - self.d * np.sum(self.d * e, axis=-1, keepdims=True)) / norm)
            dd = np.stack(dd, axis=2)                                     # (n, L, 2, 3)
            self.dP = dd * prob.lengths[None, :, None, None]              # dP_j/d(a,b)_k for k on path
        self.s = prob.s0 * np.exp(self.ls)
        self.P = forward_kinematics(np.zeros((prob.n, 3)), self.d, prob.lengths)
        self.off = prob.off0 + self.dt
        self.k = prob.s_ref / prob.sigma


class Window:
    """One window of the lsq problem; variables per frame: (a, b) per link, log-scale, (tx, ty).

    The residuals are the blocks of ``terms`` in order (:mod:`engine.refine.terms`); the
    leading robust ones get Huber weights.
    """

    NV = 2 * L + 3

    def __init__(self, d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref, terms=None):
        self.n = n = d0.shape[0]
        self.d0, self.pose0, self.s0, self.off0 = d0, pose0, s0, off0
        self.e1, self.e2 = _tangent_basis(d0)
        self.x2, self.sw = x2, np.sqrt(w)
        self.lengths = lengths
        self.ws, self.sigma, self.s_ref = ws, sigma, s_ref
        self.wp = np.broadcast_to(np.asarray(wp, dtype=np.float64), (n,))[:, None, None]
        self.h_px = person_height(lengths) * s_ref
        self.pairs = np.nonzero(_ANCESTOR)                   # (pairs,) joint j depends on link k
        self.terms = list(default_terms() if terms is None else terms)
        robust = [t.robust for t in self.terms]
        if any(robust[robust.index(False):] if False in robust else []):
            raise EngineError("refine: robust (Huber) terms must come before the others")
        self._build_structure()

    def unpack(self, theta):
        v = theta.reshape(self.n, self.NV)
        ab = v[:, :2 * L].reshape(self.n, L, 2)
        return ab, v[:, 2 * L], v[:, 2 * L + 1:]

    def directions(self, ab):
        v = self.d0 + ab[..., :1] * self.e1 + ab[..., 1:] * self.e2
        norm = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / norm, norm

    def pose(self, theta):
        st = State(self, theta)
        return st.P, st.s, st.off

    def residuals(self, theta):
        st = State(self, theta)
        return np.concatenate([np.ravel(t.residuals(self, st)) for t in self.terms])

    def _build_structure(self):
        """Row/column index pattern of the Jacobian (fixed), in the order values are produced."""
        rows, cols = [], []
        r0 = 0
        self.n_robust = 0
        for term in self.terms:
            for r, c in term.pattern(self):
                rows.append(r0 + np.ravel(r))
                cols.append(np.ravel(c))
            size = term.n_rows(self)
            r0 += size
            if term.robust:
                self.n_robust += size
        self.n_rows = r0
        rows = np.concatenate(rows)
        cols = np.concatenate(cols)
        # The pattern never changes: sort it into CSR order once, then only values move.
        self._order = np.lexsort((cols, rows))
        self._indices = cols[self._order].astype(np.int32)
        self._indptr = np.searchsorted(rows[self._order], np.arange(r0 + 1)).astype(np.int32)

    def jacobian(self, theta):
        st = State(self, theta, jacobian=True)
        vals = np.concatenate([np.ravel(v) for t in self.terms for v in t.values(self, st)])[self._order]
        jac = sparse.csr_matrix((vals, self._indices, self._indptr), shape=(self.n_rows, self.n * self.NV))
        jac.has_canonical_format = True
        return jac


def _robust_cost(r, n_data):
    """Huber on each 2D joint's residual (data rows, pairs), squares elsewhere."""
    rd = np.hypot(r[:n_data:2], r[1:n_data:2])
    c = HUBER_Z
    data = np.where(rd <= c, rd ** 2, 2 * c * rd - c ** 2).sum()
    return data + np.sum(r[n_data:] ** 2)


def _levenberg_marquardt(prob, max_iter, tol=1e-2):
    """Minimise the robust cost of ``prob`` from zero: Levenberg-Marquardt with IRLS (Huber).

    Huber applies to the leading robust terms' rows (the data), squares to the rest.

    Stops when a step lowers the cost by less than ``tol`` (1%): after a few steps the cost
    creeps while the 3D error no longer improves, since what is left is fitting 2D noise
    with depth changes the 2D cannot see (BENCHMARKS.md, "Refinement").

    Each step solves the damped normal equations by a banded Cholesky factorisation
    (:func:`scipy.linalg.solveh_banded`): variables are stored frame by frame and every
    residual touches at most three consecutive frames, so the system is banded and the solve
    is linear in the window length, where an iterative solver (least_squares' lsmr) needs
    hundreds of products per step on this ill-conditioned (smoothness-coupled) system.
    """
    n_data = prob.n_robust
    theta = np.zeros(prob.n * prob.NV)
    r = prob.residuals(theta)
    cost = _robust_cost(r, n_data)
    mu = 1e-2
    it = 0
    for it in range(1, max_iter + 1):
        jac = prob.jacobian(theta)
        rd = np.hypot(r[:n_data:2], r[1:n_data:2])
        sw = np.ones(len(r))
        sw[:n_data] = np.repeat(np.sqrt(np.minimum(1.0, HUBER_Z / np.maximum(rd, 1e-12))), 2)
        jac.data *= np.repeat(sw, np.diff(jac.indptr))      # rows scaled by sqrt(IRLS weight)
        A = (jac.T @ jac).tocoo()
        g = jac.T @ (sw * r)
        # Frame-major variables make A banded: store its upper band for LAPACK's Cholesky.
        up = A.row <= A.col
        u = int((A.col[up] - A.row[up]).max())
        band = np.zeros((u + 1, A.shape[0]))
        band[u + A.row[up] - A.col[up], A.col[up]] = A.data[up]
        diag = band[u].copy()
        improved = False
        while mu < 1e10:
            damped = band.copy()
            damped[u] += mu * (diag + 1e-9)
            try:
                with _single_threaded_blas():
                    step = solveh_banded(damped, -g, check_finite=False)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            r_new = prob.residuals(theta + step)
            c_new = _robust_cost(r_new, n_data)
            if np.isfinite(c_new) and c_new < cost:
                improved = True
                break
            mu *= 10.0
        if not improved:
            break
        theta = theta + step
        done = cost - c_new < tol * cost
        r, cost, mu = r_new, c_new, max(mu / 3.0, 1e-12)
        if done:
            break
    return theta, it


def _solve_window(d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref, max_iter, terms=None):
    prob = Window(d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref, terms)
    theta, iters = _levenberg_marquardt(prob, max_iter)
    P, s, off = prob.pose(theta)
    return P, s, off, iters


def solve_lsq(initial, joints_2d, confidence, lengths, fps=None, prior_weight=PRIOR_WEIGHT,
              sigma_px=None, window=WINDOW, max_iter=10, start=None, only=None, progress=None, extra_terms=()):
    """Least-squares fit of the skeleton to the 2D joints (module docstring).

    Parameters
    ----------
    initial : ndarray of shape (N, J, 3)
        Smooth initial estimate, also the prior.
    joints_2d : ndarray of shape (N, J, 2)
        Centred pixels; ignored where ``confidence`` is 0.
    confidence : ndarray of shape (N, J)
    lengths : ndarray of shape (L,)
    fps : float, optional
    prior_weight : float or ndarray of shape (N,)
        Weight of the pull towards ``initial`` relative to a 2D joint (:data:`PRIOR_WEIGHT`).
    sigma_px : float, optional
        2D noise level; default :func:`noise_level`.
    window : int
        Frames per least-squares problem; each is solved with at least 1 s (or an eighth of
        a window) of its neighbours on both sides and only its centre is kept, so the seams
        see both neighbours.
    max_iter : int
        Levenberg-Marquardt iteration cap per window.
    start : ndarray of shape (N, J, 3), optional
        Where to start the search (default ``initial``); the prior stays ``initial``.
    only : ndarray of shape (N,), bool, optional
        Solve only the windows holding one of these frames; the others are returned as
        ``nan`` (the caller keeps what it had), ``info["solved"]`` says which frames were.
    progress : callable, optional
    extra_terms : sequence of :class:`engine.refine.terms.Term`
        Residual blocks added after :func:`~engine.refine.terms.default_terms` (over the
        whole sequence; each window gets ``term.window(lo, hi)``).

    Returns
    -------
    joints_3d : ndarray of shape (N, J, 3)
        Pelvis ``z = 0``, ``pixel = scale * (x, y)``.
    scale : ndarray of shape (N,)
    info : dict
        ``sigma_px``, ``iterations`` (summed over windows), ``solved (N,) bool``.
    """
    x3, x2, conf = _check(initial, joints_2d, confidence)
    lengths = check_lengths(lengths)
    fps = DEFAULT_FPS if fps is None else float(fps)
    n = x3.shape[0]
    x0 = x3 if start is None else _check(start, x2, conf)[0]
    s0, off0, _ = fit_placement(x0, x2, conf)
    s0 = np.maximum(_lowpass(s0, fps), 1e-9 * np.median(s0))
    off0 = _lowpass(off0, fps)
    pose0 = x3 - x3[:, [ROOT]]
    d0 = link_directions(x0)
    s_ref = float(np.median(s0))
    height_px = person_height(lengths) * s_ref
    sigma = noise_level(x2, conf, height_px) if sigma_px is None else float(sigma_px)
    ws = smoothness_weight(fps)
    wp = np.broadcast_to(np.asarray(prior_weight, dtype=np.float64), (n,))

    core = max(8, int(window))
    pad = max(int(np.ceil(fps)), core // 8)   # >= 1 s: far beyond the smoother's reach
    P = np.empty((n, J, 3))
    scale = np.empty(n)
    off = np.empty((n, 2))
    nfev = 0
    starts = list(range(0, n, core))
    solved = np.zeros(n, bool)
    P[:], scale[:], off[:] = np.nan, np.nan, np.nan
    with _single_threaded_blas():   # every product on one thread: the same bits at any thread count
        for i, a in enumerate(starts):
            b = min(a + core, n)
            lo, hi = max(0, a - pad), min(n, b + pad)
            if only is not None and not np.asarray(only)[lo:hi].any():
                continue
            solved[a:b] = True
            # Seam continuity: the left padding starts from what the previous window solved.
            d_init = d0[lo:hi].copy()
            if a > 0 and solved[a - 1]:
                d_init[:a - lo] = link_directions(P[lo:a])
            terms = default_terms() + [t.window(lo, hi) for t in extra_terms]
            Pw, sw_, ow, nf = _solve_window(d_init, pose0[lo:hi], s0[lo:hi], off0[lo:hi], x2[lo:hi],
                                            conf[lo:hi], lengths, ws, wp[lo:hi], sigma, s_ref, max_iter, terms)
            P[a:b], scale[a:b], off[a:b] = Pw[a - lo:b - lo], sw_[a - lo:b - lo], ow[a - lo:b - lo]
            nfev += nf
            report(progress, i + 1, len(starts), "refining (lsq)")
    joints = P.copy()
    joints[..., :2] += (off / scale[:, None])[:, None, :]
    return joints, scale, {"sigma_px": sigma, "iterations": nfev, "solved": solved}
