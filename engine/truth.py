"""Checks of a scene's ``truth.npz`` (ARCHITECTURE.md, "Scene truth") as it is read.

Every array the file has is checked against the frame count ``N`` of ``joints_2d``: its
shape, a numeric dtype, finiteness and range (focal lengths and heights > 0, rotations
orthonormal).  Arrays this version does not know are kept unchecked; the ones every
consumer needs (``joints_2d``, ``joints_cam``) must be there.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .skeleton import J, JOINT_NAMES

REQUIRED = ("joints_2d", "joints_cam")
_PER_FRAME = {"joints_world": (J, 3), "joints_cam": (J, 3), "joints_cam_ref": (J, 3), "joints_2d": (J, 2),
              "joints_2d_ref": (J, 2), "K": (3, 3), "R": (3, 3), "t": (3,), "K_ref": (3, 3), "R_ref": (3, 3),
              "t_ref": (3,), "feet_2d": (2, 2), "height_px": ()}
_POSITIVE_SCALARS = ("fps", "person_height")


def _numbers(a, key: str, source: str) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise EngineError(f"{source}: {key} has dtype {a.dtype}, expected numbers")
    return a


def _check_rotations(R, key: str, source: str) -> None:
    R = np.asarray(R, np.float64)
    err = np.abs(np.einsum("nab,ncb->nac", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(~(err < 1e-3) | ~(np.linalg.det(R) > 0))
    if bad.size:
        raise EngineError(f"{source}: {key} is not a rotation at frame {int(bad[0])}")


def validate_truth(truth: dict, source: str = "truth") -> dict:
    """Check a truth's arrays; returns them, or raises EngineError naming the array and frame."""
    missing = [k for k in REQUIRED if k not in truth]
    if missing:
        raise EngineError(f"{source}: not a scene truth (missing array(s) {missing})")
    x2 = _numbers(truth["joints_2d"], "joints_2d", source)
    if x2.ndim != 3 or x2.shape[0] == 0:
        raise EngineError(f"{source}: joints_2d has shape {x2.shape}, expected (N, {J}, 2) with N >= 1")
    n = x2.shape[0]
    for key, tail in _PER_FRAME.items():
        if key not in truth:
            continue
        a = _numbers(truth[key], key, source)
        if a.shape != (n,) + tail:
            raise EngineError(f"{source}: {key} has shape {a.shape}, expected {(n,) + tail}")
        bad = np.argwhere(~np.isfinite(a.reshape(n, -1)).all(axis=1))
        if bad.size:
            raise EngineError(f"{source}: {key} is not finite at frame {int(bad[0, 0])}")
    for key in ("K", "K_ref"):
        if key in truth and not (np.asarray(truth[key])[:, [0, 1], [0, 1]] > 0).all():
            raise EngineError(f"{source}: {key} has a focal length <= 0")
    for key in ("R", "R_ref"):
        if key in truth:
            _check_rotations(truth[key], key, source)
    if "height_px" in truth and not (np.asarray(truth["height_px"]) > 0).all():
        raise EngineError(f"{source}: height_px must be > 0 (frame {int(np.argmin(truth['height_px']))})")
    if "visible" in truth:
        v = np.asarray(truth["visible"])
        if v.shape != (n, J) or v.dtype.kind not in "biu":
            raise EngineError(f"{source}: visible has shape {v.shape}, dtype {v.dtype}; expected ({n}, {J}) bool")
    for key in _POSITIVE_SCALARS:
        if key in truth:
            v = _numbers(truth[key], key, source)
            if v.shape != () or not (np.isfinite(v) and v > 0):
                raise EngineError(f"{source}: {key} must be one positive number")
    for key in ("width", "height"):
        if key in truth:
            v = _numbers(truth[key], key, source)
            if v.shape != () or v.dtype.kind not in "iu" or not 0 < v <= 65536:
                raise EngineError(f"{source}: {key} must be one positive whole number of pixels")
    if "frames" in truth:
        f = _numbers(truth["frames"], "frames", source)
        if f.shape != (n,) or f.dtype.kind not in "iu" or (f < 0).any():
            raise EngineError(f"{source}: frames must be ({n},) whole numbers >= 0")
    if "joint_names" in truth:
        names = np.asarray(truth["joint_names"])
        if names.dtype.kind not in "US" or [str(x) for x in names.ravel()] != list(JOINT_NAMES):
            raise EngineError(f"{source}: joint_names are not the canonical {J} joints")
    return truth
