"""Retargeting a result onto someone else's humanoid armature: the maths, without Blender.

Where the joints sit on the rig and which bones move them is a bone map
(:mod:`engine.bone_map`, re-exported here).  The add-on reads the rig's rest pose (bone
rest matrices in armature space), then per frame poses each driver in turn
(:func:`levels`) with rotations from here:

* :func:`placement`: the similarity ``y = s R x + t`` from the result's camera frame into
  the rig's armature space: ``R`` turns the result's up and left onto the rig's (and takes
  out the tilt of the ground the feet walk on), ``s`` is the rig's leg length over the
  result's, ``t`` puts the feet on the rig's floor and the first pelvis over the rig's.
* :func:`rest_offsets` / :func:`link_rotations`: per link the rotation between the target
  bone's rest direction and the source's rest direction, and per frame the rotation
  ``G = R dR R^T O`` (``dR`` the source link's rotation from its own rest) that points the
  target's rest link along the result's link, twist included.
* :func:`aim`: the rotation about a driver's actual pivot that lands its anchors on the
  wanted points (the pivot of a clavicle or a neck bone is not the canonical joint).

Quaternions are (w, x, y, z) at the boundaries.
"""
from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from .bone_map import (ANCHOR_FRACTION, ANCHORS, DEPTH, LEAVES, PRESETS, BoneMap, complete,  # noqa: F401
                       detect, infer_driver, levels, load_map, resolve, save_map)
from .skeleton import JOINT_INDEX, LINKS, ROOT, L

def anchor_points(matrices: np.ndarray, lengths: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points on bones: head + fraction * length along the bone's y axis.

    Parameters
    ----------
    matrices : ndarray of shape (..., 4, 4)
        Bone matrices in armature space (rest or pose).
    lengths, fractions : ndarray of shape (...)
    """
    m = np.asarray(matrices, float)
    y = m[..., :3, 1] / np.maximum(np.linalg.norm(m[..., :3, 1], axis=-1, keepdims=True), 1e-12)
    return m[..., :3, 3] + (np.asarray(lengths) * np.asarray(fractions))[..., None] * y


def _unit(v):
    v = np.asarray(v, float)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def rig_frame(joints: np.ndarray) -> tuple:
    """(up, left) unit vectors of a standing skeleton (J, 3): ankles -> neck (the nearest axis
    when within 15 degrees of one), right -> left."""
    ank = joints[[JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]].mean(0)
    up = _unit(joints[JOINT_INDEX["neck"]] - ank)
    axis = np.argmax(np.abs(up))
    if abs(up[axis]) > np.cos(np.radians(15.0)):  # rigs stand along an axis of their own space
        up = np.sign(up[axis]) * np.eye(3)[axis]
    left = (joints[JOINT_INDEX["l_hip"]] - joints[JOINT_INDEX["r_hip"]]
            + joints[JOINT_INDEX["l_shoulder"]] - joints[JOINT_INDEX["r_shoulder"]])
    return up, _unit(left - np.dot(left, up) * up)


def leg_length(joints: np.ndarray) -> float:
    """Mean over sides (and over frames, as a median) of hip-knee plus knee-ankle, (..., J, 3)."""
    x = np.asarray(joints, float)
    legs = []
    for s in ("l_", "r_"):
        h, k, a = (x[..., JOINT_INDEX[s + n], :] for n in ("hip", "knee", "ankle"))
        legs.append(np.linalg.norm(k - h, axis=-1) + np.linalg.norm(a - k, axis=-1))
    return float(np.median(np.mean(legs, axis=0)))


@dataclass(frozen=True)
class Placement:
    """``y = scale * rotation @ x + offset``: result camera frame -> rig armature space."""
    rotation: np.ndarray
    scale: float
    offset: np.ndarray
    ground_tilt_deg: float

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(x, float) @ self.rotation.T + self.offset


TRAVEL_FOR_TILT = 0.25
"""Footprints must spread this share of the height (RMS) before they set the ground's tilt."""
SOURCE_UP = np.array([0.0, -1.0, 0.0])
SOURCE_LEFT = np.array([1.0, 0.0, 0.0])
"""A result's up (image up, y down) and the subject's left when facing the camera."""


def placement(joints_3d: np.ndarray, rest: np.ndarray, floor: float, max_tilt_deg: float = 30.0) -> Placement:
    """Similarity from a result into a rig's space, feet on the rig's floor.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)
        The result, camera frame.
    rest : ndarray of shape (J, 3)
        The rig's joints in its rest pose, armature space.
    floor : float
        Height of the rig's floor along its up axis (the lowest point of its rest pose).
    max_tilt_deg : float
        Largest ground tilt to take out (the camera's pitch); more is left as it is.

    Returns
    -------
    Placement
        Scale from the leg lengths; the feet: per frame the lower ankle, a robust plane
        through them over the clip (jumps leave it) turned level and put at the rig's rest
        ankle height; the first frame's pelvis over the rig's rest pelvis.
    """
    x = np.asarray(joints_3d, float)
    rest = np.asarray(rest, float)
    up, left = rig_frame(rest)
    # The result's up: the camera's pitch tilts it off the image's, so take the body's own
    # (ankles -> neck, averaged over the clip; people in sport footage are mostly upright),
    # unless the clip has no frames standing near the image's up at all.
    body = x[:, JOINT_INDEX["neck"]] - x[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]].mean(1)
    body_up = _unit(np.mean(_unit(body), axis=0))
    src_up = body_up if body_up @ SOURCE_UP > np.cos(np.radians(max_tilt_deg)) else SOURCE_UP
    C, _ = Rotation.align_vectors(np.stack([up, left]), np.stack([src_up, SOURCE_LEFT]), weights=[10.0, 1.0])
    scale = leg_length(rest) / max(leg_length(x), 1e-12)
    y = scale * x @ C.as_matrix().T
    ankles = [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]
    e1 = left
    e2 = np.cross(up, left)
    height = float(rest[JOINT_INDEX["head"]] @ up - floor)

    def lower_ankle(y):
        h = y[:, ankles] @ up
        low = y[np.arange(len(y)), np.array(ankles)[np.argmin(h, axis=1)]]
        return low @ up, np.column_stack([low @ e1, low @ e2])
    h, p = lower_ankle(y)
    p = p - p.mean(0)
    # A clip that travels is levelled by its footprints (a plane through the lower ankles,
    # robust to jumps); one that stays near one spot (footprints spread less than a quarter
    # of the height) cannot tell a slope from its steps and keeps the body's mean up.
    if np.sqrt(np.mean(np.sum(p ** 2, axis=1))) < TRAVEL_FOR_TILT * height:
        fit = types.SimpleNamespace(x=np.zeros(3))
    else:
        ridge = np.sqrt(len(h)) * 0.03 * height     # a little damping of the slopes

        def residual(v):
            return np.concatenate([h - v[0] - p @ v[1:], ridge * v[1:]])
        A = np.vstack([np.column_stack([np.ones(len(h)), p]), np.diag([0.0, ridge, ridge])])
        start = np.linalg.lstsq(A, np.concatenate([h, [0.0, 0.0, 0.0]]), rcond=None)[0]
        fit = least_squares(residual, start, loss="soft_l1", f_scale=0.01 * height, x_scale=[height, 1.0, 1.0])
    normal = _unit(up - fit.x[1] * e1 - fit.x[2] * e2)
    tilt = float(np.degrees(np.arccos(np.clip(normal @ up, -1, 1))))
    T = Rotation.identity() if tilt > max_tilt_deg else Rotation.align_vectors(up[None], normal[None])[0]
    R = (T * C).as_matrix()
    y = scale * x @ R.T
    h, _ = lower_ankle(y)
    base = least_squares(lambda v: h - v[0], [np.median(h)], loss="soft_l1", f_scale=0.01 * height).x[0]
    ankle_height = float(np.min(rest[ankles] @ up) - floor)
    offset = (floor + ankle_height - base) * up
    pel = y[0, ROOT] + offset
    offset = offset + (rest[ROOT] - pel) - np.dot(rest[ROOT] - pel, up) * up
    return Placement(R, float(scale), offset, tilt)


def rest_offsets(rest: np.ndarray, source_rest_dirs: np.ndarray, rotation: np.ndarray) -> Rotation:
    """Per link the rotation taking the rig's rest link direction onto the source's.

    Parameters
    ----------
    rest : ndarray of shape (J, 3)
        The rig's rest joints (armature space).
    source_rest_dirs : ndarray of shape (L, 3)
        The source skeleton's rest link directions (camera frame).
    rotation : ndarray of shape (3, 3)
        :attr:`Placement.rotation`.

    Returns
    -------
    Rotation of length L
        Shortest rotations ``O_k`` with ``O_k v_k ∥ R d_k`` (armature space).
    """
    v = _unit(rest[LINKS[:, 1]] - rest[LINKS[:, 0]])
    d = _unit(np.asarray(source_rest_dirs, float) @ np.asarray(rotation).T)
    return shortest_rotation(v, d)


def shortest_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Shortest rotations taking unit vectors a (n, 3) onto b (n, 3); half turns about any normal."""
    a, b = _unit(np.atleast_2d(a)), _unit(np.atleast_2d(b))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    c = np.einsum("ij,ij->i", a, b)
    flip = s < 1e-9
    if flip.any():
        alt = np.cross(a, [1.0, 0.0, 0.0])
        alt = np.where(np.linalg.norm(alt, axis=1, keepdims=True) < 1e-6, np.cross(a, [0.0, 1.0, 0.0]), alt)
        axis = np.where(flip[:, None], _unit(alt), axis / np.maximum(s, 1e-12)[:, None])
    else:
        axis = axis / s[:, None]
    return Rotation.from_rotvec(axis * np.arctan2(s, c)[:, None])


def link_rotations(link_quats: np.ndarray, source_rest_quats: np.ndarray, rotation: np.ndarray,
                   offsets: Rotation) -> np.ndarray:
    """Per frame and link the armature-space rotation of the rig's link from its rest.

    ``G = R dR R^T O``, with ``dR = Q Q_rest^-1`` the source link's rotation from its rest
    pose: the rig's rest link ends along the result's link, twisting as the source does.

    Parameters
    ----------
    link_quats : ndarray of shape (N, L, 4)
        (w, x, y, z) of the result (``results.REST_DIRECTION`` onto each link).
    source_rest_quats : ndarray of shape (L, 4)
        (w, x, y, z) of the source skeleton's rest pose in the same convention.
    rotation : ndarray of shape (3, 3)
    offsets : Rotation of length L
        From :func:`rest_offsets`.

    Returns
    -------
    ndarray of shape (N, L, 3, 3)
    """
    q = np.asarray(link_quats, float)
    n = q.shape[0]
    Q = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    Q0 = Rotation.from_quat(np.tile(np.asarray(source_rest_quats, float), (n, 1)), scalar_first=True)
    R = Rotation.from_matrix(rotation)
    O = Rotation.concatenate([offsets] * n) if n else offsets
    G = R * Q * Q0.inv() * R.inv() * O
    return G.as_matrix().reshape(n, L, 3, 3)


def aim(pivot: np.ndarray, points: np.ndarray, wanted: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
    """Rotation about ``pivot`` taking ``points`` (k, 3) as near ``wanted`` (k, 3) as it can.

    One point: the shortest rotation after ``guess`` (3, 3) (which carries the twist);
    more: the least-squares rotation (Kabsch, weighted by distance from the pivot).

    Returns
    -------
    ndarray of shape (3, 3)
        The rotation to apply after ``guess`` (identity guess when None).
    """
    G = np.eye(3) if guess is None else np.asarray(guess, float)
    a = (np.asarray(points, float) - pivot) @ G.T
    b = np.asarray(wanted, float) - pivot
    if len(a) == 1:
        return shortest_rotation(a, b)[0].as_matrix() @ G
    w = np.linalg.norm(a, axis=1)
    R, _ = Rotation.align_vectors(b, a, weights=w)
    return R.as_matrix() @ G
