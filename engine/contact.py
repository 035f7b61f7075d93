"""Foot contact: detection with hysteresis, and the contact / ground residuals (issue 13).

The residuals are pure functions of world joint positions and the ground plane, each with its
Jacobian, so that any solver can stack them: :mod:`engine.ground`'s world solve does today
(per-frame depth), and a refinement "term" block can tomorrow (chain ``d r / d W`` with
``d W / d params``).  The plane is ``n . x = h`` with ``n`` the unit up normal; a foot point is
its ankle joint, which stands ``ankle_height`` above the ground when planted.

Examples
--------
>>> W = np.zeros((3, 2, 3)); W[:, 0, 0] = [0.0, 0.01, 0.03]
>>> contact = np.array([[True, False]] * 3)
>>> r, rows = stillness_residual(W, contact)
>>> r[:, 0].round(3).tolist(), rows.tolist()
([0.01, 0.02], [[1, 0], [2, 0]])
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .skeleton import JOINT_INDEX

FEET = (JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"])
"""Joint index of the left and the right foot point (the ankle)."""
ANKLE_HEIGHT = 0.039
"""Ankle joint above the floor, share of standing height (Drillis & Contini in Winter 2009)."""
SPEED_ON, SPEED_OFF = 0.25, 0.6
"""A foot enters contact below SPEED_ON m/s and leaves above SPEED_OFF (hysteresis)."""
HEIGHT_ON, HEIGHT_OFF = 0.06, 0.12
"""... and is low: within HEIGHT_ON m of the ground to enter, leaves above HEIGHT_OFF."""
MIN_RUN_S = 0.1
"""Contact runs shorter than this are dropped (a foot passing slowly through its lowest point)."""


def hysteresis(on: np.ndarray, off: np.ndarray, min_run: int = 1) -> np.ndarray:
    """Per column, a state that turns on where ``on`` and stays on until ``off``.

    Parameters
    ----------
    on, off : ndarray of shape (N, M) bool
        ``on`` must imply ``not off``.
    min_run : int
        Runs shorter than this are removed.

    Returns
    -------
    ndarray of shape (N, M) bool

    Examples
    --------
    >>> on = np.array([0, 1, 0, 0, 0, 0], bool)[:, None]
    >>> off = np.array([1, 0, 0, 0, 1, 1], bool)[:, None]
    >>> hysteresis(on, off)[:, 0].astype(int).tolist()
    [0, 1, 1, 1, 0, 0]
    """
    on, off = np.asarray(on, bool), np.asarray(off, bool)
    state = np.zeros(on.shape, bool)
    cur = np.zeros(on.shape[1], bool)
    for i in range(on.shape[0]):
        cur = (cur | on[i]) & ~off[i]
        state[i] = cur
    if min_run > 1:
        for m in range(state.shape[1]):
            col = np.r_[False, state[:, m], False].astype(np.int8)
            starts, stops = np.flatnonzero(np.diff(col) == 1), np.flatnonzero(np.diff(col) == -1)
            for a, b in zip(starts, stops):
                if b - a < min_run:
                    state[a:b, m] = False
    return state


def detect_contact(speed, height, fps, min_run_s=MIN_RUN_S) -> np.ndarray:
    """Contact per foot per frame: nearly still and low, with hysteresis.

    Parameters
    ----------
    speed : ndarray of shape (N, 2)
        Each foot's speed in the world, m/s (left, right); NaN = unknown (no contact begins).
    height : ndarray of shape (N, 2)
        Each foot's height above the ground, m (0 when planted).
    fps : float
    min_run_s : float

    Returns
    -------
    contact : ndarray of shape (N, 2) bool
    """
    speed, height = np.asarray(speed, float), np.asarray(height, float)
    if speed.shape != height.shape or speed.ndim != 2 or speed.shape[1] != 2:
        raise EngineError(f"contact: speed {speed.shape} and height {height.shape} must both be (N, 2)")
    # A 3-frame median keeps one noisy frame from breaking a contact run.
    s = speed.copy()
    if len(s) >= 3:
        s[1:-1] = np.nanmedian(np.stack([speed[:-2], speed[1:-1], speed[2:]]), axis=0)
    with np.errstate(invalid="ignore"):
        on = (s < SPEED_ON) & (height < HEIGHT_ON)
        off = ~((s <= SPEED_OFF) & (height <= HEIGHT_OFF))
    return hysteresis(on, off, max(1, int(round(min_run_s * fps))))


# ------------------------------------------------------------------------------ residuals

def stillness_residual(W_feet, contact):
    """A planted foot does not move: its displacement between consecutive contact frames.

    Parameters
    ----------
    W_feet : ndarray of shape (N, 2, 3)
        Foot points in the world.
    contact : ndarray of shape (N, 2) bool

    Returns
    -------
    r : ndarray of shape (M, 3)
        ``W[i, f] - W[i - 1, f]`` for each frame ``i`` with foot ``f`` in contact at ``i - 1``
        and ``i``.  Jacobian: ``+I`` on ``W[i, f]``, ``-I`` on ``W[i - 1, f]``.
    rows : ndarray of shape (M, 2) int
        ``(i, f)`` of each residual.
    """
    c = np.asarray(contact, bool)
    both = c[1:] & c[:-1]
    i, f = np.nonzero(both)
    i = i + 1
    return W_feet[i, f] - W_feet[i - 1, f], np.c_[i, f]


def plane_residual(W_feet, mask, normal, h):
    """Signed height of foot points above the plane ``n . x = h``, where ``mask``.

    Parameters
    ----------
    W_feet : ndarray of shape (N, 2, 3)
    mask : ndarray of shape (N, 2) bool
    normal : array_like of shape (3,)
        Unit up normal.
    h : float

    Returns
    -------
    r : ndarray of shape (M,)
        ``n . W[i, f] - h``.  Jacobian: ``n`` on ``W[i, f]``, ``-1`` on ``h``, ``W[i, f]`` on ``n``.
    rows : ndarray of shape (M, 2) int
    """
    i, f = np.nonzero(np.asarray(mask, bool))
    return W_feet[i, f] @ np.asarray(normal, float) - h, np.c_[i, f]


def penetration_residual(W_feet, normal, h):
    """How far each foot point is below the plane (0 where at or above it).

    Returns
    -------
    r : ndarray of shape (M,)
        ``min(0, n . W[i, f] - h)`` over the points below the plane only; its Jacobian is
        that of :func:`plane_residual` on those rows.
    rows : ndarray of shape (M, 2) int
    """
    d = W_feet @ np.asarray(normal, float) - h
    i, f = np.nonzero(d < 0)
    return d[i, f], np.c_[i, f]
