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


def validate(arrays: dict, source: str = "result") -> dict:
    """Check shapes and finiteness of a result; raise EngineError naming what is wrong."""
    for key in REQUIRED:
        if key not in arrays:
            raise EngineError(f"{source}: missing array {key!r}")
    names = [str(n) for n in arrays["joint_names"]]
    if names != list(JOINT_NAMES):
        raise EngineError(f"{source}: joint_names {names} are not the canonical {J} joints")
    x3 = np.asarray(arrays["joints_3d"])
    if x3.ndim != 3 or x3.shape[1:] != (J, 3):
        raise EngineError(f"{source}: joints_3d has shape {x3.shape}, expected (N, {J}, 3)")
    n = x3.shape[0]
    bad = np.argwhere(~np.isfinite(x3).all(axis=2))
    if bad.size:
        f, j = bad[0]
        raise EngineError(f"{source}: joints_3d is not finite at frame {f}, joint {JOINT_NAMES[j]}")
    x2 = np.asarray(arrays["joints_2d"])
    if x2.shape != (n, J, 2):
        raise EngineError(f"{source}: joints_2d has shape {x2.shape}, expected ({n}, {J}, 2)")
    if "confidence" in arrays:
        conf = np.asarray(arrays["confidence"])
        if conf.shape != (n, J):
            raise EngineError(f"{source}: confidence has shape {conf.shape}, expected ({n}, {J})")
        nan_where_confident = np.isnan(x2).any(axis=2) & (conf > 0)
        if nan_where_confident.any():
            f, j = np.argwhere(nan_where_confident)[0]
            raise EngineError(f"{source}: joints_2d is NaN with confidence > 0 at frame {f}, joint {JOINT_NAMES[j]}")
    if "link_quats" in arrays:
        q = np.asarray(arrays["link_quats"])
        if q.ndim != 3 or q.shape[0] != n or q.shape[2] != 4:
            raise EngineError(f"{source}: link_quats has shape {q.shape}, expected ({n}, L, 4)")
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
