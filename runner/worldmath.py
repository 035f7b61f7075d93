"""A world-frame result as the armature, the ground and the camera see it in Blender (no bpy).

The engine's world arrays (:mod:`engine.results`: ``joints_world`` metres, z up, ground z = 0;
``camera_R``, ``camera_t`` world -> camera with OpenCV axes; ``focal_px``) are already in
Blender's convention for the world (z up, right-handed), so the Blender world *is* the
result's world.  The armature keeps its object space in the engine's camera-like axes (x
right, y down, z forward: :mod:`.posemath`), with the fixed transform
:data:`posemath.CAM_TO_BLENDER` into the world, so the keying code is the same for both
placements; only the joints and link rotations handed to it change.

Quaternions are (w, x, y, z).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..engine import EngineError
from ..engine.camera_motion import intrinsics
from ..engine.interpolate import minimal_rotation
from ..engine.results import REST_DIRECTION
from ..engine.skeleton import LINKS, L
from .posemath import CAM_TO_BLENDER, hemisphere_continuous

WORLD_KEYS = ("joints_world", "camera_R", "camera_t", "focal_px")
"""The arrays world placement needs (``contact`` is optional)."""


def has_world(result: dict) -> bool:
    """True when ``result`` holds the world-frame arrays (older results do not)."""
    return all(k in result for k in WORLD_KEYS)


def armature_matrix() -> np.ndarray:
    """(4, 4) the world-placed armature's fixed object matrix (armature space -> world)."""
    m = np.eye(4)
    m[:3, :3] = CAM_TO_BLENDER
    return m


def world_to_armature(points: np.ndarray) -> np.ndarray:
    """(..., 3) world points in the world-placed armature's object space (``C^T x``)."""
    return np.asarray(points, float) @ CAM_TO_BLENDER


def armature_result(result: dict) -> dict:
    """The result re-expressed so keying it with :func:`armature_matrix` puts it in the world.

    ``joints_3d`` becomes ``joints_world`` in armature space.  ``link_quats`` (camera frame of
    each frame) are turned into the world by ``camera_R^T`` (the engine places each frame's
    rigid pose that way), keeping the engine's twist; a last minimal rotation puts every link
    exactly along its ``joints_world`` direction, whatever a later stage did to the world pose.

    Parameters
    ----------
    result : dict
        Arrays of ``result.npz`` with the world-frame arrays (:func:`has_world`).

    Returns
    -------
    dict
        A shallow copy with ``joints_3d (N, J, 3)`` and ``link_quats (N, L, 4)`` in armature
        space, and no ``scale``/``principal_point`` (the pose is metric and placed already).

    Examples
    --------
    >>> import numpy as np
    >>> from keypose.engine.skeleton import J
    >>> x = np.random.default_rng(0).normal(size=(2, J, 3))
    >>> r = {"joints_3d": x, "joints_world": x, "camera_R": np.tile(np.eye(3), (2, 1, 1)),
    ...      "camera_t": np.zeros((2, 3)), "focal_px": np.ones(2)}
    >>> bool(np.allclose(armature_result(r)["joints_3d"] @ armature_matrix()[:3, :3].T, x))
    True
    """
    if not has_world(result):
        missing = [k for k in WORLD_KEYS if k not in result]
        raise EngineError(f"result: no world-frame arrays ({', '.join(missing)} missing)")
    xw = np.asarray(result["joints_world"], float)
    n = len(xw)
    xa = world_to_armature(xw)
    d = xa[:, LINKS[:, 1]] - xa[:, LINKS[:, 0]]
    norm = np.linalg.norm(d, axis=2, keepdims=True)
    if not (np.isfinite(xa).all() and (norm > 1e-9).all()):
        raise EngineError("result: joints_world has non-finite joints or zero-length links")
    d = (d / norm).reshape(-1, 3)
    if "link_quats" in result:
        R = np.asarray(result["camera_R"], float)
        q = np.asarray(result["link_quats"], float).reshape(-1, 4)
        # armature <- world <- camera i: C^T R_i^T, one per frame, repeated per link
        to_arm = np.repeat(CAM_TO_BLENDER.T[None] @ np.swapaxes(R, 1, 2), L, axis=0)
        rot = Rotation.from_matrix(to_arm) * Rotation.from_quat(q, scalar_first=True)
        rot = minimal_rotation(rot.apply(np.tile(REST_DIRECTION, (n * L, 1))), d) * rot
        quats = hemisphere_continuous(rot.as_quat(scalar_first=True).reshape(n, L, 4), positive_first=False)
    else:
        from ..engine.interpolate import link_quaternions
        quats = link_quaternions(xa)
    out = {k: v for k, v in result.items() if k not in ("scale", "principal_point", "root")}
    out["joints_3d"], out["link_quats"] = xa, quats
    return out


def camera_intrinsics(focal_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 3, 3) the world camera's intrinsics: ``focal_px`` over the clip's pixel size.

    The engine's camera model has square pixels and its principal point at the image centre
    ``((W - 1) / 2, (H - 1) / 2)`` (:mod:`engine.camera_motion`), where Blender's optical axis
    meets the image with no lens shift.
    """
    f = np.asarray(focal_px, float).reshape(-1)
    if not (np.isfinite(f).all() and (f > 0).all()):
        raise EngineError("result: focal_px must be positive and finite")
    return intrinsics(f, ((width - 1) / 2.0, (height - 1) / 2.0))


def project(joints_world: np.ndarray, camera_R: np.ndarray, camera_t: np.ndarray, focal_px: np.ndarray,
            width: int, height: int) -> np.ndarray:
    """(N, J, 2) pixels of world points through the result's camera (pinhole, OpenCV axes)."""
    K = camera_intrinsics(focal_px, width, height)
    xc = np.einsum("nij,nmj->nmi", np.asarray(camera_R, float), np.asarray(joints_world, float))
    xc = xc + np.asarray(camera_t, float)[:, None]
    uv = np.einsum("nij,nmj->nmi", K, xc)
    return uv[..., :2] / uv[..., 2:3]


def ground_grid(joints_world: np.ndarray, margin: float = 2.0, cell: float = 1.0, max_cells: int = 200):
    """A square-celled grid on z = 0 under the person's whole path.

    Parameters
    ----------
    joints_world : ndarray of shape (N, J, 3)
    margin : float
        Metres beyond the path on each side.
    cell : float
        Cell size (m): 1 m squares make a foot's slide readable.
    max_cells : int
        Cells per side at most (the cell grows on a very long path).

    Returns
    -------
    verts : ndarray of shape (V, 3)
    faces : list of 4-tuples
    """
    xy = np.asarray(joints_world, float)[..., :2].reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    lo, hi = (xy.min(axis=0), xy.max(axis=0)) if len(xy) else (np.zeros(2), np.zeros(2))
    lo, hi = np.floor(lo - margin), np.ceil(hi + margin)
    cells = np.maximum(np.ceil((hi - lo) / cell), 1).astype(int)
    step = cell * max(1.0, float(cells.max()) / max_cells)
    nx, ny = (np.maximum(np.ceil((hi - lo) / step), 1).astype(int))
    gx, gy = np.meshgrid(lo[0] + step * np.arange(nx + 1), lo[1] + step * np.arange(ny + 1), indexing="ij")
    verts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    idx = np.arange(gx.size).reshape(nx + 1, ny + 1)
    faces = [(int(idx[i, j]), int(idx[i + 1, j]), int(idx[i + 1, j + 1]), int(idx[i, j + 1]))
             for i in range(nx) for j in range(ny)]
    return verts, faces


def contact_values(result: dict) -> np.ndarray:
    """(N, 2) int 0/1 per foot (left, right), zeros when the result has no ``contact``."""
    n = len(np.asarray(result["joints_world"]))
    if "contact" not in result:
        return np.zeros((n, 2), dtype=int)
    c = np.asarray(result["contact"])
    if c.shape != (n, 2):
        raise EngineError(f"result: contact has shape {c.shape}, expected ({n}, 2)")
    return c.astype(bool).astype(int)
