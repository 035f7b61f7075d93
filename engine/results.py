"""The result file every run writes (``result.npz``) and every consumer reads.

Required arrays (N frames, J = 15 joints, K annotated frames, L = 14 links):

``joint_names (J,)``
    canonical names, :data:`engine.skeleton.JOINT_NAMES`.
``joints_3d (N, J, 3)``
    reconstruction in the main camera's frame, orthographic: x right, y down, z away
    from the camera; units of the limb lengths used (metres with the default table).
``joints_2d (N, J, 2)``
    the 2D joints the reconstruction was fitted to, pixels (x, y) from the top-left; NaN
    only where ``confidence`` is 0.
``annotated_frames (K,)``
    0-based frames a person (or the simulated annotator) annotated.

Optional arrays stages add: ``confidence (N, J)``, ``link_quats (N, L, 4)`` (w, x, y, z)
rotation taking each link's rest direction (:data:`REST_DIRECTION`) to its direction in
the camera frame, ``root (N, 3)`` pelvis trajectory, ``scale (N,)`` pixels per unit,
``status (N,)`` (:data:`STATUS_NAMES`), ``keyframes_upper``, ``keyframes_lower``,
``assign_upper (N,)``, ``assign_lower (N,)``, ``limb_lengths (L,)``, ``fps``.

World frame (:mod:`engine.world`; absent when the camera's motion could not be modelled):
``joints_world (N, J, 3)`` metres, z up, the ground at z = 0; ``camera_R (N, 3, 3)``,
``camera_t (N, 3)`` the main camera, world -> camera ``x_cam = R @ x_world + t`` (OpenCV
axes); ``focal_px (N,)``; ``contact (N, 2)`` bool, left and right foot on the ground;
``camera_flagged (N,)`` bool, frames whose camera was interpolated; ``person_height_m``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import EngineError
from .fileio import atomic_savez, load_npz
from .skeleton import J, JOINT_NAMES

REQUIRED = ("joint_names", "joints_3d", "joints_2d", "annotated_frames")
STATUS_NAMES = ("control_point", "interpolated", "refined", "outlier_replaced", "missing_2d")
"""Per-frame status codes: ``status[i]`` indexes this tuple."""
REST_DIRECTION = np.array([0.0, -1.0, 0.0])
"""A link's rest direction in the camera frame: straight up the image (y down)."""


def _real(a, key: str, source: str) -> np.ndarray:
    """A real-valued numeric array (not bool, complex or text)."""
    a = np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise EngineError(f"{source}: {key} has dtype {a.dtype}, expected numbers")
    return a


def _shaped(a, key: str, shape: tuple, source: str) -> np.ndarray:
    a = _real(a, key, source)
    if a.shape != shape:
        raise EngineError(f"{source}: {key} has shape {a.shape}, expected {shape}")
    return a


def _finite(a, key: str, source: str, allow_nan: bool = False) -> None:
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        where = np.argwhere(bad)[0]
        raise EngineError(f"{source}: {key} is not finite at index {tuple(int(i) for i in where)}")


def _indices(a, key: str, n: int, source: str, low: int = 0, label: str = None) -> np.ndarray:
    """A 1-D array of whole numbers in ``low .. n - 1``."""
    a = _real(a, key, source)
    if a.ndim != 1:
        raise EngineError(f"{source}: {key} has shape {a.shape}, expected one dimension")
    if a.dtype.kind == "f" and not (np.isfinite(a) & (a == np.round(a))).all():
        raise EngineError(f"{source}: {key} holds values that are not whole numbers")
    if a.size and (a.min() < low or a.max() >= n):
        raise EngineError(f"{source}: {label or key + ' holds'} {a.min() if a.min() < low else a.max()} is outside "
                          f"{low}..{n - 1}")
    return a


def _optional(arrays: dict, n: int, source: str) -> None:
    """Shapes, types and ranges of the optional arrays that are present."""
    from .skeleton import L
    per_frame = {"link_quats": (n, L, 4), "root": (n, 3), "scale": (n,), "initial_joints_3d": (n, J, 3)}
    for key, shape in per_frame.items():
        if key in arrays:
            _finite(_shaped(arrays[key], key, shape, source), key, source)
    if "link_quats" in arrays:
        norm = np.linalg.norm(np.asarray(arrays["link_quats"], np.float64), axis=-1)
        if (np.abs(norm - 1) > 1e-3).any():
            f, i = np.argwhere(np.abs(norm - 1) > 1e-3)[0]
            raise EngineError(f"{source}: link_quats is not a unit quaternion at frame {f}, link {i}")
    if "scale" in arrays and not (np.asarray(arrays["scale"]) > 0).all():
        raise EngineError(f"{source}: scale must be > 0 (frame {int(np.argmin(np.asarray(arrays['scale'])))})")
    if "status" in arrays:
        st = _indices(arrays["status"], "status", len(STATUS_NAMES), source)
        if st.shape != (n,):
            raise EngineError(f"{source}: status has shape {st.shape}, expected ({n},)")
    for part in ("upper", "lower"):
        if f"keyframes_{part}" in arrays:
            kf = _indices(arrays[f"keyframes_{part}"], f"keyframes_{part}", n, source)
            if f"assign_{part}" in arrays:
                asg = _indices(arrays[f"assign_{part}"], f"assign_{part}", max(len(kf), 1), source)
                if asg.shape != (n,):
                    raise EngineError(f"{source}: assign_{part} has shape {asg.shape}, expected ({n},)")
    if "limb_lengths" in arrays:
        ll = _shaped(arrays["limb_lengths"], "limb_lengths", (L,), source)
        if not (np.isfinite(ll) & (ll > 0)).all():
            raise EngineError(f"{source}: limb_lengths must be finite and > 0")
    for key in ("fps", "first_frame"):
        if key in arrays:
            v = _real(arrays[key], key, source)
            if v.shape != () or not np.isfinite(v) or v < 0 or (key == "fps" and not v > 0):
                raise EngineError(f"{source}: {key} must be one number >= 0 (fps > 0), got shape {v.shape}")
    if "outlier" in arrays:
        o = np.asarray(arrays["outlier"])
        if o.shape != (n, J) or o.dtype.kind not in "biu":
            raise EngineError(f"{source}: outlier has shape {o.shape} and dtype {o.dtype}, expected ({n}, {J}) bool")


def validate(arrays: dict, source: str = "result") -> dict:
    """Check presence, types, shapes, ranges and finiteness of a result; raise EngineError naming what is wrong."""
    for key in REQUIRED:
        if key not in arrays:
            raise EngineError(f"{source}: missing array {key!r}")
    names_in = np.asarray(arrays["joint_names"])
    if names_in.dtype.kind not in "US" or names_in.ndim != 1:
        raise EngineError(f"{source}: joint_names must be {J} names, got dtype {names_in.dtype}, shape {names_in.shape}")
    names = [str(n) for n in names_in]
    if names != list(JOINT_NAMES):
        raise EngineError(f"{source}: joint_names {names[:J + 1]} are not the canonical {J} joints")
    x3 = _real(arrays["joints_3d"], "joints_3d", source)
    if x3.ndim != 3 or x3.shape[1:] != (J, 3) or x3.shape[0] == 0:
        raise EngineError(f"{source}: joints_3d has shape {x3.shape}, expected (N, {J}, 3) with N >= 1")
    n = x3.shape[0]
    bad = np.argwhere(~np.isfinite(x3).all(axis=2))
    if bad.size:
        f, j = bad[0]
        raise EngineError(f"{source}: joints_3d is not finite at frame {f}, joint {JOINT_NAMES[j]}")
    x2 = _shaped(arrays["joints_2d"], "joints_2d", (n, J, 2), source)
    _finite(x2, "joints_2d", source, allow_nan=True)
    _indices(arrays["annotated_frames"], "annotated_frames", n, source, label="annotated frame")
    if "confidence" in arrays:
        conf = _shaped(arrays["confidence"], "confidence", (n, J), source)
        if not (np.isfinite(conf) & (conf >= 0) & (conf <= 1)).all():
            f, j = np.argwhere(~(np.isfinite(conf) & (conf >= 0) & (conf <= 1)))[0]
            raise EngineError(f"{source}: confidence must be in 0..1, not at frame {f}, joint {JOINT_NAMES[j]}")
        nan_where_confident = np.isnan(x2).any(axis=2) & (conf > 0)
        if nan_where_confident.any():
            f, j = np.argwhere(nan_where_confident)[0]
            raise EngineError(f"{source}: joints_2d is NaN with confidence > 0 at frame {f}, joint {JOINT_NAMES[j]}")
    _optional(arrays, n, source)
    _validate_world(arrays, n, source)
    return arrays


WORLD_SHAPES = {"joints_world": (J, 3), "camera_R": (3, 3), "camera_t": (3,), "focal_px": (),
                "contact": (2,), "camera_flagged": ()}


def _validate_world(arrays: dict, n: int, source: str) -> None:
    """The optional world-frame arrays: shapes, finite, positive focal lengths."""
    for key, tail in WORLD_SHAPES.items():
        if key not in arrays:
            continue
        a = np.asarray(arrays[key])
        if a.shape != (n,) + tail:
            raise EngineError(f"{source}: {key} has shape {a.shape}, expected {(n,) + tail}")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            f = int(np.argwhere(~np.isfinite(a.reshape(n, -1)).all(axis=1))[0][0])
            raise EngineError(f"{source}: {key} is not finite at frame {f}")
    if "focal_px" in arrays and not (np.asarray(arrays["focal_px"]) > 0).all():
        raise EngineError(f"{source}: focal_px must be positive")


def save(path, **arrays) -> Path:
    """Validate and write ``result.npz`` atomically."""
    arrays.setdefault("joint_names", np.array(JOINT_NAMES))
    validate(arrays, str(path))
    return atomic_savez(path, **arrays)


def load(path) -> dict:
    """Read and validate ``result.npz``; returns a dict of arrays."""
    return validate(load_npz(path, "result"), str(path))
