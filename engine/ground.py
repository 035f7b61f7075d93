"""The person in the world: ground plane, foot contact and world-frame arrays (issue 13).

Input: a reconstruction (:mod:`engine.reconstruct`, orthographic in each frame's camera, pelvis
at depth 0, ``pixel = scale * (x, y) + principal_point``) and the camera's rotation and zoom
(:mod:`engine.camera_motion`, camera 0's frame, centre at the origin).

Placement.  Metres per reconstruction unit ``k`` come from the person's standing height
(:data:`DEFAULT_HEIGHT_M`, user-settable).  Under weak perspective the pelvis is at depth
``Z_i = k f_i / scale_i`` on the ray through its pixel, and every joint at its orthographic
offset from it; turned by ``R_i^T`` into camera 0's frame, frame i's joints are
``W_i = Z_i a_i + b_i`` (:func:`place`), linear in the one unknown ``Z_i``.

World solve (:func:`solve_depths`).  Per-frame depths and the ground's offset by linear least
squares: the depth of each frame's scale (3% per frame), smooth depth (second differences),
a foot in contact stays put in the world from frame to frame and lies on the plane, and no foot
goes below it (active rows added while any does); :mod:`engine.contact` holds these residuals.
Contact (:func:`engine.contact.detect_contact`) is a foot nearly still and low; the plane's
normal starts as the trunk's mean up direction and is refitted to the contact feet where they
spread over the ground.  Two rounds: detect, solve, refit, detect, solve.

Output (:func:`world_arrays`): ``joints_world (N, J, 3)`` metres, z up, the ground z = 0, origin
under the first frame's pelvis, x along camera 0's right; ``camera_R (N, 3, 3)``,
``camera_t (N, 3)`` (``x_cam = R x_world + t``), ``focal_px (N,)``, ``contact (N, 2)``.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from . import EngineError
from .contact import (ANKLE_HEIGHT, FEET, detect_contact, penetration_residual, plane_residual,
                      stillness_residual)
from .refine import person_height
from .skeleton import JOINT_INDEX, ROOT, default_limb_lengths

DEFAULT_HEIGHT_M = 1.75
"""The person's standing height when none is given (m)."""
DEPTH_SIGMA = 0.03
"""Relative error of one frame's depth from its scale."""
ACCEL_SIGMA = 10.0
"""Pelvis depth acceleration allowed, m/s^2 (1 sigma)."""
STILL_SIGMA = 0.003
"""A planted foot's frame-to-frame motion allowed, m."""
PLANE_SIGMA = 0.01
"""A contact foot's distance from the plane allowed, m."""
LATERAL_PX = 2.0
"""The pelvis may leave its pixel's ray by this much in the image (px, 1 sigma)."""
SPEED_WINDOW_S = 0.1
"""Foot speeds for contact are displacements over +-this, so pixel noise is not speed."""
FLOOR_SIGMA = 0.002
"""A foot found below the plane is pulled onto it this firmly (m)."""
NORMAL_SPREAD = 1.0
"""Contact feet must spread this far (m, second principal axis) to refit the plane's normal."""


def metres_per_unit(lengths, height_m=DEFAULT_HEIGHT_M) -> float:
    """Metres per unit of ``lengths`` for a person ``height_m`` tall (head-to-ankle ratio)."""
    if not (np.isfinite(height_m) and 0.5 < height_m < 2.6):
        raise EngineError(f"person height {height_m!r} m is not a human standing height (0.5-2.6 m)")
    per_metre = person_height(default_limb_lengths(1.0))
    return float(height_m * per_metre / person_height(np.asarray(lengths, float)))


def place(joints_3d, scale, principal_point, R, focal_px, k, camera_pp=None):
    """Each frame's joints in camera 0's frame as ``W_i = Z_i a_i + b_i``.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)
        Orthographic reconstruction in each frame's camera.
    scale : ndarray of shape (N,)
        Pixels per unit.
    principal_point : array_like of shape (2,)
        Of the orthographic model (``pixel = scale * (x, y) + principal_point``).
    R : ndarray of shape (N, 3, 3)
        Camera 0 -> camera i rotations.
    focal_px : ndarray of shape (N,)
    k : float
        Metres per unit.
    camera_pp : array_like of shape (2,), optional
        The camera's principal point (default ``principal_point``).

    Returns
    -------
    a : ndarray of shape (N, 3)
        Camera 0 frame direction of the pelvis ray, scaled to unit depth in camera i.
    b : ndarray of shape (N, J, 3)
        Joint offsets from the pelvis, metres, in camera 0's frame.
    Z0 : ndarray of shape (N,)
        Depth of the pelvis from the scale, m.
    """
    x3 = np.asarray(joints_3d, float)
    s = np.asarray(scale, float)
    f = np.asarray(focal_px, float)
    root = x3[:, ROOT]
    px = s[:, None] * root[:, :2] + np.asarray(principal_point, float)
    cam_pp = np.asarray(principal_point if camera_pp is None else camera_pp, float)
    ray = np.c_[(px - cam_pp) / f[:, None], np.ones(len(f))]
    Rt = np.transpose(R, (0, 2, 1))
    a = np.einsum("nij,nj->ni", Rt, ray)
    b = np.einsum("nij,nmj->nmi", Rt, k * (x3 - root[:, None]))
    return a, b, k * f / s


def world_points(Z, a, b):
    """(N, J, 3) joints in camera 0's frame for depths ``Z (N,)``."""
    return Z[:, None, None] * a[:, None, :] + b


def trunk_up(b) -> np.ndarray:
    """(3,) unit mean direction pelvis -> neck in camera 0's frame: the ground normal's start."""
    v = b[:, JOINT_INDEX["neck"]] - b[:, ROOT]
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    m = np.median(v, axis=0)
    return m / np.linalg.norm(m)


def _rows(n_unknowns):
    rows, cols, vals, rhs = [], [], [], []

    def add(coefs, value):
        r = len(rhs)
        for c, v in coefs:
            rows.append(r)
            cols.append(c)
            vals.append(v)
        rhs.append(value)

    def build():
        A = sparse.csr_matrix((vals, (rows, cols)), shape=(len(rhs), n_unknowns))
        return A, np.asarray(rhs)
    return add, build


def solve_root(a, b, Z0, R, focal_px, contact, normal, fps, iterations=8):
    """Pelvis positions and the ankle plane offset ``h`` (``normal . x = h``), least squares.

    Unknowns: the pelvis ``T_i`` (3,) in camera 0's frame per frame, and ``h``.  Rows: the
    pelvis on its pixel's ray (``LATERAL_PX`` in the image), its depth from the scale
    (``DEPTH_SIGMA``), smooth motion (``ACCEL_SIGMA``), a contact foot ``T_i + b_if`` still from
    frame to frame (``STILL_SIGMA``) and on the plane (``PLANE_SIGMA``), and every foot below
    the plane pulled onto it (rows added while any is, ``iterations`` rounds).

    Parameters
    ----------
    a, b, Z0 : see :func:`place`
    R : ndarray of shape (N, 3, 3)
    focal_px : ndarray of shape (N,)
    contact : ndarray of shape (N, 2) bool
    normal : array_like of shape (3,)
        Unit up normal of the ground in camera 0's frame.
    fps : float

    Returns
    -------
    T : ndarray of shape (N, 3)
    h : float
    """
    n = len(Z0)
    nrm = np.asarray(normal, float)
    feet = b[:, list(FEET)]                              # (N, 2, 3)
    ray = np.einsum("nij,nj->ni", R, a)                  # (x/f, y/f, 1) in camera i
    sig_lat = LATERAL_PX * Z0 / np.asarray(focal_px, float)
    sig_acc = ACCEL_SIGMA / fps ** 2
    below = np.zeros((n, 2), bool)
    for _ in range(iterations + 1):
        add, build = _rows(3 * n + 1)
        for i in range(n):
            c = [3 * i, 3 * i + 1, 3 * i + 2]
            for ax in (0, 1):
                row = (R[i, ax] - ray[i, ax] * R[i, 2]) / sig_lat[i]
                add(list(zip(c, row)), 0.0)
            w = 1.0 / (DEPTH_SIGMA * Z0[i])
            add(list(zip(c, w * R[i, 2])), w * Z0[i])
        for i in range(1, n - 1):
            for ax in range(3):
                add([(3 * (i - 1) + ax, 1 / sig_acc), (3 * i + ax, -2 / sig_acc),
                     (3 * (i + 1) + ax, 1 / sig_acc)], 0.0)
        _, pairs = stillness_residual(feet, contact)
        for i, f in pairs:
            for ax in range(3):
                add([(3 * i + ax, 1 / STILL_SIGMA), (3 * (i - 1) + ax, -1 / STILL_SIGMA)],
                    -(feet[i, f, ax] - feet[i - 1, f, ax]) / STILL_SIGMA)
        contact = np.asarray(contact, bool)
        for mask, sig in ((contact & ~below, PLANE_SIGMA), (below, FLOOR_SIGMA)):
            _, pts = plane_residual(feet, mask, nrm, 0.0)
            for i, f in pts:
                add([(3 * i + ax, nrm[ax] / sig) for ax in range(3)] + [(3 * n, -1 / sig)],
                    -(nrm @ feet[i, f]) / sig)
        pts = np.argwhere(contact | below)
        if not len(pts):
            add([(3 * n, 1.0)], float(np.median(world_points(Z0, a, b)[:, list(FEET)] @ nrm)))
        A, y = build()
        # frame-major unknowns: banded but for h's row; the natural order keeps the band
        # (the default column ordering took seconds on 1800 frames)
        x = spsolve((A.T @ A).tocsc(), A.T @ y, permc_spec="NATURAL")
        T, h = x[:3 * n].reshape(n, 3), float(x[3 * n])
        _, low = penetration_residual(T[:, None] + feet, nrm, h - 0.002)
        if not len(low) or below[low[:, 0], low[:, 1]].all():
            break
        below[low[:, 0], low[:, 1]] = True
    return T, h


def lateral_speed(joints_3d, scale, principal_point, R, focal_px, Z, fps, camera_pp=None):
    """(N, 2) each foot's speed across the line of sight (m/s): the turn of its ray in camera
    0's frame times the depth.  Blind to motion along the ray, and so to depth jitter.

    Parameters as :func:`place`; ``Z (N,)`` the (smoothed) pelvis depths, m.
    """
    x3 = np.asarray(joints_3d, float)[:, list(FEET)]
    pp = np.asarray(principal_point, float)
    cpp = pp if camera_pp is None else np.asarray(camera_pp, float)
    px = np.asarray(scale, float)[:, None, None] * x3[..., :2] + pp
    f = np.asarray(focal_px, float)[:, None, None]
    ray = np.concatenate([(px - cpp) / f, np.ones(px.shape[:2] + (1,))], axis=-1)
    d = np.einsum("nji,nfj->nfi", R, ray)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    n, w = len(d), max(1, int(round(SPEED_WINDOW_S * fps)))
    if n < 2:
        return np.zeros((n, 2))
    lo, hi = np.clip(np.arange(n) - w, 0, n - 1), np.clip(np.arange(n) + w, 0, n - 1)
    return np.linalg.norm(d[hi] - d[lo], axis=-1) * Z[:, None] * fps / (hi - lo)[:, None]


def refit_normal(W_feet, contact, n0):
    """Plane normal from contact feet spread over the ground, else ``n0``."""
    pts = W_feet[np.asarray(contact, bool)]
    if len(pts) < 10:
        return n0
    c = pts - pts.mean(axis=0)
    _, sv, Vt = np.linalg.svd(c, full_matrices=False)
    if sv[1] / np.sqrt(len(pts)) < NORMAL_SPREAD / 2:
        return n0
    n = Vt[2] * np.sign(Vt[2] @ n0)
    # A fit far from the body's up is a bad fit (one leaning run), not a tilted court.
    return n if n @ n0 > np.cos(np.radians(20)) else n0


def ground_solve(joints_3d, scale, principal_point, R, focal_px, lengths, fps,
                 height_m=DEFAULT_HEIGHT_M, use_contact=True, camera_pp=None):
    """Depths, contact and the ground plane in camera 0's frame.

    Returns
    -------
    dict
        ``W (N, J, 3)`` joints in camera 0's frame (m), ``contact (N, 2)``, ``normal (3,)``,
        ``h`` (ankle plane offset), ``ankle_height`` (m), ``T (N, 3)`` pelvis, ``Z0 (N,)``.
    """
    k = metres_per_unit(lengths, height_m)
    a, b, Z0 = place(joints_3d, scale, principal_point, R, focal_px, k, camera_pp)
    if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(Z0).all()):
        raise EngineError("world placement: non-finite input (scale, focal length or joints)")
    normal = trunk_up(b)
    ankle_h = ANKLE_HEIGHT * height_m
    n = len(Z0)
    # First look: depths from the scale alone, smoothed over ~0.5 s so depth jitter is not speed.
    win = max(1, int(round(0.5 * fps)))
    Zs = np.convolve(np.pad(Z0, win, mode="edge"), np.ones(2 * win + 1) / (2 * win + 1), "valid")
    contact = np.zeros((n, 2), bool)
    speed = lateral_speed(joints_3d, scale, principal_point, R, focal_px, Zs, fps, camera_pp)
    feet_b = b[:, list(FEET)] @ normal
    height = feet_b - feet_b.min(axis=1, keepdims=True)   # before a plane: the lower foot is low
    for _ in range(2 if use_contact else 0):
        contact = detect_contact(speed, height, fps)
        T, h = solve_root(a, b, Z0, R, focal_px, contact, normal, fps)
        normal = refit_normal(T[:, None] + b[:, list(FEET)], contact, normal)
        height = np.maximum((T[:, None] + b[:, list(FEET)]) @ normal - h, 0.0)
    # the last solve with the last normal: h belongs to it
    T, h = solve_root(a, b, Z0, R, focal_px, contact, normal, fps)
    W = T[:, None] + b
    return {"W": W, "contact": contact, "normal": normal, "h": h, "ankle_height": ankle_h,
            "T": T, "Z0": Z0}


def world_frame(W, normal, ground_offset):
    """The output world: z up along ``normal``, ground at z = 0, origin under frame 0's pelvis,
    x along camera 0's right.  Returns ``Q (3, 3)`` (rows: world axes in camera 0's frame) and
    ``o (3,)`` (the world origin in camera 0's frame): ``x_world = Q (x - o)``."""
    ez = normal / np.linalg.norm(normal)
    ex = np.array([1.0, 0.0, 0.0]) - ez[0] * ez
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    p = W[0, ROOT]
    o = p - (ez @ p - ground_offset) * ez
    return np.stack([ex, ey, ez]), o


def world_arrays(result, camera, fps, height_m=DEFAULT_HEIGHT_M, use_contact=True) -> dict:
    """The world-frame result arrays for a reconstruction and its camera motion.

    Parameters
    ----------
    result : dict
        :func:`engine.reconstruct.reconstruct`'s arrays (``joints_3d``, ``scale``,
        ``principal_point``, ``limb_lengths``).
    camera : engine.camera_motion.CameraMotion
    fps : float
    height_m : float
        The person's standing height.
    use_contact : bool
        False: depths from the scale alone (no contact, no plane constraint).

    Returns
    -------
    dict
        ``joints_world (N, J, 3)``, ``camera_R (N, 3, 3)``, ``camera_t (N, 3)``,
        ``focal_px (N,)``, ``contact (N, 2) bool``, ``camera_flagged (N,) bool``,
        ``person_height_m``.

    Raises
    ------
    EngineError
        Mismatched frame counts, a non-human height, non-finite placement.
    """
    x3 = np.asarray(result["joints_3d"], float)
    n = len(x3)
    if len(camera.R) != n:
        raise EngineError(f"camera motion has {len(camera.R)} frames, the reconstruction {n}")
    pp = np.asarray(result.get("principal_point", camera.principal_point), float)
    g = ground_solve(x3, result["scale"], pp, camera.R, camera.focal_px, result["limb_lengths"],
                     fps, height_m, use_contact, camera.principal_point)
    Q, o = world_frame(g["W"], g["normal"], g["h"] - g["ankle_height"])
    joints_world = (g["W"] - o) @ Q.T
    camera_R = camera.R @ Q.T
    camera_t = np.einsum("nij,j->ni", camera.R, o)
    out = {"joints_world": joints_world, "camera_R": camera_R, "camera_t": camera_t,
           "focal_px": np.asarray(camera.focal_px, float), "contact": g["contact"],
           "camera_flagged": np.asarray(camera.flagged, bool),
           "person_height_m": np.float64(height_m)}
    for key, v in out.items():
        if not np.all(np.isfinite(np.asarray(v, float))):
            raise EngineError(f"world placement produced non-finite {key}; please report this input")
    return out
