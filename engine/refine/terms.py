"""The residual terms of the lsq solver: each one block that declares its rows.

The lsq solver (:mod:`engine.refine.lsq`) minimises ``sum(rho(r_data)) + sum(r_other**2)``
over one window of ``n`` frames.  Its variables are stored frame by frame, ``NV = 2 L + 3``
per frame: two tangent-plane coordinates ``(a, b)`` per link (column ``t * NV + 2 k + q``),
the log-scale (``t * NV + 2 L``) and the image translation (``t * NV + 2 L + 1 + c``).
The residual vector is the concatenation of the terms' blocks, in the order of the list
the solver is given; the Jacobian is sparse, its pattern fixed per window.

A term is an object with

``name``
    for messages;
``robust``
    True: Huber loss on consecutive (x, y) pairs of its rows (scale: the noise level, rows
    already divided by it); robust terms come first in the list;
``window(lo, hi) -> Term``
    the term restricted to frames ``lo:hi`` of the whole sequence (the solver works in
    overlapping windows); a term without per-frame data returns itself;
``n_rows(prob) -> int``
    how many rows it adds for this window;
``pattern(prob) -> [(rows, cols), ...]``
    the Jacobian's non-zeros as integer arrays, rows local to the block (0 .. n_rows-1),
    in the order :meth:`values` yields their values;
``residuals(prob, state) -> ndarray``
    the block's residuals (any shape; raveled C-order gives the rows);
``values(prob, state) -> [ndarray, ...]``
    the Jacobian's values, the same shapes as :meth:`pattern`'s arrays.

``prob`` is the window (:class:`engine.refine.lsq.Window`): ``n``, ``NV``, ``pairs``
(joint ``j``, link ``k`` on its path from the pelvis), the data ``x2 (n, J, 2)`` and
``sw (n, J)`` (square-rooted confidences), ``pose0 (n, J, 3)`` (the smooth estimate, pelvis
at 0), ``off0 (n, 2)``, ``s0 (n,)``, ``lengths (L,)``, and the weights ``ws``, ``wp (n, 1, 1)``,
``sigma`` (px), ``s_ref``, ``h_px``.  ``state`` (:class:`engine.refine.lsq.State`) holds the
pose at the current variables: ``P (n, J, 3)`` (pelvis at 0), ``s (n,)``, ``off (n, 2)``,
``ls (n,)``, ``dt (n, 2)``, ``k = s_ref / sigma``, and for the Jacobian ``dP (n, L, 2, 3)``,
the derivative of each link's vector (length times direction) by its ``(a, b)``: a joint
moves by the sum of ``dP`` over the links on its path.

A new term (a pose prior, foot contact) is one new class here, or anywhere, handed to
:func:`engine.refine.refine` / :func:`~engine.refine.lsq.solve_lsq` as ``extra_terms``.
:func:`default_terms` is the paper's objective plus the smoothness and the prior.
"""
from __future__ import annotations

import numpy as np

from ..skeleton import J, L


class Term:
    """Base of a residual block (module docstring); subclasses fill in the four methods."""

    name = "term"
    robust = False

    def window(self, lo: int, hi: int) -> "Term":
        return self

    def n_rows(self, prob) -> int:
        raise NotImplementedError

    def pattern(self, prob) -> list:
        raise NotImplementedError

    def residuals(self, prob, state) -> np.ndarray:
        raise NotImplementedError

    def values(self, prob, state) -> list:
        raise NotImplementedError


def _link_cols(prob, t, kk, q):
    """Columns of link parameter ``q`` of links ``kk`` at frames ``t``: (len(t), len(kk))."""
    return t[:, None] * prob.NV + 2 * kk[None, :] + q


class Data(Term):
    """The paper's ``E``: each 2D joint's reprojection error, in noise units, Huber-robust.

    Rows (t, j, c), c = x, y: ``sqrt(c_tj) (s_t P_tj[c] + off_t[c] - x_tj[c]) / sigma``.
    """

    name, robust = "data", True

    def n_rows(self, prob):
        return prob.n * J * 2

    def pattern(self, prob):
        n, NV = prob.n, prob.NV
        jj, kk = prob.pairs
        t = np.arange(n)
        rows, cols = [], []
        row = (t[:, None, None] * J + jj[None, :, None]) * 2 + np.arange(2)[None, None, :]  # (n,P,2)
        for q in range(2):                                   # a, b of link k
            rows.append(row)
            cols.append(np.broadcast_to(_link_cols(prob, t, kk, q)[..., None], row.shape))
        rows.append(((t[:, None, None] * J + np.arange(J)[None, :, None]) * 2 + np.arange(2)).ravel())
        cols.append(np.broadcast_to((t * NV + 2 * L)[:, None, None], (n, J, 2)).ravel())
        rows.append(((t[:, None, None] * J + np.arange(J)[None, :, None]) * 2 + np.arange(2)).ravel())
        cols.append(np.broadcast_to((t[:, None, None] * NV + 2 * L + 1 + np.arange(2)), (n, J, 2)).ravel())
        return list(zip(rows, cols))

    def residuals(self, prob, st):
        return prob.sw[..., None] * (st.s[:, None, None] * st.P[..., :2] + st.off[:, None] - prob.x2) / prob.sigma

    def values(self, prob, st):
        jj, kk = prob.pairs
        vals = []
        sw = prob.sw[:, jj]                                           # (n, P)
        for q in range(2):
            vals.append(sw[..., None] * st.s[:, None, None] * st.dP[:, kk, q, :2] / prob.sigma)
        sjw = prob.sw[..., None] / prob.sigma
        vals.append((sjw * st.s[:, None, None] * st.P[..., :2]).ravel())
        vals.append(np.broadcast_to(sjw, (prob.n, J, 2)).ravel())
        return vals


def _second_difference_cols(prob):
    m = max(prob.n - 2, 0)
    return m, np.arange(m)


class PoseSmoothness(Term):
    """Second differences of the 3D joints (pelvis-relative), Whittaker weight ``ws``.

    Rows (t, j, c) for t in 0..n-3: ``ws k (P_t - 2 P_t+1 + P_t+2)[j, c]``.
    """

    name = "pose smoothness"

    def n_rows(self, prob):
        return max(prob.n - 2, 0) * J * 3

    def pattern(self, prob):
        jj, kk = prob.pairs
        m, tm = _second_difference_cols(prob)
        out = []
        prow = (tm[:, None, None] * J + jj[None, :, None]) * 3 + np.arange(3)    # (m,P,3)
        for off in range(3):
            for q in range(2):
                out.append((prow, np.broadcast_to(_link_cols(prob, tm + off, kk, q)[..., None], prow.shape)))
        return out

    def residuals(self, prob, st):
        P = st.P
        return prob.ws * st.k * (P[:-2] - 2 * P[1:-1] + P[2:])

    def values(self, prob, st):
        jj, kk = prob.pairs
        m = max(prob.n - 2, 0)
        vals = []
        for off, c in zip(range(3), (1.0, -2.0, 1.0)):
            for q in range(2):
                vals.append(prob.ws * st.k * c * st.dP[off:off + m][:, kk, q, :])
        return vals


class ScaleSmoothness(Term):
    """Second differences of the log-scale, in the person's height in pixels over the noise."""

    name = "scale smoothness"

    def n_rows(self, prob):
        return max(prob.n - 2, 0)

    def pattern(self, prob):
        m, tm = _second_difference_cols(prob)
        return [(tm, (tm + off) * prob.NV + 2 * L) for off in range(3)]

    def residuals(self, prob, st):
        ls = st.ls
        return prob.ws * (prob.h_px / prob.sigma) * (ls[:-2] - 2 * ls[1:-1] + ls[2:])

    def values(self, prob, st):
        m = max(prob.n - 2, 0)
        return [np.full(m, prob.ws * (prob.h_px / prob.sigma) * c) for c in (1.0, -2.0, 1.0)]


class OffsetSmoothness(Term):
    """Second differences of the image translation (px over the noise)."""

    name = "translation smoothness"

    def n_rows(self, prob):
        return max(prob.n - 2, 0) * 2

    def pattern(self, prob):
        m, tm = _second_difference_cols(prob)
        return [(tm[:, None] * 2 + np.arange(2), (tm + off)[:, None] * prob.NV + 2 * L + 1 + np.arange(2))
                for off in range(3)]

    def residuals(self, prob, st):
        dt, off0 = st.dt, prob.off0
        return prob.ws / prob.sigma * (dt[:-2] - 2 * dt[1:-1] + dt[2:] + off0[:-2] - 2 * off0[1:-1] + off0[2:])

    def values(self, prob, st):
        m = max(prob.n - 2, 0)
        return [np.full((m, 2), prob.ws / prob.sigma * c) for c in (1.0, -2.0, 1.0)]


class SmoothPrior(Term):
    """The pull towards the smooth initial estimate: ``wp k (P - pose0)`` per joint and axis."""

    name = "smooth-estimate prior"

    def n_rows(self, prob):
        return prob.n * J * 3

    def pattern(self, prob):
        jj, kk = prob.pairs
        t = np.arange(prob.n)
        prow = (t[:, None, None] * J + jj[None, :, None]) * 3 + np.arange(3)     # (n,P,3)
        return [(prow, np.broadcast_to(_link_cols(prob, t, kk, q)[..., None], prow.shape)) for q in range(2)]

    def residuals(self, prob, st):
        return prob.wp * st.k * (st.P - prob.pose0)

    def values(self, prob, st):
        jj, kk = prob.pairs
        return [prob.wp * st.k * st.dP[:, kk, q, :] for q in range(2)]  # (n,1,1) * (n,P,3)


def default_terms() -> list:
    """Data, pose / scale / translation smoothness, smooth-estimate prior (this order)."""
    return [Data(), PoseSmoothness(), ScaleSmoothness(), OffsetSmoothness(), SmoothPrior()]
