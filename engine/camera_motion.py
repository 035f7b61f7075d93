"""The main camera's rotation and zoom from the background (issue 13, part 1).

Model.  A broadcast camera turns (pan, tilt, roll) and zooms about a fixed centre: between
frames ``a`` and ``b`` every background point moves by the homography
``H_ab = K_b R_b R_a^T K_a^-1`` whatever the scene's depth, with ``K = [[f, 0, cx], [0, f, cy],
[0, 0, 1]]``, square pixels and the principal point at the image centre (pixel centres at
integer coordinates, so ``cx = (W - 1) / 2``).  The world frame here is camera 0's: ``R_0 = I``
and the camera centre at the origin.  A camera that moves its centre breaks the model: the
homography of a flat ground then stops being of that form, and the per-frame ``residual_px``
says by how much (a warning, the run goes on).

Measurement.  Per frame, the person's box (dilated) is masked out; corners are tracked from
the previous frame (``cv2.goodFeaturesToTrack`` + pyramidal Lucas-Kanade, forward-backward
checked) and fitted robustly (``cv2.findHomography``, RANSAC), which starts an intensity
alignment (:mod:`engine.align_ic`, homography) against an *anchor* frame, so that flat
grounds with lines and few corners are still aligned by every line pixel.  Drift control: each
frame is aligned to the anchor directly (errors do not add up frame by frame); the anchor moves
on only when the alignment to it weakens (correlation or overlap).  Frames that cannot be
aligned are flagged and their motion interpolated.

Decomposition.  ``H_0i`` centred on the principal point is ``K_i R_i K_0^-1`` up to scale.
Given ``f_0``, ``f_i`` follows from the equal row norms of ``H_0i K_0`` and ``R_i`` is the
nearest rotation; both are then refined per frame by least squares on where ``H_0i`` sends a
grid of the image (:func:`fit`).  ``f_0`` itself is self-calibrated (the value that makes every
``K_i^-1 H_0i K_0`` closest to a rotation) when the camera turns enough to tell; otherwise it
is ``focal_px`` if given, else :data:`DEFAULT_FOV_DEG`, and ``focal_source`` says which.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from . import EngineError
from .fileio import atomic_savez
from .background_track import measure_homographies

VERSION = 3
STATIC_DEG = 0.05
"""Largest rotation (degrees) and zoom (percent x 0.1) of a camera called static."""
MODEL_RESIDUAL = 0.015
"""Model residual of the worst tenth of the frames (share of the image width) above which the model is said not to
hold: what measurement error on thin court lines reaches on the bench scenes is below it."""
DEFAULT_FOV_DEG = 30.0
"""Horizontal field of view assumed when the focal length cannot be self-calibrated and none
is given: a typical broadcast framing; only the depth range of the world placement depends on
it (the person's sideways position does not)."""
SELF_CALIBRATE_TURN = 0.02
"""Least turn, as the image centre's largest move in image widths, for self-calibrating ``f_0``
(below it the camera is as good as static); above it :func:`self_calibrate`'s own test of a
distinct minimum decides.  The focal length's signature grows with the square of the turn, so
it needs homographies accurate to a small fraction of a pixel (:mod:`engine.align_ic`;
BENCHMARKS.md, "Grounded motion", for f_0's error against the turn)."""


@dataclass
class CameraMotion:
    """The camera's rotation and zoom over a video, in camera 0's frame.

    Attributes
    ----------
    R : ndarray of shape (N, 3, 3)
        World (camera 0) -> camera i rotation; ``x_cam_i = R[i] @ x_cam_0``.
    focal_px : ndarray of shape (N,)
        Focal length in pixels of the video's own size.
    H : ndarray of shape (N, 3, 3)
        Measured homography frame 0 -> frame i, pixels of the video's own size.
    flagged : ndarray of shape (N,) bool
        Frames not aligned (too little background, alignment failed): interpolated.
    residual_px : ndarray of shape (N,)
        Distance between the measured homography and the rotation-and-zoom model, median over
        the image, pixels; NaN on flagged frames.
    principal_point : ndarray of shape (2,)
    static : bool
        The camera did not measurably move: ``R`` is the identity and ``focal_px`` constant.
    model_ok : bool
        The fixed-centre model explains the background (median residual small).
    focal_source : str
        "self-calibrated", "given" or "default".
    warnings : list of str
    """
    R: np.ndarray
    focal_px: np.ndarray
    H: np.ndarray
    flagged: np.ndarray
    residual_px: np.ndarray
    principal_point: np.ndarray
    static: bool = False
    model_ok: bool = True
    focal_source: str = "default"
    warnings: list = field(default_factory=list)

    def K(self) -> np.ndarray:
        """(N, 3, 3) intrinsics."""
        return intrinsics(self.focal_px, self.principal_point)

    def arrays(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "warnings"}
        out["warnings"] = np.array(self.warnings, dtype=str)
        return out


def intrinsics(focal_px, principal_point) -> np.ndarray:
    """(N, 3, 3) square-pixel intrinsics with the given principal point."""
    f = np.atleast_1d(np.asarray(focal_px, float))
    K = np.zeros((len(f), 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = f
    K[:, :2, 2] = principal_point
    K[:, 2, 2] = 1.0
    return K


# ------------------------------------------------------------------------------ the model

def decompose(H, f0, principal_point):
    """Rotation and focal length of each frame from homographies frame 0 -> frame i.

    Parameters
    ----------
    H : ndarray of shape (N, 3, 3)
        Pixel homographies frame 0 -> frame i.
    f0 : float
        Focal length of frame 0 (px).
    principal_point : array_like of shape (2,)

    Returns
    -------
    R : ndarray of shape (N, 3, 3)
        Camera 0 -> camera i rotations.
    f : ndarray of shape (N,)

    Examples
    --------
    >>> from scipy.spatial.transform import Rotation
    >>> K0, K1 = intrinsics([800.0, 880.0], (320, 180))
    >>> R1 = Rotation.from_euler("yx", [2.0, -1.0], degrees=True).as_matrix()
    >>> R, f = decompose((K1 @ R1 @ np.linalg.inv(K0))[None], 800.0, (320, 180))
    >>> bool(np.allclose(R[0], R1)), round(float(f[0]), 6)
    (True, 880.0)
    """
    C = np.eye(3)
    C[:2, 2] = principal_point
    Hc = np.linalg.solve(C, H) @ C
    M = Hc @ np.diag([f0, f0, 1.0])
    r2 = np.einsum("nij,nij->ni", M, M)
    f = np.sqrt((r2[:, 0] + r2[:, 1]) / (2.0 * np.maximum(r2[:, 2], 1e-300)))
    A = M / np.stack([f, f, np.ones_like(f)], axis=1)[:, :, None]
    det = np.linalg.det(A)
    A = A / np.cbrt(det)[:, None, None]
    U, _, Vt = np.linalg.svd(A)
    D = np.ones((len(A), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    R = (U * D[:, None, :]) @ Vt
    return R, f


def _grid(size, step=32):
    w, h = size
    ys, xs = np.mgrid[0:h:step, 0:w:step]
    return np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)]


def fit(H, f0, principal_point, size):
    """Rotation and focal length per frame that best reproduce ``H`` on the image (pixels).

    The algebraic :func:`decompose` starts a per-frame Levenberg-Marquardt fit of the rotation
    vector and log focal length to where ``H`` sends a grid of image points: the algebraic
    projection leans on the small perspective terms of ``H``, which measurement noise moves
    most.

    Returns
    -------
    R : ndarray of shape (N, 3, 3)
    f : ndarray of shape (N,)
    residual : ndarray of shape (N,)
        Median grid distance (px) after the fit.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation
    R, f = decompose(H, f0, principal_point)
    p = _grid(size)
    K0inv = np.linalg.inv(intrinsics([f0], principal_point)[0])
    resid = np.zeros(len(H))
    for i in range(len(H)):
        q = p @ H[i].T
        target = (q[:, :2] / q[:, 2:3]).ravel()

        def res(x):
            Ki = intrinsics([np.exp(x[3])], principal_point)[0]
            m = p @ (Ki @ Rotation.from_rotvec(x[:3]).as_matrix() @ K0inv).T
            return (m[:, :2] / m[:, 2:3]).ravel() - target
        x0 = np.r_[Rotation.from_matrix(R[i]).as_rotvec(), np.log(f[i])]
        sol = least_squares(res, x0, method="lm", xtol=1e-10, ftol=1e-10)
        R[i], f[i] = Rotation.from_rotvec(sol.x[:3]).as_matrix(), np.exp(sol.x[3])
        resid[i] = np.median(np.linalg.norm(sol.fun.reshape(-1, 2), axis=1))
    return R, f, resid


def self_calibrate(H, principal_point, size, f_guess, frames=24):
    """``f_0`` (px) making the rotation-and-zoom model reproduce ``H`` best, or None when the
    cost does not single one out.  Fitted on the ``frames`` frames turned furthest from 0."""
    from scipy.optimize import minimize_scalar
    R, _ = decompose(H, f_guess, principal_point)
    turn = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    pick = np.sort(np.argsort(turn)[-frames:])
    Hs = H[pick]

    def cost(logf):
        return float(np.mean(fit(Hs, float(np.exp(logf)), principal_point, size)[2]))
    w = float(size[0])
    grid = np.log(np.geomspace(0.3 * w, 12.0 * w, 16))
    costs = np.array([cost(g) for g in grid])
    k = int(np.argmin(costs))
    if k in (0, len(grid) - 1) or costs[k] > 0.7 * min(costs[0], costs[-1]):
        return None
    res = minimize_scalar(cost, bracket=(grid[k - 1], grid[k], grid[k + 1]), options={"xtol": 1e-3})
    return float(np.exp(res.x))


def _interpolate(R, f, ok):
    """Flagged frames take the slerp of R and the log-linear f of their aligned neighbours."""
    from scipy.spatial.transform import Rotation, Slerp
    good = np.flatnonzero(ok)
    n = len(ok)
    if len(good) == 0:
        return np.repeat(np.eye(3)[None], n, 0), np.full(n, np.nan)
    t = np.clip(np.arange(n), good[0], good[-1])
    if len(good) == 1:
        return np.repeat(R[good[:1]], n, 0), np.full(n, f[good[0]])
    Rs = Slerp(good, Rotation.from_matrix(R[good]))(t).as_matrix()
    fs = np.exp(np.interp(np.arange(n), good, np.log(f[good])))
    Rs[ok], fs[ok] = R[ok], f[ok]
    return Rs, fs


def _cache_key(source, boxes, focal_px) -> str:
    from .cachekey import code_version, content_key  # the frames' content and the estimator's code
    digest = hashlib.sha1(np.ascontiguousarray(np.asarray(boxes, np.float64)).tobytes()).hexdigest()
    code = code_version(("camera_motion", "background_track", "align_ic"))
    return json.dumps({"version": VERSION, "code": code, "content": content_key(source), "n": len(source),
                       "start": getattr(source, "start", 0), "size": list(source.size),
                       "boxes": digest, "focal_px": focal_px}, sort_keys=True)


def _load(path, key):
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            kw = {f.name: z[f.name] for f in fields(CameraMotion)}
    except (OSError, KeyError, ValueError):
        return None
    kw["static"], kw["model_ok"] = bool(kw["static"]), bool(kw["model_ok"])
    kw["focal_source"], kw["warnings"] = str(kw["focal_source"]), [str(x) for x in kw["warnings"]]
    return CameraMotion(**kw)


def estimate_camera_motion(source, boxes, focal_px=None, progress=None, cache=None) -> CameraMotion:
    """The camera's rotation and zoom in every frame, from the background.

    Parameters
    ----------
    source : FrameSource
        :func:`engine.frames.open_frames`.
    boxes : ndarray of shape (N, 4)
        The person's box per frame (x0, y0, x1, y1), px, e.g. ``Localisation.bbox``; masked
        out (dilated by :data:`engine.background_track.BOX_DILATE`).  NaN rows: no mask on that frame.
    focal_px : float, optional
        Frame 0's focal length when known; else self-calibrated, or
        :data:`DEFAULT_FOV_DEG` when the camera turns too little to tell.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    cache : str or Path, optional
        An ``.npz`` file reused when made from the same video, boxes and ``focal_px``.

    Returns
    -------
    CameraMotion

    Raises
    ------
    EngineError
        ``boxes`` of the wrong shape, a non-positive ``focal_px``, no frame with background.
    """
    n = len(source)
    w, h = source.size
    boxes = np.asarray(boxes, float) if boxes is not None else np.full((n, 4), np.nan)
    if boxes.shape != (n, 4):
        raise EngineError(f"camera motion: person boxes have shape {boxes.shape}, expected ({n}, 4)")
    if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
        raise EngineError(f"camera motion: focal length {focal_px!r} px must be positive")
    key = _cache_key(source, boxes, focal_px) if cache is not None else None
    if cache is not None:
        hit = _load(cache, key)
        if hit is not None:
            return hit
    H, ok, reasons = measure_homographies(source, boxes, progress)
    if not ok.any():
        raise EngineError(f"{getattr(source, 'path', 'video')}: no frame shows enough background "
                          "to measure the camera's motion")
    pp = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    warnings = []
    f_default = 0.5 * w / np.tan(np.radians(DEFAULT_FOV_DEG) / 2)
    f0, source_ = (float(focal_px), "given") if focal_px is not None else (f_default, "default")
    c = H[ok] @ np.r_[pp, 1.0]
    turn = np.linalg.norm(c[:, :2] / c[:, 2:3] - pp, axis=1).max() / w
    if focal_px is None and turn >= SELF_CALIBRATE_TURN:
        fc = self_calibrate(H[ok], pp, (w, h), f0)
        if fc is not None:
            f0, source_ = fc, "self-calibrated"
    R, f, res = fit(H[ok], f0, pp, (w, h))         # once, with the f0 chosen
    angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    if source_ == "default":
        warnings.append(f"focal length unknown (the view turns {turn:.2f} image widths, too "
                        f"little to self-calibrate): assumed {f0:.0f} px ({DEFAULT_FOV_DEG:.0f} "
                        "degrees across); depths scale with it")
    resid = np.full(n, np.nan)
    resid[ok] = res
    Rfull, ffull = np.repeat(np.eye(3)[None], n, 0), np.full(n, f0)
    Rfull[ok], ffull[ok] = R, f
    Rfull, ffull = _interpolate(Rfull, ffull, ok)
    static = bool(angle.max() < STATIC_DEG and np.abs(f / f0 - 1).max() < STATIC_DEG / 100)
    if static:
        Rfull, ffull = np.repeat(np.eye(3)[None], n, 0), np.full(n, f0)
        warnings.append("static camera: no rotation or zoom measured; the identity is used")
    # a moving centre shows more the further it goes: the worse frames, not the median
    model_ok = bool(np.nanpercentile(resid, 90) <= MODEL_RESIDUAL * w)
    if not model_ok:
        warnings.append(f"the background does not move as a camera turning about a fixed centre "
                        f"(residual {np.nanpercentile(resid, 90):.1f} px on the worst tenth of the "
                        "frames): the camera probably "
                        "moves; the world placement is unreliable")
    if reasons:
        first = sorted(reasons)[:5]
        warnings.append(f"{len(reasons)} frame(s) without a camera measurement, interpolated "
                        f"(e.g. frame {first[0]}: {reasons[first[0]]}); frames "
                        + ", ".join(str(x) for x in first) + ("..." if len(reasons) > 5 else ""))
    cm = CameraMotion(R=Rfull, focal_px=ffull, H=H, flagged=~ok, residual_px=resid,
                      principal_point=pp, static=static, model_ok=model_ok,
                      focal_source=source_, warnings=warnings)
    if cache is not None:
        atomic_savez(cache, key=np.array(key), **cm.arrays())
    return cm
