"""The fitted pose prior: a Gaussian mixture over body-frame link directions.

Every model the build step tries (one Gaussian, a probabilistic PCA, a mixture) is stored
as a mixture: weights ``pi_c``, means ``mu_c`` and upper-triangular ``U_c`` with
``Sigma_c^-1 = U_c^T U_c``, over the features of :mod:`engine.prior.features`.

For least squares the density enters as a residual (:func:`residual`): at a pose ``x`` the
component ``c`` of least cost ``k_c + |U_c (x - mu_c)|^2 / 2`` (``k_c = -log pi_c -
log det U_c``) gives ``r = (U_c (x - mu_c), sqrt(2 (k_c - min k)))``, so that ``|r|^2 / 2`` is
``-log p(x)`` of the best component up to a constant (the max-mixture approximation; it is
continuous in ``x``).

File format (``.npz``, :data:`FORMAT` / :data:`VERSION`): ``format``, ``version``, ``kind``,
``weights (C,)``, ``means (C, D)``, ``prec_chol (C, D, D)``, ``length_log_ratio (3, L)`` (mean,
min, max of the log of each link's length over the table's, in the training data),
``length_log_std (L,)``, ``info`` (JSON text: sources, figures).
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import EngineError
from ..skeleton import L
from .features import D, features

FORMAT = "keypose-pose-prior"
VERSION = 1
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "data" / "pose_prior.npz"


@dataclass
class PosePrior:
    """A Gaussian mixture over :func:`engine.prior.features.features` (module docstring)."""
    kind: str
    weights: np.ndarray
    means: np.ndarray
    prec_chol: np.ndarray
    length_log_ratio: np.ndarray = field(default_factory=lambda: np.zeros((3, L)))
    length_log_std: np.ndarray = field(default_factory=lambda: np.full(L, 0.1))
    info: dict = field(default_factory=dict)

    @property
    def log_norm(self) -> np.ndarray:
        """(C,) ``k_c = -log pi_c - log det U_c``."""
        diag = np.diagonal(self.prec_chol, axis1=-2, axis2=-1)
        return -np.log(self.weights) - np.log(np.abs(diag)).sum(-1)

    def _whitened(self, x):
        """(..., C, D) ``U_c (x - mu_c)``."""
        x = np.asarray(x)
        # einsum, not BLAS: numpy's OpenBLAS splits a product by its thread count, which moved
        # the refinement's last bits between a 1- and a 2-thread run.
        return np.stack([np.einsum("...d,ed->...e", x - m, u) for m, u in zip(self.means, self.prec_chol)], axis=-2)

    def neg_log_density(self, x) -> np.ndarray:
        """``-log p(x)`` of features, (..., D) -> (...) (the full mixture; constant included)."""
        cost = self.log_norm + 0.5 * (self._whitened(np.asarray(x, float)) ** 2).sum(-1)
        top = cost.min(-1)
        return top - np.log(np.exp(top[..., None] - cost).sum(-1)) + 0.5 * D * np.log(2 * np.pi)

    def pose_cost(self, directions) -> np.ndarray:
        """``-log p`` of link directions, (..., L, 3) -> (...)."""
        return self.neg_log_density(features(np.asarray(directions, float)))

    def components(self, x) -> np.ndarray:
        """Index of the least-cost component of each pose, (..., D) -> (...) int."""
        w = self._whitened(np.real(x))
        return np.argmin(self.log_norm + 0.5 * (w ** 2).sum(-1), axis=-1)


def residual(prior: PosePrior, directions, component=None):
    """The prior's residual block of link directions.

    Parameters
    ----------
    prior : PosePrior
    directions : ndarray of shape (..., L, 3)
        Unit link directions (any rotation: the features are rotation-free).
    component : ndarray of int of shape (...), optional
        Component to use; default the least-cost one at ``directions``.

    Returns
    -------
    r : ndarray of shape (..., D + 1)
        ``|r|^2 / 2 = -log p`` of the best component, up to a constant.
    """
    x = features(directions)
    c = prior.components(x) if component is None else np.asarray(component)
    k = prior.log_norm
    w = np.take_along_axis(prior._whitened(x), np.asarray(c)[..., None, None], axis=-2)[..., 0, :]
    extra = np.sqrt(2.0 * np.maximum(k[c] - k.min(), 0.0))
    return np.concatenate([w, np.broadcast_to(extra, w.shape[:-1])[..., None] + 0 * w[..., :1]], axis=-1)


def residual_jacobian(prior: PosePrior, directions, component=None):
    """Jacobian of :func:`residual` over the directions (central differences).

    Real central differences, not the complex step: numpy's complex products round by the
    buffers' alignment (SIMD with or without FMA), which made two runs of the same input
    differ in their last bits; real elementwise operations round the same way every time.

    Parameters
    ----------
    prior : PosePrior
    directions : ndarray of shape (..., L, 3)
    component : ndarray of int of shape (...), optional

    Returns
    -------
    r : ndarray of shape (..., D + 1)
    jac : ndarray of shape (..., D + 1, L, 3)
        ``d r / d directions`` (the directions taken as free 3-vectors, not renormalised).
    """
    d = np.asarray(directions, float)
    x = features(d)
    c = prior.components(x) if component is None else np.asarray(component)
    h = 1e-6
    steps = np.eye(3 * L).reshape(3 * L, L, 3) * h                     # (3L, L, 3)
    # The whitening is linear for a fixed component: only the features need differencing.
    jx = (features(d[..., None, :, :] + steps) - features(d[..., None, :, :] - steps)) / (2 * h)  # (..., 3L, D)
    U = prior.prec_chol[c]                                              # (..., D, D)
    jw = np.einsum("...ed,...kd->...ek", U, jx)                        # (..., D, 3L); einsum, not BLAS
    r = residual(prior, d, c)
    jac = np.concatenate([jw, np.zeros(jw.shape[:-2] + (1, 3 * L))], axis=-2)   # the constant row
    return r, jac.reshape(r.shape + (L, 3))



def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def save(prior: PosePrior, path) -> Path:
    """Write ``prior`` atomically, byte for byte the same for the same prior (fixed zip dates).

    Returns
    -------
    Path
    """
    path = Path(path)
    arrays = {"format": np.array(FORMAT), "version": np.array(VERSION), "kind": np.array(prior.kind),
              "weights": prior.weights, "means": prior.means, "prec_chol": prior.prec_chol,
              "length_log_ratio": prior.length_log_ratio, "length_log_std": prior.length_log_std,
              "info": np.array(json.dumps(prior.info, sort_keys=True))}
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            zf.writestr(zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0)), _npy(arrays[name]),
                        compress_type=zipfile.ZIP_DEFLATED)
    tmp.replace(path)
    return path


def load(path=None) -> PosePrior:
    """Read a prior written by :func:`save`.

    Parameters
    ----------
    path : path-like, optional
        Default :data:`DEFAULT_PATH` (the committed prior).

    Raises
    ------
    EngineError
        Missing or unreadable file, another format or version, or bad arrays (names the file).
    """
    path = Path(DEFAULT_PATH if path is None else path)
    if not path.is_file():
        raise EngineError(f"pose prior {path} not found (make prior builds it)")
    try:
        with np.load(path, allow_pickle=False) as z:
            doc = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/np.load raise many kinds on a damaged file
        raise EngineError(f"pose prior {path} is not readable: {exc}") from None
    if str(doc.get("format", "")) != FORMAT:
        raise EngineError(f"{path} is not a pose prior (format {str(doc.get('format'))!r}, expected {FORMAT!r})")
    version = int(doc.get("version", -1))
    if version != VERSION:
        raise EngineError(f"pose prior {path} has format version {version}; this engine reads version "
                          f"{VERSION} (rebuild it with make prior)")
    try:
        prior = PosePrior(str(doc["kind"]), doc["weights"].astype(float), doc["means"].astype(float),
                          doc["prec_chol"].astype(float), doc["length_log_ratio"].astype(float),
                          doc["length_log_std"].astype(float), json.loads(str(doc["info"])))
    except (KeyError, ValueError) as exc:
        raise EngineError(f"pose prior {path} lacks or garbles {exc}") from None
    c = prior.weights.shape[0] if prior.weights.ndim == 1 else -1
    if (prior.means.shape != (c, D) or prior.prec_chol.shape != (c, D, D)
            or not all(np.isfinite(a).all() for a in (prior.weights, prior.means, prior.prec_chol))
            or not (prior.weights > 0).all()):
        raise EngineError(f"pose prior {path}: arrays of the wrong shape or not finite "
                          f"(expected {D} features)")
    return prior
