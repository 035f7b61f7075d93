"""Depth flags proposed by the prior: for every link, the flag and its probability.

Under (scaled) orthography a link's depth flag does not change the image, so the 2D and the
depth magnitudes fix the pose up to one sign per link; the prior chooses among the ``2^L``
sign patterns.  A greedy search (single flips that lower ``-log p``, from both all-toward and
all-away starts) finds the best pattern; a link's probability is its flag's posterior with
every other flag held: ``1 / (1 + exp(-(cost(flipped) - cost(best))))``.
"""
from __future__ import annotations

import numpy as np

from ..skeleton import J, L
from .model import PosePrior

MAX_SWEEPS = 3 * L


def _flip_costs(prior: PosePrior, d):
    """(K, L) cost of each single flip of ``d (K, L, 3)``."""
    flipped = np.repeat(d[:, None], L, axis=1)
    idx = np.arange(L)
    flipped[:, idx, idx, 2] *= -1.0
    return prior.pose_cost(flipped)


def _descend(prior, d, fixed):
    cost = prior.pose_cost(d)
    for _ in range(MAX_SWEEPS):
        flips = _flip_costs(prior, d)
        flips[:, fixed] = np.inf
        best = np.argmin(flips, axis=1)
        gain = cost - flips[np.arange(len(d)), best]
        todo = np.flatnonzero(gain > 1e-9)
        if not todo.size:
            break
        d[todo, best[todo], 2] *= -1.0
        cost[todo] = flips[todo, best[todo]]
    return d, cost


def propose_flags(prior: PosePrior, directions, given=None):
    """The prior's depth flag of every link and its probability.

    Parameters
    ----------
    prior : PosePrior
    directions : ndarray of shape (K, L, 3)
        Unit link directions in the camera frame (z away); the signs of ``z`` are ignored.
    given : ndarray of shape (K, L), int, optional
        Flags the person set (+1 / -1; 0 = not set): kept, and the others proposed given them.

    Returns
    -------
    flags : ndarray of shape (K, L), int8
        +1 "away", -1 "toward".
    probability : ndarray of shape (K, L)
        Posterior probability of each proposed flag (1 where given).

    """
    d = np.array(directions, dtype=np.float64, copy=True)
    k = len(d)
    given = np.zeros((k, L), np.int8) if given is None else np.asarray(given, np.int8)
    fixed = given != 0
    mag = np.abs(d[..., 2])
    best_d, best_c = None, None
    for start in (1.0, -1.0):
        trial = d.copy()
        trial[..., 2] = np.where(fixed, given * mag, start * mag)
        # one fixed mask for all keyframes is not possible: descend per pattern of fixed links
        out = np.empty_like(trial)
        cost = np.empty(k)
        for mask in np.unique(fixed, axis=0):
            rows = np.flatnonzero((fixed == mask).all(axis=1))
            out[rows], cost[rows] = _descend(prior, trial[rows], mask)
        if best_d is None:
            best_d, best_c = out, cost
        else:
            better = cost < best_c
            best_d[better], best_c[better] = out[better], cost[better]
    flags = np.where(best_d[..., 2] >= 0, 1, -1).astype(np.int8)
    delta = _flip_costs(prior, best_d) - best_c[:, None]
    prob = 1.0 / (1.0 + np.exp(-np.clip(delta, -50, 50)))
    prob = np.where(fixed, 1.0, prob)
    return flags, prob


DOUBTFUL = 0.9
"""A proposed flag below this probability is left for the person to set."""


def propose_from_clicks(prior: PosePrior, joints_2d, lengths, noise_px, given=None, refine=True):
    """Proposed flags of clicked keyframes: depth magnitudes from the Bayesian Taylor lift
    (:func:`engine.lift.lift`, which the flags do not change), signs from the prior; with
    ``refine``, the magnitudes again from the MAP lift of those flags without holding them
    (:func:`engine.keypose_map.map_lift`, ``flag_weight=0``), and the signs proposed anew.

    Parameters
    ----------
    prior : PosePrior
    joints_2d : ndarray of shape (K, J, 2)
        Clicks, pixels.
    lengths : ndarray of shape (L,)
    noise_px : float or ndarray of shape (K,)
        Click noise (> 0 for the Bayesian depths).
    given : ndarray of shape (K, L), optional
        Flags already set (0 = not set).
    refine : bool

    Returns
    -------
    flags : ndarray of shape (K, L), int8
    probability : ndarray of shape (K, L)
    """
    from ..keypose_map import map_lift
    from ..lift import lift, link_directions
    x = np.asarray(joints_2d, np.float64)
    joints, _ = lift(x, np.ones((len(x), L), np.int8), lengths, noise_px=noise_px)
    flags, prob = propose_flags(prior, link_directions(joints), given)
    if refine:
        # The Bayesian depths are each link's alone; the MAP pose under the prior (the flags
        # only a start, not a constraint) gives depths that agree with each other.
        start = np.where(given != 0, given, flags) if given is not None else flags
        joints, *_ = map_lift(x, start, lengths, np.maximum(noise_px, 0.1), prior, flag_weight=0.0)
        flags, prob = propose_flags(prior, link_directions(joints), given)
    return flags, prob


def lengths_from_clicks(joints_2d, table=None, click_noise=0.02):
    """The person's limb lengths from the keyframes' clicks alone (before any transfer).

    :func:`engine.limb_lengths.estimate_from_2d` with the keyframes as independent frames (a
    rate of 1 frame a second: no smoothing or scale window spans two keyframes; no jump
    detection between them); with few keyframes its blend leans on the table.  The anthropometric table is not the person: a
    rendered character's arms 12-15% shorter relative to the legs turn into arms tilted
    out of the image plane (BENCHMARKS.md, issue 12, "Where the error comes from").

    Parameters
    ----------
    joints_2d : ndarray of shape (K, J, 2)
        Clicks, pixels; NaN where not marked.
    table : ndarray of shape (L,), optional
        Lengths to blend with (default the anthropometric table).
    click_noise : float
        Click noise as a share of the figure's image height
        (:data:`engine.reconstruct.CLICK_NOISE`); keyframes far apart have no jitter to
        measure it by.

    Returns
    -------
    lengths : ndarray of shape (L,)
        In the table's units, left = right.
    """
    from ..limb_lengths import estimate_from_2d
    x = np.asarray(joints_2d, np.float64)
    figure = np.nanmedian(np.nanmax(x[..., 1], axis=1) - np.nanmin(x[..., 1], axis=1))
    return estimate_from_2d(x, np.isfinite(x).all(-1).astype(np.float64), fps=1.0, table=table,
                            noise_px=max(float(click_noise) * float(figure), 0.1), jumps=False)[0]


def propose_keyframes(joints_2d, given, lengths=None, click_noise=0.02, prior=None):
    """Proposed flags of annotated keyframes, as the panel asks for them.

    Parameters
    ----------
    joints_2d : array_like of shape (K, J, 2)
        Every joint marked, pixels.
    given : array_like of shape (K, L), int
        Flags the person set (+1 / -1), 0 where the prior is to propose.
    lengths : array_like of shape (L,), optional
        The person's; default estimated from these clicks (:func:`lengths_from_clicks`).
    click_noise : float
        Click noise as a share of the figure's image height
        (:data:`engine.reconstruct.CLICK_NOISE`).
    prior : PosePrior or path, optional
        Default the committed prior; an unreadable one raises :class:`engine.EngineError`
        naming the file.

    Returns
    -------
    flags : ndarray of shape (K, L), int8
        The given flags where given, the proposed ones elsewhere.
    probability : ndarray of shape (K, L)
        Of each proposed flag; 1 where given.

    Examples
    --------
    >>> from engine.skeleton import default_limb_lengths
    >>> x = np.random.default_rng(0).normal(size=(1, 15, 2)) * 40   # doctest: +SKIP
    >>> flags, p = propose_keyframes(x, np.zeros((1, L)), default_limb_lengths())  # doctest: +SKIP
    """
    from .. import EngineError
    from .model import load
    x = np.asarray(joints_2d, np.float64)
    if x.ndim != 3 or x.shape[1:] != (J, 2) or not np.isfinite(x).all():
        raise EngineError("depth flags are proposed from keyframes with every joint marked")
    pp = prior if isinstance(prior, PosePrior) else load(prior)
    given = np.asarray(given, np.int8)
    noise = np.maximum(float(click_noise) * np.ptp(x[..., 1], axis=1), 0.1)
    lengths = lengths_from_clicks(x) if lengths is None else lengths
    flags, prob = propose_from_clicks(pp, x, lengths, noise, given)
    return np.where(given != 0, given, flags).astype(np.int8), np.where(given != 0, 1.0, prob)
