"""Foot contact as a residual block of the lsq refinement (issue 13, part 3).

The world solve (:mod:`engine.ground`) moves only the pelvis, so two planted feet whose
reconstructed poses jitter independently cannot both be held still.  This block moves the
legs: with the pelvis path ``T_i``, the camera's rotations ``R_i`` and the metric scale ``k``
of a first world solve held fixed, a foot's world position (camera 0's frame, metres) is

    ``W_if = T_i + k R_i^T P_if``

(``P`` the pelvis-relative pose of the refinement, :mod:`engine.refine.terms`), linear in the
pose.  Rows, each divided by its allowance (metres):

* a foot in contact at frames ``i - 1`` and ``i`` stays put: ``(W_if - W_(i-1)f) / STILL_SIGMA``;
* a foot in contact lies on the ground: ``(n . W_if - h) / PLANE_SIGMA``;
* no foot below it: ``min(0, n . W_if - h) / FLOOR_SIGMA`` on every frame (zero, with a zero
  Jacobian, while the foot is above).

:func:`engine.contact_refine.refine_with_contact` runs the world solve, this block and the
world solve again.

Examples
--------
>>> import numpy as np
>>> n = 4
>>> term = ContactTerm(np.repeat(np.eye(3)[None], n, 0), np.zeros((n, 3)), 1.0,
...                    np.array([0.0, -1.0, 0.0]), -0.9, np.ones((n, 2), bool))
>>> term.window(1, 3).contact.shape
(2, 2)
"""
from __future__ import annotations

import numpy as np

from .contact import FEET
from .refine.terms import Term

STILL_SIGMA = 0.005
"""A planted foot's frame-to-frame motion allowed (m), 1 sigma."""
PLANE_SIGMA = 0.01
"""A contact foot's distance from the ground allowed (m)."""
FLOOR_SIGMA = 0.005
"""A foot below the ground is pushed up this firmly (m)."""


class ContactTerm(Term):
    """Contact feet still and on the plane, every foot at or above it (module docstring).

    Parameters
    ----------
    R : ndarray of shape (N, 3, 3)
        Camera 0 -> camera i rotations.
    T : ndarray of shape (N, 3)
        Pelvis in camera 0's frame (m), from the world solve.
    k : float
        Metres per reconstruction unit.
    normal : ndarray of shape (3,)
        The ground's unit up normal in camera 0's frame.
    h : float
        The ankles' plane: ``normal . x = h`` (m).
    contact : ndarray of shape (N, 2) bool
        Left, right foot in contact.
    """

    name = "foot contact"

    def __init__(self, R, T, k, normal, h, contact):
        self.R, self.T = np.asarray(R, float), np.asarray(T, float)
        self.k, self.normal, self.h = float(k), np.asarray(normal, float), float(h)
        self.contact = np.asarray(contact, bool)
        c = self.contact
        still = np.argwhere(c[1:] & c[:-1])
        still[:, 0] += 1
        self.still, self.plane = still, np.argwhere(c)            # (frame, foot) rows
        self.floor = np.argwhere(np.ones_like(c))

    def window(self, lo, hi):
        return ContactTerm(self.R[lo:hi], self.T[lo:hi], self.k, self.normal, self.h, self.contact[lo:hi])

    def n_rows(self, prob):
        return 3 * len(self.still) + len(self.plane) + len(self.floor)

    @staticmethod
    def _links(prob, f):
        jj, kk = prob.pairs
        return kk[jj == FEET[f]]

    def _blocks(self):
        """(kind, foot, row indices, frames) of every block of rows."""
        base = {"still": 0, "plane": 3 * len(self.still), "floor": 3 * len(self.still) + len(self.plane)}
        for kind, pts in (("still", self.still), ("plane", self.plane), ("floor", self.floor)):
            for f in (0, 1):
                idx = np.flatnonzero(pts[:, 1] == f)
                yield kind, f, base[kind], idx, pts[idx, 0]

    def pattern(self, prob):
        NV, q = prob.NV, np.arange(2)
        out = []
        for kind, f, base, idx, t in self._blocks():
            kf = self._links(prob, f)
            m = len(kf)
            if kind == "still":
                rows = np.broadcast_to((base + 3 * idx[:, None, None, None] + np.arange(3)[None, :, None, None]),
                                       (len(idx), 3, m, 2))
                for tt in (t, t - 1):
                    cols = np.broadcast_to(tt[:, None, None, None] * NV + 2 * kf[None, None, :, None]
                                           + q[None, None, None, :], rows.shape)
                    out.append((rows, cols))
            else:
                rows = np.broadcast_to((base + idx)[:, None, None], (len(idx), m, 2))
                cols = np.broadcast_to(t[:, None, None] * NV + 2 * kf[None, :, None] + q[None, None, :], rows.shape)
                out.append((rows, cols))
        return out

    def _world_feet(self, st):
        """(n, 2, 3) the feet in camera 0's frame at the current pose."""
        feet = st.P[:, list(FEET)]                                   # (n, 2, 3)
        return self.T[:, None] + self.k * np.einsum("nji,nfj->nfi", self.R, feet)

    def residuals(self, prob, st):
        W = self._world_feet(st)
        s, p, fl = self.still, self.plane, self.floor
        r_still = (W[s[:, 0], s[:, 1]] - W[s[:, 0] - 1, s[:, 1]]) / STILL_SIGMA
        r_plane = (W[p[:, 0], p[:, 1]] @ self.normal - self.h) / PLANE_SIGMA
        r_floor = np.minimum(0.0, W[fl[:, 0], fl[:, 1]] @ self.normal - self.h) / FLOOR_SIGMA
        return np.concatenate([r_still.ravel(), r_plane, r_floor])

    def values(self, prob, st):
        W = self._world_feet(st)
        out = []
        for kind, f, _, idx, t in self._blocks():
            kf = self._links(prob, f)
            # dW/d(a, b) of link k: k R^T dP -> (frames, m links, 2, 3)
            G = lambda tt: self.k * np.einsum("tji,tmqj->tmqi", self.R[tt], st.dP[tt][:, kf])  # noqa: E731
            if kind == "still":
                for tt, sign in ((t, 1.0), (t - 1, -1.0)):
                    out.append(sign * np.transpose(G(tt), (0, 3, 1, 2)) / STILL_SIGMA)
            else:
                g = G(t) @ self.normal                                # (p, m, 2)
                if kind == "plane":
                    out.append(g / PLANE_SIGMA)
                else:
                    below = (W[t, f] @ self.normal - self.h) < 0
                    out.append(np.where(below[:, None, None], g, 0.0) / FLOOR_SIGMA)
        return out
