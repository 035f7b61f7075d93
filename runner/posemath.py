"""Rotation bookkeeping between the engine's result and a Blender armature (no bpy here).

The armature's own (object) space *is* the engine's camera frame: x right, y down, z away
from the camera, units of the limb lengths.  Its object matrix (the "fixed transform")
maps that frame into the Blender world, e.g. :data:`CAM_TO_BLENDER` (z up, camera looking
along +y) or a known camera's pose.  Every bone is one link of :mod:`engine.skeleton`,
rests in a standing pose (:data:`REST_POSE_DIRECTIONS`), and is keyed with the local
rotation that puts it along the result's link direction.

Quaternions are (w, x, y, z) everywhere, as at every engine boundary.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..engine import EngineError
from ..engine.geometry import hemisphere_continuous  # noqa: F401  (the add-on's keys use it from here)
from ..engine.results import REST_DIRECTION
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, L  # noqa: F401

CAM_TO_BLENDER = np.array([[1.0, 0.0, 0.0],
                           [0.0, 0.0, 1.0],
                           [0.0, -1.0, 0.0]])
"""Camera frame (x right, y down, z forward) -> Blender world (z up, viewer looking along +y)."""

CV_TO_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0])
"""OpenCV camera axes -> Blender camera object axes (Blender cameras look down their -z)."""

_UP, _DOWN = np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0])
# A subject facing the camera has their right on the image's left (-x).
_SIDE = {"r_": np.array([-1.0, 0.0, 0.0]), "l_": np.array([1.0, 0.0, 0.0])}


def _rest_direction(link_name: str) -> np.ndarray:
    parent, child = link_name.split("-")
    if parent in ("neck", "pelvis") and child[:2] in _SIDE:      # shoulder and hip girdles
        return _SIDE[child[:2]]
    if child in ("neck", "head"):
        return _UP
    return _DOWN                                                   # arms hang, legs stand


REST_POSE_DIRECTIONS = np.array([_rest_direction(n) for n in LINK_NAMES])
"""(L, 3) unit direction of each bone in the armature's rest (standing) pose, camera frame."""

BONE_ROLL_AXIS = np.array([0.0, 0.0, -1.0])
"""Bone z axis at rest for bones along :data:`engine.results.REST_DIRECTION`: toward the camera."""


def _swing(a: np.ndarray, b: np.ndarray, fallback_axis: np.ndarray) -> Rotation:
    """Shortest rotations taking unit vectors ``a`` (..., 3) to ``b`` (..., 3).

    Opposite vectors have no unique shortest rotation; there the half turn is about
    ``fallback_axis`` (3,) (projected off ``a``), so the result never jumps to NaN.
    """
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    c = np.einsum("ij,ij->i", a, b)
    angle = np.arctan2(s, c)
    opposite = s < 1e-9
    safe = np.where(opposite[:, None], 1.0, s[:, None])
    axis = axis / safe
    if opposite.any():
        alt = fallback_axis - np.einsum("ij,j->i", a, fallback_axis)[:, None] * a
        alt_norm = np.linalg.norm(alt, axis=1, keepdims=True)
        alt = np.where(alt_norm > 1e-9, alt / np.maximum(alt_norm, 1e-12), np.cross(a, [1.0, 0.0, 0.0]))
        axis[opposite] = alt[opposite] / np.linalg.norm(alt[opposite], axis=1, keepdims=True)
    return Rotation.from_rotvec(axis * angle[:, None])


def rest_orientations() -> np.ndarray:
    """(L, 3, 3) rest matrix of each bone in armature space: columns are the bone's x, y, z.

    The y axis points head -> tail (Blender's bone axis) along :data:`REST_POSE_DIRECTIONS`;
    the frame is the one of a bone along ``REST_DIRECTION`` with its z toward the camera,
    swung onto the rest direction (half turns about the camera axis).
    """
    base = np.column_stack([np.cross(REST_DIRECTION, BONE_ROLL_AXIS), REST_DIRECTION, BONE_ROLL_AXIS])
    swing = _swing(np.tile(REST_DIRECTION, (L, 1)), REST_POSE_DIRECTIONS, np.array([0.0, 0.0, 1.0]))
    return swing.as_matrix() @ base


def bone_parent_links() -> np.ndarray:
    """(L,) index of each link's parent link, -1 for links that start at the pelvis."""
    link_of_child = {int(c): i for i, (_, c) in enumerate(LINKS)}
    return np.array([link_of_child.get(int(p), -1) for p, _ in LINKS], dtype=np.intp)


def local_bone_quats(link_quats: np.ndarray) -> np.ndarray:
    """Pose-bone ``rotation_quaternion`` values that give each link its camera-frame rotation.

    With rest matrices ``B`` (:func:`rest_orientations`) and the frame ``F = Q R0`` a bone
    along the link has (``R0`` the frame of a bone along ``REST_DIRECTION``), Blender poses
    a child as ``pose_c = pose_p B_p^T B_c basis_c``, so
    ``basis_c = B_c^T B_p F_p^T F_c``; a bone under the pelvis root uses ``F_p = B_p = I``.

    Parameters
    ----------
    link_quats : ndarray of shape (N, L, 4)
        (w, x, y, z) rotations of :data:`engine.results.REST_DIRECTION` onto each link.

    Returns
    -------
    ndarray of shape (N, L, 4)
        (w, x, y, z) unit, hemisphere-continuous along N (see :func:`hemisphere_continuous`).
    """
    q = np.asarray(link_quats, float)
    if q.ndim != 3 or q.shape[1:] != (L, 4):
        raise EngineError(f"link_quats has shape {q.shape}, expected (N, {L}, 4)")
    n = q.shape[0]
    norms = np.linalg.norm(q, axis=2)
    bad = np.argwhere(~np.isfinite(norms) | (norms < 1e-9))
    if bad.size:
        f, k = bad[0]
        raise EngineError(f"link_quats: not a rotation at frame {f}, link {LINK_NAMES[k]}")
    base = np.column_stack([np.cross(REST_DIRECTION, BONE_ROLL_AXIS), REST_DIRECTION, BONE_ROLL_AXIS])
    Rq = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix().reshape(n, L, 3, 3)
    F = Rq @ base                                            # (N, L, 3, 3) posed bone frames
    B = rest_orientations()                                  # (L, 3, 3)
    parent = bone_parent_links()
    Fp = np.where((parent >= 0)[None, :, None, None], F[:, np.maximum(parent, 0)], np.eye(3))
    Bp = np.where((parent >= 0)[:, None, None], B[np.maximum(parent, 0)], np.eye(3))
    basis = np.swapaxes(B, -1, -2)[None] @ Bp[None] @ np.swapaxes(Fp, -1, -2) @ F
    out = Rotation.from_matrix(basis.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(n, L, 4)
    return hemisphere_continuous(out)


def rest_joints(lengths: np.ndarray) -> np.ndarray:
    """(J, 3) joint positions of the standing rest pose, pelvis at the origin, camera frame."""
    lengths = np.asarray(lengths, float)
    pos = np.zeros((len(JOINT_NAMES), 3))
    for k, (p, c) in enumerate(LINKS):              # parents first, so pos[p] is ready
        pos[c] = pos[p] + lengths[k] * REST_POSE_DIRECTIONS[k]
    return pos


def result_lengths(joints_3d: np.ndarray) -> tuple:
    """Rigid bone lengths for a result and how far its frames stray from them.

    Returns
    -------
    lengths : ndarray of shape (L,)
        Median length of each link over the frames.
    worst : float
        Largest relative deviation of any frame's link from that length.
    """
    d = np.linalg.norm(joints_3d[:, LINKS[:, 1]] - joints_3d[:, LINKS[:, 0]], axis=2)
    lengths = np.median(d, axis=0)
    worst = float(np.max(np.abs(d - lengths) / np.maximum(lengths, 1e-12))) if d.size else 0.0
    return lengths, worst


def blender_camera_from_krt(K: np.ndarray, R: np.ndarray, t: np.ndarray, width: int, height: int,
                            sensor_width: float = 36.0) -> dict:
    """Blender camera settings that reproduce an OpenCV pinhole camera.

    Parameters
    ----------
    K : ndarray of shape (3, 3)
    R, t : ndarray of shape (3, 3), (3,)
        World -> camera, ``x_cam = R @ x_world + t`` (OpenCV axes).
    width, height : int
        Image size in pixels.

    Returns
    -------
    dict
        ``matrix_world (4, 4)`` (Blender camera axes), ``lens`` mm, ``sensor_width`` mm,
        ``sensor_fit`` 'HORIZONTAL', ``shift_x``, ``shift_y`` (fractions of the width, as
        Blender measures both), ``pixel_aspect_y`` (fy / fx folded into the y aspect).
    """
    K, R, t = (np.asarray(a, float) for a in (K, R, t))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    world = np.eye(4)
    world[:3, :3] = R.T @ CV_TO_BLENDER_CAMERA
    world[:3, 3] = -R.T @ t
    return {
        "matrix_world": world,
        "lens": fx * sensor_width / width,
        "sensor_width": sensor_width,
        "sensor_fit": "HORIZONTAL",
        # Blender's optical axis hits the image centre, pixel ((W - 1) / 2, (H - 1) / 2).
        "shift_x": -(cx - (width - 1) / 2.0) / width,
        "shift_y": (cy - (height - 1) / 2.0) / width,
        "pixel_aspect_y": fx / fy,
    }



def intrinsics_from_blender(lens: np.ndarray, sensor_width: float, shift_x: float, shift_y: float,
                            width: int, height: int) -> np.ndarray:
    """OpenCV intrinsics of a Blender camera with a horizontal sensor fit.

    The inverse of :func:`blender_camera_from_krt` (square pixels, the same pixel convention).

    Parameters
    ----------
    lens : ndarray of shape (N,)
        Focal length in mm per frame (a zooming camera keys it).
    sensor_width : float
        mm.
    shift_x, shift_y : float
        Blender's lens shift, fractions of the width.
    width, height : int

    Returns
    -------
    ndarray of shape (N, 3, 3)
    """
    lens = np.atleast_1d(np.asarray(lens, float))
    K = np.zeros((lens.size, 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = lens * width / sensor_width
    K[:, 0, 2] = (width - 1) / 2.0 - shift_x * width
    K[:, 1, 2] = (height - 1) / 2.0 + shift_y * width
    K[:, 2, 2] = 1.0
    return K


def camera_intrinsics(lens, sensor_width: float, sensor_height: float, sensor_fit: str,
                      shift_x: float, shift_y: float, width: int, height: int) -> np.ndarray:
    """OpenCV intrinsics of a Blender camera seeing a ``width`` x ``height`` image, any sensor fit.

    Parameters
    ----------
    lens : ndarray of shape (N,)
        Focal length in mm per frame.
    sensor_width, sensor_height : float
        mm; ``sensor_fit`` says which one spans the image ('AUTO': the larger side spans
        ``sensor_width``, as Blender does).
    shift_x, shift_y : float
        Blender's lens shift, fractions of the larger side.
    width, height : int
        The image's pixel size: the clip's, not the scene's render size.

    Returns
    -------
    ndarray of shape (N, 3, 3)
    """
    if sensor_fit == 'VERTICAL':
        px_per_mm = height / sensor_height
    elif sensor_fit == 'HORIZONTAL' or width >= height:
        px_per_mm = width / sensor_width
    else:  # AUTO, portrait image: the sensor width spans the height
        px_per_mm = height / sensor_width
    lens = np.atleast_1d(np.asarray(lens, float))
    side = max(width, height)
    K = np.zeros((lens.size, 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = lens * px_per_mm
    K[:, 0, 2] = (width - 1) / 2.0 - shift_x * side
    K[:, 1, 2] = (height - 1) / 2.0 + shift_y * side
    K[:, 2, 2] = 1.0
    return K
