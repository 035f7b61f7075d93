"""Where Blender's check-view and turntable cameras go (issue 14 item 4; no bpy here).

The side and top cameras are the engine's own views (:mod:`engine.check_views`:
``facing_axes``, ``view_camera``), computed on the armature's joints in the Blender world
turned into the engine's camera-like axes (x right, y down = world -z, z forward = world +y;
:data:`posemath.CAM_TO_BLENDER`), then turned back.  The turntable orbits the person's
smoothed pelvis, starting in front of them.  Matrices are Blender camera ``matrix_world``:
columns x right, y up, z toward the viewer (a camera looks down its -z).
"""
from __future__ import annotations

import numpy as np

from ..engine import EngineError
from ..engine.check_views import VIEWS, facing_axes, view_camera
from ..engine.skeleton import ROOT
from .posemath import CAM_TO_BLENDER

MOST_SAMPLES = 300
"""Frames the check cameras are placed from, at most (evenly spread over the range)."""


def sample_rows(n: int, most: int = MOST_SAMPLES) -> np.ndarray:
    """(m,) rows ``0 .. n - 1`` to read the armature at: all of them, or ``most`` evenly spread."""
    if n <= 0:
        raise EngineError("no frames to place the check cameras from")
    return np.unique(np.round(np.linspace(0, n - 1, min(n, most))).astype(int))


def to_engine_axes(world: np.ndarray) -> np.ndarray:
    """(..., 3) Blender-world points or vectors in the engine's camera-like axes."""
    return np.asarray(world, float) @ CAM_TO_BLENDER


def to_blender(engine: np.ndarray) -> np.ndarray:
    """(..., 3) engine-axes points or vectors in the Blender world (inverse of :func:`to_engine_axes`)."""
    return np.asarray(engine, float) @ CAM_TO_BLENDER.T


def check_cameras(joints_world: np.ndarray) -> dict:
    """The side and top orthographic cameras of the engine's check pictures.

    Parameters
    ----------
    joints_world : ndarray of shape (N, J, 3)
        The armature's joints in the Blender world (z up) over the sampled frames.

    Returns
    -------
    dict
        Per view (``side``, ``top``): ``matrix (4, 4)`` camera ``matrix_world``,
        ``ortho_scale`` (the width it sees, m), ``clip_end``.
    """
    X = to_engine_axes(joints_world)
    axes = facing_axes(X)
    out = {}
    for view in VIEWS:
        cam = view_camera(X, axes, view)
        basis = to_blender(cam["basis"])                       # rows: right, up, toward the viewer
        distance = cam["depth"] + cam["width"] + 1.0           # in front of everything it sees
        m = np.eye(4)
        m[:3, :3] = basis.T
        m[:3, 3] = to_blender(cam["target"]) + distance * basis[2]
        out[view] = {"matrix": m, "ortho_scale": float(cam["width"]), "clip_end": float(2 * distance + cam["depth"])}
    return out


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Moving average along axis 0 with edge padding (a turntable that does not shake)."""
    if window <= 1 or len(x) < 2:
        return x
    pad = window // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], pad, 0)])
    kernel = np.ones(window) / window
    return np.stack([np.convolve(xp[:, i], kernel, mode="valid")[:len(x)] for i in range(x.shape[1])], 1)


def orbit(joints_world: np.ndarray, fps: float, turns: float = 1.0, elevation_deg: float = 15.0,
          margin: float = 1.3) -> dict:
    """An orthographic camera circling the person over the frames.

    Parameters
    ----------
    joints_world : ndarray of shape (N, J, 3)
        The armature's joints in the Blender world (z up), one row per rendered frame.
    fps : float
        The pelvis is followed smoothed over half a second.
    turns : float
        Full turns over the frames.
    elevation_deg : float
        Height of the orbit above the horizontal.
    margin : float
        The view's width over the person's largest extent.

    Returns
    -------
    dict
        ``matrix (N, 4, 4)`` camera ``matrix_world`` per frame, ``ortho_scale``, ``clip_end``.

    Examples
    --------
    >>> import numpy as np
    >>> from keypose.engine.skeleton import J
    >>> x = np.random.default_rng(1).normal(size=(8, J, 3))
    >>> m = orbit(x, fps=30)["matrix"]
    >>> bool(np.allclose(m[:, :3, :3] @ np.swapaxes(m[:, :3, :3], 1, 2), np.eye(3)))
    True
    """
    X = np.asarray(joints_world, float)
    n = len(X)
    if n == 0 or not np.isfinite(X).all():
        raise EngineError("turntable: the armature's joints are missing or not finite over the frames")
    centre = _smooth(X[:, ROOT], max(1, int(round(0.5 * fps)) | 1))
    centre[:, 2] = 0.5 * (X[..., 2].min() + X[..., 2].max())
    extent = float(np.max(np.ptp(X - X[:, ROOT:ROOT + 1], axis=1))) if n else 1.0
    width = max(margin * extent, 0.5)
    forward = to_blender(facing_axes(to_engine_axes(X))[2])
    start = np.arctan2(forward[1], forward[0])
    azimuth = start + 2 * np.pi * turns * np.arange(n) / max(n, 1)
    el = np.radians(elevation_deg)
    back = np.column_stack([np.cos(el) * np.cos(azimuth), np.cos(el) * np.sin(azimuth), np.full(n, np.sin(el))])
    right = np.cross(np.array([0.0, 0.0, 1.0]), back)
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    up = np.cross(back, right)
    distance = 2.0 * width + 1.0
    m = np.tile(np.eye(4), (n, 1, 1))
    m[:, :3, 0], m[:, :3, 1], m[:, :3, 2] = right, up, back
    m[:, :3, 3] = centre + distance * back
    return {"matrix": m, "ortho_scale": width, "clip_end": 2 * distance + width}
