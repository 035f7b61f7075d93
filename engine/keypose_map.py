"""All key poses at once, as one MAP problem under the pose prior (``lift="map"``).

Unknowns: one set of limb lengths for the person (left = right; eight log-ratios over the
lengths given, softly held to them with the spread the prior's training data shows, and
clipped to its range), and per keyframe a scale ``s`` (pixels per length unit), the pelvis
pixel ``c`` and one direction per link (a free 3-vector, normalised inside; a residual holds
its norm at 1).  Residuals, each the square root of a negative log density:

* reprojection: ``(s (X_j - X_pelvis)_xy + c - x_j) / sigma`` for every joint, ``sigma`` the
  click noise (scaled orthography, as :mod:`engine.lift`);
* depth flags the person gave: ``FLAG_WEIGHT * max(0, -flag * z)`` of the link's unit
  direction (a soft constraint: a flag is kept unless the 2D itself contradicts it);
* the prior (:func:`engine.prior.model.residual`), on the rotation-free link directions;
* the lengths' log-ratios over their spread, and a gauge (their mean is 0: the scale ``s``
  absorbs the person's overall size).

The Jacobian is block-arrow sparse: a keyframe's rows depend on its own 45 unknowns and the 8
lengths.  So the key poses are solved with the lengths fixed by Levenberg-Marquardt batched
over all keyframes (forward-difference Jacobians and 45 x 45 solves, vectorised), the lengths
then by ``scipy.optimize.least_squares`` with the poses fixed, and the poses again
(:data:`ROUNDS`); the start is Taylor's rule (:func:`engine.lift.lift`, Bayesian with the
click noise).  ``least_squares`` with ``jac_sparsity`` on the whole problem was tried first:
its sparse trust-region solver (lsmr) took 15-25 s for 43 keyframes, the batched LM 1.3 s
CPU for a better optimum.
Without a prior (``prior=None``) the same problem is solved with the flags and lengths only.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from . import EngineError
from .lift import check_lengths, lift, link_directions
from .prior.model import PosePrior, residual as prior_residual
from .skeleton import J, L, LINK_NAMES, LINKS, ROOT, SYMMETRIC_LINKS, symmetrise_lengths

FLAG_WEIGHT = 30.0
"""A flag violated by a direction whose depth component is 0.1 costs 4.5 (in -log p)."""
NORM_WEIGHT = 10.0
CONTRADICTION = np.log(99.0)
"""A given flag whose flip the prior finds 99 times likelier is reported as "check this"."""
ITERATIONS = 12
TOLERANCE = 1e-5
"""Relative decrease of a keyframe's cost below which its LM iterations stop."""
ROUNDS = 1

_GROUP = np.arange(L)
for _a, _b in SYMMETRIC_LINKS:
    _GROUP[_a] = _b
_GROUPS, _GROUP = np.unique(_GROUP, return_inverse=True)
G = len(_GROUPS)
"""Independent limb lengths (left = right)."""
PER_KEY = 3 + 3 * L


def _joints(dirs, lengths):
    vec = dirs * lengths[:, None]
    out = np.zeros(dirs.shape[:-2] + (J, 3))
    for i, (a, b) in enumerate(LINKS):
        out[..., b, :] = out[..., a, :] + vec[..., i, :]
    return out


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12), n[..., 0]


def _key_residuals(q, lengths, x, sigma, flags, prior, prior_w, flag_w=FLAG_WEIGHT):
    """Rows of every keyframe, (..., K, PER_KEY) -> (..., K, R); leading dims batch trials."""
    log_s, c, v = q[..., 0], q[..., 1:3], q[..., 3:].reshape(q.shape[:-1] + (L, 3))
    dirs, norm = _unit(v)
    rel = _joints(dirs, lengths)                                            # pelvis at 0
    proj = (np.exp(log_s)[..., None, None] * rel[..., :2] + c[..., None, :] - x) / sigma[:, None, None]
    parts = [proj.reshape(proj.shape[:-2] + (2 * J,)),
             flag_w * np.maximum(0.0, -flags * dirs[..., 2]),
             NORM_WEIGHT * (norm - 1.0)]
    if prior is not None:
        parts.append(np.sqrt(prior_w) * prior_residual(prior, dirs))
    return np.concatenate(parts, axis=-1)


def _spd_solve(a, b):
    """Solve ``a x = b`` for a batch of symmetric positive definite ``a (K, n, n)``, ``b (K, n)``.

    Gaussian elimination vectorised over the batch (no pivoting is needed for SPD): LAPACK's
    batched solve calls a threaded BLAS once per small matrix, which on a loaded machine is
    hundreds of times slower.
    """
    a = np.array(a, dtype=np.float64, copy=True)
    b = np.array(b, dtype=np.float64, copy=True)
    n = a.shape[-1]
    for i in range(n):
        f = a[:, i + 1:, i] / a[:, i, i][:, None]                         # (K, n - i - 1)
        a[:, i + 1:, i:] -= f[..., None] * a[:, None, i, i:]
        b[:, i + 1:] -= f * b[:, i, None]
    x = np.empty_like(b)
    for i in range(n - 1, -1, -1):
        x[:, i] = (b[:, i] - (a[:, i, i + 1:] * x[:, i + 1:]).sum(-1)) / a[:, i, i]
    return x


def _solve_keys(q, lengths, args, iterations):
    """Levenberg-Marquardt on every keyframe at once (the keyframes are independent once the
    lengths are fixed): batched forward-difference Jacobians and 45 x 45 solves."""
    k, n = q.shape
    h = 1e-6
    eye = np.eye(n) * h
    lam = np.full(k, 1e-3)
    done = np.zeros(k, bool)
    r = _key_residuals(q, lengths, *args)
    cost = (r ** 2).sum(-1)
    for _ in range(iterations):
        rp = _key_residuals(q[None] + eye[:, None, :], lengths, *args)      # (n, K, R)
        jac = np.moveaxis((rp - r) / h, 0, -1)                                # (K, R, n)
        jt = np.swapaxes(jac, -1, -2)
        jtj = jt @ jac
        jtr = (jt @ r[..., None])[..., 0]
        diag = np.einsum("kii->ki", jtj)
        step = -_spd_solve(jtj + (lam[:, None] * (diag + 1e-9))[:, :, None] * np.eye(n), jtr)
        trial = q + step
        with np.errstate(over="ignore", invalid="ignore"):    # a wild trial step is rejected
            r_t = _key_residuals(trial, lengths, *args)
            cost_t = np.nan_to_num((r_t ** 2).sum(-1), nan=np.inf)
        better = cost_t < cost
        q = np.where(better[:, None], trial, q)
        r = np.where(better[:, None], r_t, r)
        gain = np.where(better, (cost - cost_t) / np.maximum(cost, 1e-12), 0.0)
        cost = np.where(better, cost_t, cost)
        lam = np.clip(np.where(better, lam / 3.0, lam * 4.0), 1e-9, 1e9)
        done |= better & (gain < TOLERANCE)
        if done.all():
            break
    return q, cost


def _solve_lengths(g, q, base, args, g_std):
    """The shared lengths with the key poses fixed (least squares over G log-ratios)."""
    def fun(gg):
        r = _key_residuals(q, base * np.exp(gg[_GROUP]), *args)
        return np.concatenate([gg / g_std, [100.0 * gg.mean()], r[..., :2 * J].ravel()])
    return least_squares(fun, g, method="trf", max_nfev=20).x


def map_lift(joints_2d, depth, lengths, noise_px, prior: PosePrior = None, prior_weight=1.0,
             frames=None, iterations=ITERATIONS, flag_weight=FLAG_WEIGHT):
    """The MAP key poses of all keyframes together (module docstring).

    Parameters
    ----------
    joints_2d : array_like of shape (K, J, 2)
        Clicked joints, pixels (any origin: e.g. centred on the image).
    depth : array_like of shape (K, L)
        The person's flags, +1 away / -1 toward (every flag given).
    lengths : array_like of shape (L,)
        Limb lengths to start from and hold the solution near (e.g. the table's).
    noise_px : float or array_like of shape (K,)
        Click noise per coordinate, pixels, > 0.
    prior : PosePrior, optional
        None solves without a prior.
    prior_weight : float
        Multiplies the prior's ``-log p``.
    frames : array_like of shape (K,), optional
        Video frames, for error messages and the "check this" list.
    flag_weight : float
        Weight of the flags' hinge (:data:`FLAG_WEIGHT`); 0 treats the flags as a start only.
    iterations : int
        Levenberg-Marquardt iterations per round (:data:`ROUNDS` rounds, lengths between).

    Returns
    -------
    joints_3d : ndarray of shape (K, J, 3)
        Camera frame as :func:`engine.lift.lift` (x, y = pixel / s at the pelvis, pelvis z = 0).
    s : ndarray of shape (K,)
    lengths : ndarray of shape (L,)
        The person's lengths (left = right).
    check : list of (frame, link name)
        Given flags the prior finds at least 99 times less likely than their flip.

    Raises
    ------
    EngineError
        As :func:`engine.lift.lift` (missing joint or flag, bad lengths), or noise <= 0.
    """
    x = np.asarray(joints_2d, np.float64)
    lengths = check_lengths(lengths)
    k = len(x)
    sigma = np.broadcast_to(np.asarray(noise_px, np.float64), (k,)).copy()
    if not (np.isfinite(sigma).all() and (sigma > 0).all()):
        raise EngineError(f"map_lift needs a positive click noise, got {noise_px!r}")
    flags = np.asarray(depth)
    joints0, s0 = lift(x, flags, lengths, frames=frames, noise_px=sigma)    # validates, starts
    names = np.arange(k) if frames is None else np.asarray(frames)
    base = symmetrise_lengths(lengths)
    g_std = (np.full(G, 0.1) if prior is None
             else np.maximum(prior.length_log_std[_GROUPS], 0.02))
    q = np.concatenate([np.log(s0)[:, None], x[:, ROOT],
                        link_directions(joints0).reshape(k, -1)], axis=1)
    g = np.zeros(G)
    args = (x, sigma, flags.astype(np.float64), prior, float(prior_weight), float(flag_weight))
    for _ in range(ROUNDS):
        q, _ = _solve_keys(q, base * np.exp(g[_GROUP]), args, iterations)
        g = _solve_lengths(g, q, base, args, g_std)
    q, _ = _solve_keys(q, base * np.exp(g[_GROUP]), args, iterations)
    log_s, c, v = q[:, 0], q[:, 1:3], q[:, 3:].reshape(k, L, 3)
    if prior is not None:
        lo, hi = prior.length_log_ratio[1:, _GROUPS] - prior.length_log_ratio[0, _GROUPS]
        g = np.clip(g, lo, hi)
    out_lengths = base * np.exp(g[_GROUP])
    s = np.exp(log_s)
    dirs, _ = _unit(v)
    joints = _joints(dirs, out_lengths)
    joints[..., :2] += (c / s[:, None])[:, None, :]
    return joints, s, out_lengths, _contradictions(prior, dirs, flags, names)


def _contradictions(prior, dirs, flags, names):
    if prior is None:
        return []
    d = dirs.copy()
    d[..., 2] = flags * np.abs(d[..., 2])        # the pose with the person's flags
    here = prior.pose_cost(d)
    out = []
    for link in range(L):
        other = d.copy()
        other[:, link, 2] *= -1.0
        worse = here - prior.pose_cost(other)
        for r in np.flatnonzero(worse > CONTRADICTION):
            out.append((int(names[r]), LINK_NAMES[link]))
    return sorted(out)
