"""Plane geometry shared by the stages: similarities in 2D and the quaternion hemisphere rule.

A 2D similarity (rotation, uniform scale, translation) is a ``(2, 3)`` array ``A`` with
``x' = A[:, :2] @ x + A[:, 2]`` (pixels, (x, y) from the top-left), or per frame the complex
pair ``(a, b)`` with ``z' = a z + b`` for ``z = x + iy``.  Three ways to get one:

* :func:`segment_similarity`: exactly, from one segment onto another (keyframe head and
  mid-feet onto a frame's, :func:`engine.transfer.align_head_feet`);
* :func:`unit_segment_similarity`: the same onto the unit segment (0, 0)-(0, 1) (the body
  frame of :func:`engine.edgels.body_transform`), in closed form;
* :func:`fit_similarity`: robust weighted least squares over many points per frame (the
  interpolation's control-point ranking, the refinement's scale and translation).

:func:`umeyama` is the one least-squares similarity of point sets in any dimension
(``(s, R, t)``, a proper rotation): the ground path against the truth, a retargeted rig
against the result.

Quaternions are (w, x, y, z); :func:`hemisphere_continuous` is the one sign rule for
tracks of them (result link rotations, Blender keys).
"""
from __future__ import annotations

import warnings

import numpy as np


def segment_similarity(a0, a1, b0, b1) -> np.ndarray:
    """The similarity taking the segment ``a0``-``a1`` onto ``b0``-``b1``.

    Parameters
    ----------
    a0, a1, b0, b1 : ndarray of shape (2,)
        End points; ``a1 - a0`` must be non-zero (the caller checks).

    Returns
    -------
    A : ndarray of shape (2, 3)
        ``A @ (a0, 1) = b0`` and ``A @ (a1, 1) = b1``.

    Examples
    --------
    >>> A = segment_similarity(np.zeros(2), np.array([1.0, 0]), np.array([1.0, 1]), np.array([1.0, 3]))
    >>> apply_affine(A, np.array([1.0, 0]))
    array([1., 3.])
    """
    va, vb = a1 - a0, b1 - b0
    z = complex(*vb) / complex(*va)  # scale and rotation as one complex number
    M = np.array([[z.real, -z.imag], [z.imag, z.real]])
    return np.hstack([M, (b0 - M @ a0)[:, None]])


def unit_segment_similarity(p0: np.ndarray, ux: float, uy: float, n2: float) -> np.ndarray:
    """The similarity taking ``p0`` to (0, 0) and ``p0 + (ux, uy)`` to (0, 1).

    ``n2 = ux**2 + uy**2`` (> 0), passed in because the caller checks it.  Closed form of
    :func:`segment_similarity` onto the unit segment.

    Returns
    -------
    A : ndarray of shape (2, 3)

    Examples
    --------
    >>> A = unit_segment_similarity(np.array([2.0, 0]), 0.0, 2.0, 4.0)
    >>> apply_affine(A, np.array([2.0, 2]))
    array([0., 1.])
    """
    M = np.array([[uy, -ux], [ux, uy]]) / n2  # M @ (ux, uy) = (0, 1)
    return np.hstack([M, (-M @ p0)[:, None]])


def apply_affine(A: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points (..., 2)`` mapped by ``A (2, 3)``."""
    return points @ A[:, :2].T + A[:, 2]


def fit_similarity(src: np.ndarray, dst: np.ndarray, weight: np.ndarray, rotation: bool = True,
                   iterations: int = 3):
    """Robust weighted 2D similarity (or scale + translation) from ``src`` to ``dst`` per frame.

    Least squares in complex form ``dst ~ a * src + b``, reweighted with Huber weights whose
    scale is the frame's own median residual, so a few bad joints do not drag the fit.

    Parameters
    ----------
    src, dst : ndarray of shape (N, P, 2)
        Points; NaN allowed where ``weight`` is 0.
    weight : ndarray of shape (N, P)
        Non-negative weights (confidence); 0 = missing.
    rotation : bool
        True: ``a`` complex (scale and rotation); False: ``a`` real (scale only).
    iterations : int
        Reweighting passes after the first fit.

    Returns
    -------
    a : ndarray of shape (N,), complex
    b : ndarray of shape (N,), complex
    residual : ndarray of shape (N, P)
        ``|a src + b - dst|``; NaN where the weight is 0.
    ok : ndarray of shape (N,), bool
        At least two weighted, distinct points; elsewhere ``a = 1, b = 0``.
    """
    w0 = np.where(np.isfinite(src).all(-1) & np.isfinite(dst).all(-1), np.asarray(weight, float), 0.0)
    w0 = np.clip(np.nan_to_num(w0), 0.0, None)
    zs = np.nan_to_num(src[..., 0] + 1j * src[..., 1]) * (w0 > 0)
    zd = np.nan_to_num(dst[..., 0] + 1j * dst[..., 1]) * (w0 > 0)
    w = w0.copy()
    a = np.ones(len(zs), complex)
    b = np.zeros(len(zs), complex)
    ok = np.zeros(len(zs), bool)
    for it in range(iterations + 1):
        sw = w.sum(1)
        safe = np.maximum(sw, 1e-300)
        ms = (w * zs).sum(1) / safe
        md = (w * zd).sum(1) / safe
        cs = zs - ms[:, None]
        cd = zd - md[:, None]
        den = (w * np.abs(cs) ** 2).sum(1)
        num = (w * np.conj(cs) * cd).sum(1)
        if not rotation:
            num = num.real
        ok = ((w0 > 0).sum(1) >= 2) & (den > 1e-12 * np.maximum(sw, 1e-300))
        a = np.where(ok, num / np.maximum(den, 1e-300), 1.0)
        b = np.where(ok, md - a * ms, 0.0)
        r = np.abs(a[:, None] * zs + b[:, None] - zd)
        if it == iterations:
            break
        valid = w0 > 0
        with warnings.catch_warnings():  # frames with no point at all: median is NaN, handled below
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.where(valid, r, np.nan), axis=1, keepdims=True)
        c = 1.345 * 1.4826 * np.maximum(np.nan_to_num(med), 1e-9)
        w = w0 * np.minimum(1.0, c / np.maximum(r, 1e-300))
    residual = np.where(w0 > 0, r, np.nan)
    return a, b, residual, ok


def umeyama(src: np.ndarray, dst: np.ndarray):
    """The similarity taking ``src`` onto ``dst`` in least squares (Umeyama 1991), no reflection.

    Parameters
    ----------
    src, dst : ndarray of shape (M, D)
        Corresponding points, any dimension ``D``.

    Returns
    -------
    s : float
    R : ndarray of shape (D, D)
        Proper rotation (det +1).
    t : ndarray of shape (D,)
        ``dst ~ s * src @ R.T + t``.

    Examples
    --------
    >>> src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> s, R, t = umeyama(src, 3 * src[:, ::-1] * [1, -1] + 5)     # turned 90 degrees, x3, moved
    >>> round(s, 6), R.round(6).tolist(), t.round(6).tolist()
    (3.0, [[0.0, 1.0], [-1.0, 0.0]], [5.0, 5.0])
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.ones(len(S))
    D[-1] = np.sign(np.linalg.det(U @ Vt)) or 1.0     # flip the weakest axis rather than reflect
    R = (U * D) @ Vt
    s = float((S * D).sum() / max((a ** 2).sum(1).mean(), 1e-12))
    return s, R, mu_d - s * R @ mu_s


def hemisphere_continuous(quats: np.ndarray, positive_first: bool = True) -> np.ndarray:
    """Flip signs so consecutive quaternions of each track have a non-negative dot product.

    ``q`` and ``-q`` are the same rotation, but Blender interpolates each quaternion
    component separately, so a sign change between keys sweeps the long way round.

    Parameters
    ----------
    quats : ndarray of shape (N, ..., 4)
        (w, x, y, z) along the first axis.
    positive_first : bool
        Also give the first frame ``w >= 0`` (Blender keys); False keeps its sign (the
        result's link rotations, continuous from wherever the interpolation started).

    Returns
    -------
    ndarray of shape (N, ..., 4)
        The same rotations.

    Examples
    --------
    >>> q = np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    >>> hemisphere_continuous(q)[:, 0]
    array([1., 1., 1.])
    """
    q = np.array(quats, float, copy=True)
    if q.shape[0] == 0:
        return q
    if positive_first:
        q[0] *= np.where(q[0, ..., :1] < 0, -1.0, 1.0)
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    sign = np.where(np.cumsum(flip, axis=0) % 2 == 1, -1.0, 1.0)
    q[1:] *= sign[..., None]
    return q
