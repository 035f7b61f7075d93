"""Fitting the prior's candidate models to feature rows (deterministic for a given seed)."""
from __future__ import annotations

import numpy as np

from .model import PosePrior

VAR_FLOOR = 1e-4
"""Smallest variance along any axis (a direction component's spread of 0.01): features that
are nearly constant in the data (the hips' links) would otherwise get an unbounded density."""


def _chol_prec(cov):
    """Upper-triangular U with U^T U = cov^-1, (..., D, D)."""
    lower = np.linalg.cholesky(np.linalg.inv(cov))
    return np.swapaxes(lower, -1, -2)


def fit_gaussian(x, weights=None) -> tuple:
    """Mean and floored covariance of rows ``x (N, D)``."""
    w = np.ones(len(x)) if weights is None else weights
    mu = (w[:, None] * x).sum(0) / w.sum()
    xc = x - mu
    cov = (w[:, None] * xc).T @ xc / w.sum()
    return mu, cov + VAR_FLOOR * np.eye(x.shape[1])


def gaussian(x) -> PosePrior:
    mu, cov = fit_gaussian(x)
    return PosePrior("gaussian", np.ones(1), mu[None], _chol_prec(cov)[None])


def ppca(x, q: int) -> PosePrior:
    """Probabilistic PCA (Tipping & Bishop 1999): ``Sigma = W W^T + sigma^2 I``, ``q`` factors."""
    mu, cov = fit_gaussian(x)
    vals, vecs = np.linalg.eigh(cov)
    vals, vecs = vals[::-1], vecs[:, ::-1]
    sigma2 = vals[q:].mean()
    model = (vecs[:, :q] * (vals[:q] - sigma2)) @ vecs[:, :q].T + sigma2 * np.eye(len(mu))
    return PosePrior(f"ppca{q}", np.ones(1), mu[None], _chol_prec(model)[None])


def gmm(x, components: int, seed: int = 0, iterations: int = 30) -> PosePrior:
    """A full-covariance Gaussian mixture by EM, seeded by k-means++ (``seed``)."""
    rng = np.random.default_rng(seed)
    n, d = x.shape
    centres = [x[rng.integers(n)]]
    dist = ((x - centres[0]) ** 2).sum(1)
    for _ in range(components - 1):
        centres.append(x[rng.choice(n, p=dist / dist.sum())])
        dist = np.minimum(dist, ((x - centres[-1]) ** 2).sum(1))
    means = np.array(centres)
    label = np.argmin(((x[:, None] - means[None]) ** 2).sum(-1), axis=1)
    resp = np.eye(components)[label]
    prior = None
    for _ in range(iterations):
        nk = resp.sum(0) + 1e-9
        keep = nk > d                      # a component must explain more than D poses
        resp, nk = resp[:, keep], nk[keep]
        params = [fit_gaussian(x, resp[:, c]) for c in range(resp.shape[1])]
        prior = PosePrior(f"gmm{components}", nk / nk.sum(), np.array([p[0] for p in params]),
                          _chol_prec(np.array([p[1] for p in params])))
        cost = prior.log_norm + 0.5 * (prior._whitened(x) ** 2).sum(-1)       # (N, C)
        resp = np.exp(cost.min(1, keepdims=True) - cost)
        resp /= resp.sum(1, keepdims=True)
    return prior
