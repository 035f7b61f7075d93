"""The pose prior as one residual block of the lsq refinement (:mod:`engine.refine.terms`).

Each frame adds the prior's ``D + 1`` rows (:func:`engine.prior.model.residual`) of its link
directions, times ``sqrt(weight)``: ``|r|^2 / 2`` is then ``weight * (-log p(pose))`` of the
best mixture component, so with ``weight = 1`` the fit is the frame's MAP pose under the
reprojection likelihood (the data rows are already in units of the noise).  The rows of a
frame depend only on that frame's ``2 L`` direction variables, so the normal equations stay
banded.

Frames far from a keyframe are then pulled toward plausible poses, not only toward the
slerp between key poses.
"""
from __future__ import annotations

import numpy as np

from ..refine.terms import Term
from ..skeleton import L, LINKS
from .model import D, PosePrior, residual, residual_jacobian

WEIGHT = 1.0
"""The prior's weight against the data: 1 is the posterior (both are negative log densities)."""


class PosePriorTerm(Term):
    """``sqrt(weight) * r_prior(directions_t)`` for every frame of the window.

    Parameters
    ----------
    prior : PosePrior
    weight : float
        Multiplies ``-log p``; :data:`WEIGHT` by default.

    Examples
    --------
    >>> from keypose.engine.prior import model
    >>> term = PosePriorTerm(model.load())
    >>> term.name
    'pose prior'
    """

    name = "pose prior"

    def __init__(self, prior: PosePrior, weight: float = WEIGHT):
        self.prior, self.sw = prior, float(np.sqrt(weight))

    def n_rows(self, prob):
        return prob.n * (D + 1)

    def pattern(self, prob):
        t = np.arange(prob.n)
        rows = (t[:, None, None] * (D + 1) + np.arange(D + 1)[None, :, None])        # (n, D+1, 1)
        shape = (prob.n, D + 1, L)
        return [(np.broadcast_to(rows, shape),
                 np.broadcast_to((t[:, None] * prob.NV + 2 * np.arange(L)[None, :] + q)[:, None, :], shape))
                for q in range(2)]

    def _directions(self, prob, st):
        lengths = np.asarray(prob.lengths, float)
        return (st.P[:, LINKS[:, 1]] - st.P[:, LINKS[:, 0]]) / lengths[None, :, None]    # (n, L, 3)

    def residuals(self, prob, st):
        return self.sw * residual(self.prior, self._directions(prob, st))

    def values(self, prob, st):
        _, jac = residual_jacobian(self.prior, self._directions(prob, st))               # (n, D+1, L, 3)
        lengths = np.asarray(prob.lengths, float)
        # A link's unit direction moves by dP / length (the parametrisation keeps the length).
        # A plain product and sum (no BLAS): the same bits at any thread count.
        return [self.sw * (jac * (st.dP[:, None, :, q, :] / lengths[None, None, :, None])).sum(-1)
                for q in range(2)]
