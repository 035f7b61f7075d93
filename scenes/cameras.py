"""Camera paths for the synthetic scenes: a panning broadcast camera and a reference camera.

Plain numpy.  Cameras are given the way ``truth.npz`` stores them: world -> camera
``x_cam = R @ x_world + t`` in the OpenCV frame (x right, y down, z forward) and
intrinsics ``K`` with pixel centres at integer coordinates (pixel (0, 0) covers
[-0.5, 0.5]^2), so ``cx = (W - 1) / 2``.

Placement is chosen from the person's scale, not from a clip: the main camera stands
``BROADCAST_DISTANCE`` metres behind the player (opposite the mean facing direction), at
``BROADCAST_ELEVATION_DEG`` above the horizon, and its focal length makes the person
``MAIN_FRAMING`` of the image height; the reference camera stands ``REFERENCE_AZIMUTH_DEG``
round from it at eye level.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

BROADCAST_DISTANCE = 19.0          # m, camera to player (tennis: 15-25 m behind the baseline)
BROADCAST_ELEVATION_DEG = 20.0     # looking down on the court
MAIN_FRAMING = 0.45                # person height / image height (leaves room for the lag)
MAIN_LAG_S = 0.4                   # time constant of the operator following the player
MAIN_SHAKE_DEG = 0.06              # rms hand-held shake of pan and tilt
MAIN_ZOOM = 0.06                   # relative amplitude of the slow zoom
MAIN_ZOOM_PERIOD_S = 12.0
REFERENCE_AZIMUTH_DEG = 75.0       # 60-90 degrees from the main view
REFERENCE_DISTANCE = 9.0
REFERENCE_HEIGHT = 1.4             # eye level of a side-line camera
REFERENCE_FRAMING = 0.55
REFERENCE_LAG_S = 0.8

# Blender's camera looks down its -Z with +Y up; OpenCV's looks down +Z with +Y down.
_BLENDER_TO_CV = np.diag([1.0, -1.0, -1.0])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World -> camera rotation of a camera at ``eye`` looking at ``target``, no roll.

    Parameters
    ----------
    eye : array_like of shape (3,) or (N, 3)
    target : array_like of shape (3,) or (N, 3)
    up : array_like of shape (3,)
        World up; the image's y axis points along ``-up`` as seen from the camera.

    Returns
    -------
    R : ndarray of shape (3, 3) or (N, 3, 3)
        Rows are the camera's x (right), y (down), z (forward) axes in world coordinates.
    """
    eye, target = np.broadcast_arrays(np.asarray(eye, float), np.asarray(target, float))
    z = target - eye
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(z, np.asarray(up, float))
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-2)


def follow(targets: np.ndarray, fps: float, tau: float) -> np.ndarray:
    """First-order lag of a camera operator following a target (starts on the target).

    Parameters
    ----------
    targets : ndarray of shape (N, D)
    fps : float
        Frames per second of ``targets``; ``tau`` is in seconds, so the lag does not
        depend on the frame rate.
    tau : float
        Time constant (s); 0 follows exactly.

    Returns
    -------
    ndarray of shape (N, D)
    """
    targets = np.asarray(targets, float)
    if tau <= 0 or len(targets) == 0:
        return targets.copy()
    a = 1.0 - np.exp(-1.0 / (fps * tau))
    out = np.empty_like(targets)
    out[0] = targets[0]
    for i in range(1, len(targets)):
        out[i] = out[i - 1] + a * (targets[i] - out[i - 1])
    return out


def shake(times: np.ndarray, rms_rad: float, seed: int) -> np.ndarray:
    """Smooth hand-held shake: pan and tilt angles as sums of seeded sinusoids (0.3-3 Hz).

    Parameters
    ----------
    times : ndarray of shape (N,)
        Seconds; a function of time, so a sub-range of frames shakes the same.
    rms_rad : float
        Root-mean-square angle of each axis.
    seed : int

    Returns
    -------
    ndarray of shape (N, 2)
        (pan, tilt) in radians.
    """
    rng = np.random.default_rng(seed)
    n_waves = 6
    freq = rng.uniform(0.3, 3.0, size=(2, n_waves))
    phase = rng.uniform(0, 2 * np.pi, size=(2, n_waves))
    amp = rng.uniform(0.5, 1.0, size=(2, n_waves)) / freq        # slower waves swing wider
    amp *= rms_rad / np.sqrt(0.5 * (amp ** 2).sum(axis=1, keepdims=True))
    t = np.asarray(times, float)[:, None, None]
    return (amp * np.sin(2 * np.pi * freq * t + phase)).sum(axis=-1)


def intrinsics(f_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pinhole intrinsics, square pixels, principal point at the image centre.

    Parameters
    ----------
    f_px : ndarray of shape (N,)
        Focal length in pixels.
    width, height : int

    Returns
    -------
    K : ndarray of shape (N, 3, 3)
    """
    f_px = np.atleast_1d(np.asarray(f_px, float))
    K = np.zeros((len(f_px), 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = f_px
    K[:, 0, 2] = (width - 1) / 2.0
    K[:, 1, 2] = (height - 1) / 2.0
    K[:, 2, 2] = 1.0
    return K


def project(points: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray):
    """World points to camera frame and pixels.

    Parameters
    ----------
    points : ndarray of shape (N, M, 3)
    K, R : ndarray of shape (N, 3, 3)
    t : ndarray of shape (N, 3)

    Returns
    -------
    cam : ndarray of shape (N, M, 3)
    px : ndarray of shape (N, M, 2)
    """
    cam = np.einsum("nij,nmj->nmi", R, points) + t[:, None, :]
    uvw = np.einsum("nij,nmj->nmi", K, cam)
    return cam, uvw[..., :2] / uvw[..., 2:3]


def to_blender(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV world -> camera pose to Blender's camera object (location, rotation).

    Parameters
    ----------
    R : ndarray of shape (N, 3, 3)
    t : ndarray of shape (N, 3)

    Returns
    -------
    location : ndarray of shape (N, 3)
        Camera centre in the world.
    quat_wxyz : ndarray of shape (N, 4)
        Rotation of the camera object (camera -> world, Blender camera axes).
    """
    location = -np.einsum("nji,nj->ni", R, t)
    cam_to_world = np.transpose(R, (0, 2, 1)) @ _BLENDER_TO_CV
    xyzw = Rotation.from_matrix(cam_to_world).as_quat()
    return location, np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def from_blender(matrix_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blender camera object matrices (4x4, camera -> world) to OpenCV ``R, t``.

    Parameters
    ----------
    matrix_world : ndarray of shape (N, 4, 4)

    Returns
    -------
    R : ndarray of shape (N, 3, 3)
    t : ndarray of shape (N, 3)
    """
    M = np.asarray(matrix_world, float)
    rot = M[:, :3, :3] / np.linalg.norm(M[:, :3, :3], axis=1, keepdims=True)
    R = _BLENDER_TO_CV @ np.transpose(rot, (0, 2, 1))
    t = -np.einsum("nij,nj->ni", R, M[:, :3, 3])
    return R, t


def _yaw_of(forward) -> float:
    return float(np.arctan2(forward[1], forward[0]))


def broadcast_rig(pelvis: np.ndarray, forward: np.ndarray, person_height: float,
                  times: np.ndarray, fps: float, height_px: int, seed: int,
                  static: bool = False):
    """The main camera: behind and above the player, panning after the pelvis.

    Parameters
    ----------
    pelvis : ndarray of shape (N, 3)
        World pelvis track (what the operator follows).
    forward : ndarray of shape (3,)
        The player's mean facing direction (horizontal unit vector).
    person_height : float
        Standing height (m); sets the focal length.
    times : ndarray of shape (N,)
        Time of each frame (s), for the shake and zoom.
    fps : float
    height_px : int
        Image height (px).
    seed : int
    static : bool
        Fixed camera aimed at the mean pelvis, fixed focal length.

    Returns
    -------
    R : ndarray of shape (N, 3, 3)
    t : ndarray of shape (N, 3)
    f_px : ndarray of shape (N,)
    """
    n = len(pelvis)
    centre = pelvis.mean(axis=0)
    elev = np.radians(BROADCAST_ELEVATION_DEG)
    eye = centre + BROADCAST_DISTANCE * (-np.cos(elev) * np.asarray(forward)
                                         + np.sin(elev) * np.array([0.0, 0.0, 1.0]))
    f0 = MAIN_FRAMING * height_px * BROADCAST_DISTANCE / person_height
    if static:
        R = np.repeat(look_at(eye, centre)[None], n, axis=0)
        f_px = np.full(n, f0)
    else:
        aim = follow(pelvis, fps, MAIN_LAG_S)
        R = look_at(np.broadcast_to(eye, aim.shape), aim)
        pan_tilt = shake(times, np.radians(MAIN_SHAKE_DEG), seed)
        # pan about the camera's own y axis, tilt about its x axis (small angles)
        jitter = Rotation.from_euler("yx", pan_tilt).as_matrix()
        R = jitter @ R
        f_px = f0 * (1.0 + MAIN_ZOOM * np.sin(2 * np.pi * times / MAIN_ZOOM_PERIOD_S))
    t = -np.einsum("nij,j->ni", R, eye)
    return R, t, f_px


def reference_rig(pelvis: np.ndarray, forward: np.ndarray, person_height: float,
                  fps: float, height_px: int):
    """The reference camera: ``REFERENCE_AZIMUTH_DEG`` round from the main view, eye level,
    smoothly following the pelvis (no shake, fixed focal length).

    Parameters and returns as :func:`broadcast_rig`.
    """
    n = len(pelvis)
    centre = pelvis.mean(axis=0)
    yaw = _yaw_of(-np.asarray(forward)) + np.radians(REFERENCE_AZIMUTH_DEG)
    eye = centre + REFERENCE_DISTANCE * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    eye[2] = REFERENCE_HEIGHT
    aim = follow(pelvis, fps, REFERENCE_LAG_S)
    R = look_at(np.broadcast_to(eye, aim.shape), aim)
    t = -np.einsum("nij,j->ni", R, eye)
    dist = np.linalg.norm(centre - eye)
    f_px = np.full(n, REFERENCE_FRAMING * height_px * dist / person_height)
    return R, t, f_px
