"""Axis conventions of exported files and the round-trip comparison (numpy only, no bpy).

BVH and FBX files name the axes a character stands along: Y up and facing -Z by default
(what Blender's own BVH and FBX importers assume).  :func:`axis_matrix` is the rotation
from such a file's coordinates into Blender's world (z up), the same matrix as
``bpy_extras.io_utils.axis_conversion(from_forward, from_up)``.

:func:`joints_from_bones` reads the 15 joints back off any re-imported armature whose
bones are named after the links, and :func:`position_errors` compares them with the result.
"""
from __future__ import annotations

import numpy as np

from ..engine import EngineError
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, ROOT

AXES = ("X", "Y", "Z", "-X", "-Y", "-Z")
_UNIT = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _axis(name: str) -> np.ndarray:
    if name not in AXES:
        raise EngineError(f"axis {name!r}: choose one of {', '.join(AXES)}")
    v = np.array(_UNIT[name.lstrip("-")])
    return -v if name.startswith("-") else v


def axis_matrix(forward: str = "-Z", up: str = "Y") -> np.ndarray:
    """(3, 3) rotation taking a file's coordinates (``forward``, ``up``) to Blender's (Y, Z).

    Parameters
    ----------
    forward, up : {'X', 'Y', 'Z', '-X', '-Y', '-Z'}
        The file's axes that Blender's forward (+Y) and up (+Z) become; they must differ
        by more than a sign.

    Returns
    -------
    ndarray of shape (3, 3)
        ``M`` with ``x_blender = M @ x_file``; ``M.T`` goes the other way.

    Examples
    --------
    >>> axis_matrix("-Z", "Y") @ np.array([0.0, 1.0, 0.0])   # the file's up is Blender's z
    array([0., 0., 1.])
    """
    f, u = _axis(forward), _axis(up)
    if abs(float(f @ u)) > 0.5:
        raise EngineError(f"forward {forward} and up {up} must be different axes")
    file_frame = np.column_stack([np.cross(f, u), f, u])   # Blender's X, Y, Z in file coordinates
    return file_frame.T


def joints_from_bones(heads: dict, tails: dict, bone_of_link=None) -> np.ndarray:
    """(N, J, 3) joint positions of an armature whose bones are named after the links.

    Parameters
    ----------
    heads, tails : dict of name -> ndarray of shape (N, 3)
        World positions of each bone's head and tail over N frames (any extra bones, e.g.
        FBX leaf bones ``<link>_end``, are used for the joints they start at).
    bone_of_link : callable, optional
        Link name -> bone name in ``heads`` (importers may rename); identity by default.

    Returns
    -------
    ndarray of shape (N, J, 3)
        A joint is the head of a bone that starts at it (the link leaving it, or a leaf
        bone), else the tail of the link that ends at it (a BVH End Site); the root is the
        head of the bone ``pelvis``.
    """
    name = bone_of_link or (lambda n: n)
    n = len(next(iter(heads.values())))
    out = np.full((n, len(JOINT_NAMES), 3), np.nan)
    out[:, ROOT] = heads["pelvis"]
    for k, (p, c) in enumerate(LINKS):
        starts = [name(LINK_NAMES[m]) for m in range(len(LINKS)) if LINKS[m, 0] == c]
        starts = [s for s in starts if s in heads] + [s for s in (name(LINK_NAMES[k]) + "_end",) if s in heads]
        bone = name(LINK_NAMES[k])
        if starts:
            out[:, c] = heads[starts[0]]
        elif bone in tails:
            out[:, c] = tails[bone]
    missing = [JOINT_NAMES[j] for j in range(len(JOINT_NAMES)) if np.isnan(out[:, j]).any()]
    if missing:
        raise EngineError(f"re-imported armature: no bone gives the joints {', '.join(missing)}")
    return out


def position_errors(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """(N, J) distance of each joint from where it should be, per frame (same units)."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    if got.shape != want.shape:
        raise EngineError(f"re-imported motion has shape {got.shape}, the result {want.shape}")
    return np.linalg.norm(got - want, axis=-1)
