"""3D key poses from annotated 2D joints: Taylor (CVIU 2000), scaled orthographic projection.

Under scaled orthography a link of 3D length ``l`` whose ends project ``du`` pixels apart has
relative depth ``dZ = sign * sqrt(l**2 - |du|**2 / s**2)``; ``s`` (pixels per length unit) must
be at least ``s_min = max_k |du_k| / l_k`` for every square root to be real.  Taylor's usual
choice is ``s = s_min``: the most stretched link then lies in the image plane.  We take
``s = margin * s_min``.  The default ``margin = 1`` is that choice; a margin above 1 shrinks the
figure in the image plane and tilts every link out of it (useful when one limb's projected
length is known to be inflated, e.g. by perspective or by a mis-click), below 1 is not allowed
because some depth would be imaginary.  The sign of each ``dZ`` is the annotation's depth flag
(+1 "away": the child end is deeper, camera z forward).

Noisy clicks.  ``s_min`` is a maximum over links, so click noise on a short link (a hip is a
few pixels long in a wide shot) inflates it, and every other link is then tilted out of the
image plane: 2 px of noise on a 150 px person gives depth errors of 10-20 cm.  Given the click
noise ``noise_px`` (standard deviation per coordinate), a projected length is known only to
``+- 2 sqrt(2) noise_px`` (two clicks, two standard deviations), so the bound Taylor's
reasoning actually supports is ``s_min = max_k (|du_k| - 2 sqrt(2) noise_px) / l_k``; links
whose measured length then exceeds ``s * l_k`` are taken to lie in the image plane
(``dZ = 0``).  ``noise_px = 0`` (the default) is Taylor's exact rule.

Coordinates of the result are the camera frame of :mod:`engine.results`: x right, y down,
z away, in the units of the limb lengths, with ``x, y = pixel / s`` and the pelvis at ``z = 0``.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .skeleton import J, JOINT_NAMES, L, LINK_NAMES, LINKS, ROOT

DEFAULT_MARGIN = 1.0
"""Taylor's choice s = s_min (see the module docstring)."""


def check_lengths(lengths) -> np.ndarray:
    """Validate limb lengths.

    Parameters
    ----------
    lengths : array_like of shape (L,)

    Returns
    -------
    ndarray of shape (L,), float64

    Raises
    ------
    EngineError
        Wrong shape, or a length that is not a positive finite number (naming the link).
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.shape != (L,):
        raise EngineError(f"limb lengths have shape {lengths.shape}, expected ({L},)")
    bad = np.flatnonzero(~(np.isfinite(lengths) & (lengths > 0)))
    if bad.size:
        k = bad[0]
        raise EngineError(f"limb length of {LINK_NAMES[k]} must be a positive number, got {lengths[k]!r}")
    return lengths


def forward_kinematics(root: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joint positions from a root position and one unit direction per link.

    Parameters
    ----------
    root : ndarray of shape (..., 3)
        Pelvis position.
    directions : ndarray of shape (..., L, 3)
        Unit vector from each link's parent joint to its child joint.
    lengths : ndarray of shape (L,)

    Returns
    -------
    joints : ndarray of shape (..., J, 3)
        Every link has exactly its length (up to rounding) by construction.
    """
    root = np.asarray(root, dtype=np.float64)
    vec = np.asarray(directions, dtype=np.float64) * np.asarray(lengths, dtype=np.float64)[:, None]
    joints = np.empty(vec.shape[:-2] + (J, 3))
    joints[..., ROOT, :] = root
    for k, (p, c) in enumerate(LINKS):  # parents first, so joints[..., p] is already set
        joints[..., c, :] = joints[..., p, :] + vec[..., k, :]
    return joints


def link_directions(joints: np.ndarray) -> np.ndarray:
    """Unit direction of every link, parent to child.

    Parameters
    ----------
    joints : ndarray of shape (..., J, 3)

    Returns
    -------
    ndarray of shape (..., L, 3)
        A zero-length link gets the image "up" direction (0, -1, 0) rather than NaN.
    """
    vec = joints[..., LINKS[:, 1], :] - joints[..., LINKS[:, 0], :]
    norm = np.linalg.norm(vec, axis=-1, keepdims=True)
    up = np.broadcast_to(np.array([0.0, -1.0, 0.0]), vec.shape)
    return np.where(norm > 1e-12, vec / np.maximum(norm, 1e-300), up)


def scale_bounds(joints_2d: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Taylor's lower bound on the scale, ``s_min = max_k |du_k| / l_k``, per frame.

    Parameters
    ----------
    joints_2d : ndarray of shape (K, J, 2)
    lengths : ndarray of shape (L,)

    Returns
    -------
    s_min : ndarray of shape (K,)
    """
    du = joints_2d[:, LINKS[:, 1]] - joints_2d[:, LINKS[:, 0]]
    return (np.linalg.norm(du, axis=-1) / lengths).max(axis=1)


def sequence_scale(joints_2d, confidence, lengths, noise_px, window: int) -> np.ndarray:
    """Taylor's scale bound from every frame of a video, noise-discounted and smoothed.

    Over a video nearly every link lies in the image plane at some time, so the per-frame
    bound ``max_k (|du_k| - 2 sqrt(2) noise_px) / l_k`` (module docstring) is nearly tight on
    most frames (Flamant's remark on Taylor); the camera's scale changes slowly, so its
    running median over ``window`` frames is a steadier estimate than any one keyframe's.

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
    confidence : ndarray of shape (N, J)
        Links with an end of confidence 0 are left out.
    lengths : ndarray of shape (L,)
    noise_px : float
        2D noise (pixels, per coordinate).
    window : int
        Median window in frames (odd).

    Returns
    -------
    s : ndarray of shape (N,)
        Pixels per length unit; frames without any link are interpolated.

    Raises
    ------
    EngineError
        No frame has a link with both ends present.
    """
    from scipy.ndimage import median_filter
    lengths = check_lengths(lengths)
    x = np.asarray(joints_2d, dtype=np.float64)
    ok = (np.asarray(confidence) > 0) & np.isfinite(x).all(-1)
    both = ok[:, LINKS[:, 1]] & ok[:, LINKS[:, 0]]
    d = np.linalg.norm(np.nan_to_num(x[:, LINKS[:, 1]] - x[:, LINKS[:, 0]]), axis=-1)
    b = np.where(both, (d - 2.0 * np.sqrt(2.0) * float(noise_px)) / lengths, -np.inf).max(axis=1)
    t = np.arange(len(b))
    good = np.isfinite(b) & (b > 0)
    if not good.any():
        raise EngineError("no frame has a link with both ends in 2D: the scale cannot be bounded")
    b = np.interp(t, t[good], b[good])
    return median_filter(b, size=max(1, int(window) | 1), mode="nearest")


def lift(joints_2d, depth, lengths, margin: float = DEFAULT_MARGIN, frames=None, noise_px=0.0,
         scale=None):
    """Taylor's reconstruction of each keyframe's 3D pose.

    Parameters
    ----------
    joints_2d : array_like of shape (K, J, 2)
        Annotated joints in pixels (x, y); every joint must be given.
    depth : array_like of shape (K, L)
        Depth flag per link: +1 child away from the camera, -1 toward it; 0 (not given) is
        an error.
    lengths : array_like of shape (L,)
        Relative limb lengths, all positive.
    margin : float
        ``s = margin * s_min``, at least 1 (module docstring).
    frames : array_like of shape (K,), optional
        Video frame of each row, used only to name the frame in error messages.
    noise_px : float or array_like of shape (K,)
        Click noise (pixels, per coordinate) discounted from projected lengths when bounding
        ``s`` (module docstring); 0 = Taylor's exact rule.
    scale : array_like of shape (K,), optional
        Use these scales instead of bounding ``s`` from each keyframe alone (e.g. from
        :func:`sequence_scale`); links longer than ``s * l`` lie in the image plane.

    Returns
    -------
    joints_3d : ndarray of shape (K, J, 3)
        Camera frame, units of ``lengths``; ``x, y = pixel / s``, pelvis ``z = 0``.
    s : ndarray of shape (K,)
        Pixels per length unit of each keyframe.

    Raises
    ------
    EngineError
        A missing joint or depth flag (naming frame and joint/link), bad lengths, a margin
        below 1, or a frame whose joints all coincide (no finite scale exists).
    """
    x = np.asarray(joints_2d, dtype=np.float64)
    flags = np.asarray(depth)
    lengths = check_lengths(lengths)
    if x.ndim != 3 or x.shape[1:] != (J, 2):
        raise EngineError(f"keyframe joints have shape {x.shape}, expected (K, {J}, 2)")
    k = x.shape[0]
    if flags.shape != (k, L):
        raise EngineError(f"depth flags have shape {flags.shape}, expected ({k}, {L})")
    names = np.arange(k) if frames is None else np.asarray(frames)
    if names.shape != (k,):
        raise EngineError(f"frames has shape {names.shape}, expected ({k},)")
    if not (np.isfinite(margin) and margin >= 1.0):
        raise EngineError(f"lift margin must be >= 1 (s below s_min has imaginary depths), got {margin}")

    bad = np.argwhere(~np.isfinite(x).all(axis=2))
    if bad.size:
        r, j = bad[0]
        raise EngineError(f"keyframe {names[r]}: joint {JOINT_NAMES[j]} is not marked")
    bad = np.argwhere(~np.isin(flags, (-1, 1)))
    if bad.size:
        r, i = bad[0]
        raise EngineError(f"keyframe {names[r]}: link {LINK_NAMES[i]} has no depth flag "
                          f"(toward/away), got {flags[r, i]!r}")

    noise = np.broadcast_to(np.asarray(noise_px, dtype=np.float64), (k,))
    if not (np.isfinite(noise).all() and (noise >= 0).all()):
        raise EngineError(f"noise_px must be finite and >= 0, got {noise_px!r}")
    du = x[:, LINKS[:, 1]] - x[:, LINKS[:, 0]]                       # (K, L, 2) px
    d = np.linalg.norm(du, axis=-1)
    s_min = ((d - 2.0 * np.sqrt(2.0) * noise[:, None]) / lengths).max(axis=1)
    exact = scale_bounds(x, lengths)
    # Discounting must never leave no scale at all: fall back to Taylor's bound if it would.
    s_min = np.where(s_min > 0, s_min, exact)
    degenerate = np.flatnonzero(~(s_min > 0) | ~np.isfinite(s_min))
    if degenerate.size:
        raise EngineError(f"keyframe {names[degenerate[0]]}: all joints coincide, no scale s exists")
    s = margin * s_min
    if scale is not None:
        s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (k,)).copy()
        bad = np.flatnonzero(~(np.isfinite(s) & (s > 0)))
        if bad.size:
            raise EngineError(f"keyframe {names[bad[0]]}: scale must be positive, got {s[bad[0]]!r}")

    planar = d ** 2 / s[:, None] ** 2                                 # (K, L)
    # With noise_px = 0, s >= s_min makes the radicand >= 0 up to rounding; otherwise the
    # links longer than the discounted bound allows are in the image plane.
    dz = flags * np.sqrt(np.clip(lengths ** 2 - planar, 0.0, None))

    joints_3d = np.empty((k, J, 3))
    joints_3d[..., :2] = x / s[:, None, None]
    z = np.zeros((k, J))
    for i, (p, c) in enumerate(LINKS):  # parents first: depth accumulates from the pelvis
        z[:, c] = z[:, p] + dz[:, i]
    joints_3d[..., 2] = z - z[:, [ROOT]]
    return joints_3d, s
