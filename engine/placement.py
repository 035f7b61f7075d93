"""Where a result stands in front of a camera, in metres (numpy only).

A result is orthographic and its unit is that of the limb lengths it was solved with: the
depth is only relative.  :func:`to_subject_height` gives it a metric scale from the
person's standing height; :func:`place_in_camera` then reads it as weak perspective
through a camera's intrinsics (built from the clip's own pixel size, not a render size),
which puts the person at depth ``f / scale``.  :func:`check_fits_clip` refuses a result
that was made for another clip.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .skeleton import LINKS, ROOT, default_limb_lengths


def result_height(joints_3d: np.ndarray) -> float:
    """Standing height (in the result's unit) whose anthropometric table best fits its limbs.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)

    Returns
    -------
    float
        ``H`` minimising ``sum_k (l_k - H f_k)^2`` over the median length ``l_k`` of each
        link, ``f_k`` its fraction of the height (:func:`engine.skeleton.default_limb_lengths`).
    """
    x = np.asarray(joints_3d, float)
    lengths = np.median(np.linalg.norm(x[:, LINKS[:, 1]] - x[:, LINKS[:, 0]], axis=2), axis=0)
    f = default_limb_lengths(1.0)
    return float(lengths @ f / (f @ f))


def to_subject_height(result: dict, height_m: float) -> dict:
    """The result scaled so the person is ``height_m`` metres tall (``scale`` follows).

    Parameters
    ----------
    result : dict with ``joints_3d (N, J, 3)`` and optionally ``scale (N,)`` (pixels per unit)
    height_m : float
        The person's standing height in metres.

    Returns
    -------
    dict
        A shallow copy with ``joints_3d`` (and ``root``) multiplied by ``c = height_m / H``
        and ``scale`` divided by it, so the image the result explains is unchanged.
    """
    if not (np.isfinite(height_m) and 0.3 <= height_m <= 3.0):
        raise EngineError(f"subject height {height_m} m: give the person's height in metres (0.3 to 3)")
    h = result_height(result["joints_3d"])
    if not (np.isfinite(h) and h > 0):
        raise EngineError("result: its limb lengths give no standing height")
    c = height_m / h
    out = dict(result, joints_3d=np.asarray(result["joints_3d"], float) * c)
    if "root" in result:
        out["root"] = np.asarray(result["root"], float) * c
    if "scale" in result:
        out["scale"] = np.asarray(result["scale"], float) / c
    return out


def place_in_camera(result: dict, K: np.ndarray) -> np.ndarray:
    """The reconstruction moved to where the camera ``K`` sees the person.

    The result is orthographic: pixel = ``scale * (X, Y) + principal_point``, depth only
    relative.  Read as weak perspective through ``K``, the person stands at depth
    ``Z = f / scale`` and the image offset of the principal point from ``K``'s centre is
    ``(pp - c) / scale`` in the same units; joints keep their relative depths.

    Parameters
    ----------
    result : dict with ``joints_3d (N, J, 3)``, ``scale (N,)``, ``principal_point (2,)``
    K : ndarray of shape (N, 3, 3) or (3, 3), the camera's intrinsics per frame, in the
        pixels of the clip the result was made from

    Returns
    -------
    ndarray of shape (N, J, 3), the camera's frame (OpenCV axes), units of the limb lengths
    """
    x3 = np.asarray(result["joints_3d"], float)
    n = x3.shape[0]
    K = np.broadcast_to(np.asarray(K, float), (n, 3, 3))
    s = np.asarray(result["scale"], float).reshape(n)
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise EngineError("result: scale must be positive and finite to place it in the camera")
    pp = np.asarray(result.get("principal_point", K[0, :2, 2]), float).reshape(2)
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    offset = np.empty((n, 3))
    offset[:, :2] = (pp[None] - K[:, :2, 2]) / s[:, None]
    offset[:, 2] = f / s - x3[:, ROOT, 2]
    return x3 + offset[:, None, :]


def check_fits_clip(result: dict, width: int, height: int, frames: int, source: str = "result") -> None:
    """Raise EngineError if ``result`` was not made for a ``width`` x ``height`` clip of ``frames``.

    Its 2D joints must lie on (or near: a quarter of the image beyond) the image, and it
    cannot have more rows than the clip has frames after its ``first_frame``.
    """
    x2 = np.asarray(result["joints_2d"], float)
    n = x2.shape[0]
    first = int(np.asarray(result.get("first_frame", 0)))
    if first + n > frames:
        raise EngineError(f"{source}: {n} frames from frame {first}, but the clip has {frames}: "
                          "a result made for another clip")
    with np.errstate(invalid="ignore"):
        lo, hi = np.nanmin(x2, axis=(0, 1)), np.nanmax(x2, axis=(0, 1))
    size = np.array([width, height], float)
    if np.isfinite(lo).all() and ((lo < -0.25 * size).any() or (hi > 1.25 * size).any()):
        raise EngineError(f"{source}: its 2D joints span x {lo[0]:.0f}..{hi[0]:.0f}, y {lo[1]:.0f}..{hi[1]:.0f} px, "
                          f"off the clip's {width} x {height} image: a result made for another clip size")
