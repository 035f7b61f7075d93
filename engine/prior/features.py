"""Rotation-free pose features: every link's direction in a frame fixed to the body.

The body frame is built from the pose itself, so neither the person's facing nor the
camera's pitch or roll enters the prior: ``x`` along the hips (left hip to right hip), ``y``
the spine orthogonalised against ``x``, ``z = x cross y``.  The features are the spine's
``x`` component (its ``y`` follows, its ``z`` is 0 by construction) and the three body-frame
components of every other link: :data:`D` values.

Every function here is written with ``*``, ``+`` and ``sqrt`` only (it also accepts complex
input); the prior's Jacobian (:func:`engine.prior.model.residual_jacobian`) is taken by
central differences.
"""
from __future__ import annotations

import numpy as np

from ..skeleton import JOINT_INDEX, LINK_INDEX, LINK_NAMES, LINKS, L

SPINE = LINK_INDEX["pelvis-neck"]
R_HIP, L_HIP = LINK_INDEX["pelvis-r_hip"], LINK_INDEX["pelvis-l_hip"]
OTHER = np.array([k for k in range(L) if k != SPINE])
D = 1 + 3 * len(OTHER)
"""Number of features."""
MIRROR_JOINTS = np.array([JOINT_INDEX[n.replace("r_", "#").replace("l_", "r_").replace("#", "l_")]
                          for n in JOINT_INDEX])
"""Joint index of each joint's mirror image (left <-> right)."""


def _unit(v):
    return v / np.sqrt((v * v).sum(axis=-1, keepdims=True) + 1e-300)


def body_frame(directions):
    """Rows ``x, y, z`` of the body frame.

    Parameters
    ----------
    directions : ndarray of shape (..., L, 3)
        Unit link directions in any frame (camera, world).

    Returns
    -------
    ndarray of shape (..., 3, 3)
        Orthonormal rows, right-handed.
    """
    x = _unit(directions[..., R_HIP, :] - directions[..., L_HIP, :])
    s = directions[..., SPINE, :]
    y = _unit(s - (s * x).sum(-1, keepdims=True) * x)
    z = np.stack([x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1],
                  x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2],
                  x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]], axis=-1)
    return np.stack([x, y, z], axis=-2)


def features(directions):
    """Pose features (module docstring) of link directions.

    Parameters
    ----------
    directions : ndarray of shape (..., L, 3)

    Returns
    -------
    ndarray of shape (..., D)

    Examples
    --------
    >>> d = np.zeros((14, 3)); d[:, 1] = -1.0    # every link along camera y (down) but
    >>> d[SPINE] = (0, -1, 0); d[R_HIP] = (1, 0, 0); d[L_HIP] = (-1, 0, 0)   # spine, hips
    >>> features(d)[:4].round(3).tolist()      # spine's x, then the head link: along y
    [0.0, 0.0, 1.0, 0.0]
    """
    frame = body_frame(directions)
    local = directions @ np.swapaxes(frame, -1, -2)                    # (..., L, 3)
    rest = local[..., OTHER, :].reshape(local.shape[:-2] + (3 * len(OTHER),))
    return np.concatenate([local[..., SPINE, :1], rest], axis=-1)


def directions_of(joints):
    """Unit link directions of joint positions, (..., J, 3) -> (..., L, 3)."""
    vec = joints[..., LINKS[:, 1], :] - joints[..., LINKS[:, 0], :]
    return vec / np.maximum(np.linalg.norm(vec, axis=-1, keepdims=True), 1e-12)


def mirrored(joints):
    """The mirror image of poses: x negated and left/right swapped, (..., J, 3)."""
    out = joints[..., MIRROR_JOINTS, :].copy()
    out[..., 0] *= -1.0
    return out


def flip_depth(directions, link):
    """Directions with ``link``'s camera ``z`` negated: the same image, the other depth flag.

    Parameters
    ----------
    directions : ndarray of shape (..., L, 3)
    link : int or ndarray of bool of shape (L,)
    """
    out = np.array(directions, copy=True)
    out[..., link, 2] *= -1.0
    return out


__all__ = ["D", "LINK_NAMES", "body_frame", "features", "directions_of", "mirrored", "flip_depth"]
