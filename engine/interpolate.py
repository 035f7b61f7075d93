"""The smooth representative reconstruction of paper section 6.1.

Well-represented frames (a :class:`engine.keyframes.KeyframeSet`'s ``well``) take their
keyframe's 3D pose as control points.  A run of consecutive frames assigned to the same
keyframe is pruned: its frames are ranked by how well the keyframe, reprojected and aligned by
a 2D similarity, fits their own 2D joints (median joint distance, robust to a few bad joints),
and the worst are dropped one by one while no gap between control points exceeds ``T``.
Between control points each link's orientation is interpolated by quaternion slerp
(:class:`scipy.spatial.transform.Slerp`), the root (pelvis) position and the scale linearly;
before the first and after the last control point the pose is held.

Link orientation.  A stick skeleton only defines each link's direction, so the rotation of a
link is fixed up to a twist about itself.  We fix the twist by *transport*: at the first
control point the link's rotation is the minimal rotation taking
:data:`engine.results.REST_DIRECTION` to its direction, and each following control point's
rotation is the previous one composed with the minimal rotation between the two directions.
Slerp between two such rotations is then a rotation about the normal of the two directions at
constant angular speed, so the link sweeps the great circle between them (Shoemake 1985), the
shortest, twist-free path.  Interpolating relative to the parent link instead would need a
frame (twist) for every parent, which 2D joints never observe.

Upper and lower body are interpolated from their own keyframe sets: upper-body links (the
spine pelvis-neck, head, arms: every link whose child is an upper-body joint) from ``upper``,
hips and legs from ``lower``.  Every pose is rebuilt from the pelvis with the skeleton's limb
lengths (:func:`engine.lift.forward_kinematics`), so it has exactly those lengths.

All pixel coordinates here are relative to the projection centre the caller chose (the
reconstruction uses the image centre), and the projection is ``pixel = scale * (x, y)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from . import EngineError
from .geometry import fit_similarity, hemisphere_continuous  # noqa: F401  (fit_similarity: public here too)
from .lift import forward_kinematics, link_directions
from .results import REST_DIRECTION
from .skeleton import L, LINKS, LOWER_BODY, ROOT, UPPER_BODY

PARTS = ("upper", "lower")
PART_LINKS = {
    "upper": np.flatnonzero(np.isin(LINKS[:, 1], UPPER_BODY)),
    "lower": np.flatnonzero(np.isin(LINKS[:, 1], LOWER_BODY)),
}
"""Links each keyframe set drives; the spine (child: neck) is upper body."""
PART_JOINTS = {
    "upper": np.union1d(UPPER_BODY, [ROOT]),  # the spine's parent end is the pelvis
    "lower": np.asarray(LOWER_BODY),
}
"""Joints whose 2D positions rank a part's control points."""


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking unit vectors ``a`` to ``b``.

    Parameters
    ----------
    a, b : ndarray of shape (M, 3)
        Unit vectors.

    Returns
    -------
    Rotation of length M
        About ``a x b`` by the angle between them; for opposite vectors the axis is any
        perpendicular to ``a`` (the half-turn is then not unique).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    cross = np.cross(a, b)
    sin = np.linalg.norm(cross, axis=1)
    cos = np.sum(a * b, axis=1)
    angle = np.arctan2(sin, cos)
    # Opposite vectors: any axis perpendicular to a; pick a x e with e far from a.
    e = np.where(np.abs(a[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))
    perp = np.cross(a, e)
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    axis = np.where((sin > 1e-12)[:, None], cross / np.maximum(sin, 1e-300)[:, None], perp)
    return Rotation.from_rotvec(axis * angle[:, None])


def transport(directions: np.ndarray) -> Rotation:
    """Rotations of a sequence of link directions, the twist carried along by minimal steps.

    Parameters
    ----------
    directions : ndarray of shape (T, 3)
        Unit directions of one link at successive times (or control points).

    Returns
    -------
    Rotation of length T
        ``R[i] @ REST_DIRECTION == directions[i]``; ``R[0]`` is the minimal rotation from
        rest, ``R[i] = minimal(d[i-1] -> d[i]) * R[i-1]``.
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    steps = minimal_rotation(np.vstack([REST_DIRECTION, d[:-1]]), d)
    out = [steps[0]]
    for i in range(1, len(d)):
        out.append(steps[i] * out[-1])
    return Rotation.concatenate(out)


def link_quaternions(joints_3d: np.ndarray) -> np.ndarray:
    """Per-link rotations, continuous in time, for the armature.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)

    Returns
    -------
    quats : ndarray of shape (N, L, 4)
        (w, x, y, z), hemisphere-continuous in time; ``R @ REST_DIRECTION`` is each link's
        direction.  Frame 0 is the minimal rotation from rest; later frames transport the
        twist (see :func:`transport`), so quaternions change as little as the links do.
    """
    d = link_directions(np.asarray(joints_3d, dtype=np.float64))       # (N, L, 3)
    n = d.shape[0]
    prev = np.concatenate([np.broadcast_to(REST_DIRECTION, (1, L, 3)), d[:-1]])
    steps = minimal_rotation(prev.reshape(-1, 3), d.reshape(-1, 3))  # frame-major, (N * L)
    # Prefix products R[t] = step[t] * ... * step[0], by doubling (log2 N vectorised passes
    # instead of N sequential ones).
    rot = steps
    k = 1
    while k < n:
        head = rot[:k * L]
        rot = Rotation.concatenate([head, rot[k * L:] * rot[:(n - k) * L]])
        k *= 2
    # Rounding accumulated over the products: one last minimal correction onto each link.
    rot = minimal_rotation(rot.apply(np.tile(REST_DIRECTION, (n * L, 1))), d.reshape(-1, 3)) * rot
    quats = rot.as_quat(scalar_first=True).reshape(n, L, 4)
    # q and -q are one rotation; keep neighbours in one hemisphere for per-channel F-curves.
    return hemisphere_continuous(quats, positive_first=False)


def _runs(well: np.ndarray, assign: np.ndarray) -> np.ndarray:
    """(N,) run id of each frame of W (consecutive, same keyframe), -1 outside W."""
    n = len(well)
    start = well & np.concatenate([[True], ~well[:-1] | (assign[1:] != assign[:-1])])
    ids = np.cumsum(start) - 1
    return np.where(well, ids, -1) if n else ids


def prune_controls(well: np.ndarray, assign: np.ndarray, fit: np.ndarray, T: int) -> np.ndarray:
    """Control points of section 6.1: W with runs thinned while gaps stay within T.

    Parameters
    ----------
    well : ndarray of shape (N,), bool
    assign : ndarray of shape (N,), int
        Keyframe (any label) of each frame.
    fit : ndarray of shape (N,)
        Robust distance of each frame to its keyframe (smaller = better); NaN = unknown
        (ranked last).
    T : int
        Largest gap allowed between control points (gaps already larger stay).

    Returns
    -------
    control : ndarray of shape (N,), bool
        Subset of ``well``; the best frame of every run is always kept.
    """
    well = np.asarray(well, bool)
    n = len(well)
    runs = _runs(well, np.asarray(assign))
    fit = np.where(np.isfinite(fit), fit, np.inf)
    control = well.copy()
    frames = np.flatnonzero(well)
    if frames.size == 0:
        return control
    # Best frame of each run (ties: earliest) is never a candidate for removal.
    order = np.lexsort((frames, fit[frames], runs[frames]))
    first_of_run = np.concatenate([[True], runs[frames][order][1:] != runs[frames][order][:-1]])
    candidates = frames[order][~first_of_run]
    # Worst fits go first (ties: later frame first, arbitrary but deterministic).
    candidates = candidates[np.lexsort((-candidates, -fit[candidates]))]
    prev = np.full(n, -1)
    nxt = np.full(n, -1)
    prev[frames[1:]] = frames[:-1]
    nxt[frames[:-1]] = frames[1:]
    for f in candidates:
        p, q = prev[f], nxt[f]
        if p < 0 or q < 0 or q - p > T:
            continue  # removing an end, or opening a gap wider than T
        control[f] = False
        nxt[p], prev[q] = q, p
    return control


@dataclass
class SmoothEstimate:
    """The initial estimate X^0 of section 6.1.

    Attributes
    ----------
    joints_3d : ndarray of shape (N, J, 3)
    directions : ndarray of shape (N, L, 3)
    root : ndarray of shape (N, 3)
    scale : ndarray of shape (N,)
        Pixels per length unit.
    control : dict of str -> ndarray of shape (N,), bool
        Control points of each part.
    fit : dict of str -> ndarray of shape (N,)
        Robust distance (pixels) of each frame's 2D joints to its keyframe; NaN where unknown.
    """
    joints_3d: np.ndarray
    directions: np.ndarray
    root: np.ndarray
    scale: np.ndarray
    control: dict
    fit: dict

    @property
    def any_control(self) -> np.ndarray:
        return self.control["upper"] | self.control["lower"]


def _slerp_links(times, rotations: Rotation, n: int) -> Rotation:
    """Slerp one link's control rotations at every frame 0..n-1, ends held."""
    t = np.clip(np.arange(n, dtype=np.float64), times[0], times[-1])
    if len(times) == 1:
        return Rotation.concatenate([rotations] * n) if n > 1 else rotations
    return Slerp(np.asarray(times, float), rotations)(t)


def interpolate(joints_2d, confidence, keyframes: dict, key_frames, key_joints_3d, key_scale,
                lengths, T=None) -> SmoothEstimate:
    """Smooth representative reconstruction from 3D key poses (section 6.1).

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
        Every frame's 2D joints (pixels, relative to the projection centre); NaN allowed where
        ``confidence`` is 0.
    confidence : ndarray of shape (N, J)
    keyframes : dict
        ``{"upper": KeyframeSet, "lower": KeyframeSet}``.
    key_frames : ndarray of shape (K,)
        Video frame of each key pose (annotated frames).
    key_joints_3d : ndarray of shape (K, J, 3)
        Key poses from :func:`engine.lift.lift` of the same centred pixels.
    key_scale : ndarray of shape (K,)
        Their scales (pixels per unit).
    lengths : ndarray of shape (L,)
    T : int, optional
        Largest gap between control points; default each KeyframeSet's own ``T``.

    Returns
    -------
    SmoothEstimate

    Raises
    ------
    EngineError
        A keyframe without a key pose, a KeyframeSet of the wrong length, or a part with no
        control point.
    """
    x2 = np.asarray(joints_2d, dtype=np.float64)
    conf = np.where(np.isfinite(x2).all(-1), np.asarray(confidence, float), 0.0)
    n = x2.shape[0]
    key_frames = np.asarray(key_frames)
    key_2d = key_joints_3d[..., :2] * key_scale[:, None, None]  # the reprojected key poses
    key_dirs = link_directions(key_joints_3d)

    rotations = [None] * L
    ctrl_scale, ctrl_root, ctrl_at = [], [], []
    control, fits = {}, {}
    for part in PARTS:
        ks = keyframes[part]
        if len(ks.assign) != n:
            raise EngineError(f"{part} keyframe set covers {len(ks.assign)} frames, the 2D joints {n}")
        rows = np.searchsorted(key_frames, ks.frames)
        rows = np.minimum(rows, len(key_frames) - 1)
        missing = [int(f) for f, r in zip(ks.frames, rows) if len(key_frames) == 0 or key_frames[r] != f]
        if missing:
            raise EngineError(f"{part} keyframe {missing[0]} has no annotation (no 3D key pose)")
        bad = np.flatnonzero(ks.frames >= n)
        if bad.size:
            raise EngineError(f"{part} keyframe {int(ks.frames[bad[0]])} is outside the video ({n} frames)")
        row_of = rows[np.asarray(ks.assign)]                      # (N,) key pose row per frame
        joints = PART_JOINTS[part]
        a, b, resid, ok = fit_similarity(key_2d[row_of][:, joints], x2[:, joints], conf[:, joints])
        fit = np.where(ok, np.nanmedian(np.where(ok[:, None], resid, 0.0), axis=1), np.nan)
        T_part = int(ks.T if T is None else T)
        ctrl = prune_controls(np.asarray(ks.well, bool), ks.assign, fit, T_part)
        if not ctrl.any():
            raise EngineError(f"{part} body: no well-represented frame to use as a control point")
        control[part], fits[part] = ctrl, fit
        frames = np.flatnonzero(ctrl)
        for k in PART_LINKS[part]:
            rotations[k] = _slerp_links(frames, transport(key_dirs[row_of[frames], k]), n)

        # Place each control point's key pose on its own frame: scale + translation only,
        # since the key pose is already in the camera frame (a rotation would absorb pose).
        a2, b2, _, ok2 = fit_similarity(key_2d[row_of[frames]][:, joints], x2[frames][:, joints],
                                        conf[frames][:, joints], rotation=False)
        a2, b2 = a2.real, np.stack([b2.real, b2.imag], -1)
        s_key = key_scale[row_of[frames]]
        pelvis_px = key_2d[row_of[frames], ROOT] * a2[:, None] + b2
        ctrl_scale.append(s_key * a2)
        ctrl_root.append(pelvis_px / (s_key * a2)[:, None])
        ctrl_at.append(frames)

    # Root and scale: linear through the control points of both parts (averaged where both).
    at = np.concatenate(ctrl_at)
    uniq, inv = np.unique(at, return_inverse=True)
    cnt = np.bincount(inv)
    s_ctrl = np.bincount(inv, np.concatenate(ctrl_scale)) / cnt
    r_ctrl = np.stack([np.bincount(inv, np.concatenate(ctrl_root)[:, i]) / cnt for i in range(2)], -1)
    t = np.arange(n, dtype=np.float64)
    scale = np.interp(t, uniq, s_ctrl)
    root = np.zeros((n, 3))
    root[:, 0] = np.interp(t, uniq, r_ctrl[:, 0])
    root[:, 1] = np.interp(t, uniq, r_ctrl[:, 1])

    directions = np.empty((n, L, 3))
    for k in range(L):
        directions[:, k] = rotations[k].apply(REST_DIRECTION)
    joints_3d = forward_kinematics(root, directions, lengths)
    return SmoothEstimate(joints_3d=joints_3d, directions=directions, root=root, scale=scale,
                          control=control, fit=fits)
