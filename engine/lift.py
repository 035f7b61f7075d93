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
image plane; and near the image plane ``sqrt(l**2 - |du|**2 / s**2)`` has an infinite slope,
so a pixel of noise on a nearly flat forearm is centimetres of depth, and a link measured a
little too long is clipped flat (BENCHMARKS.md, "Key poses").  Given the click noise ``noise_px``
(standard deviation per coordinate, > 0) the lift is the Bayesian version of Taylor's rule
(:func:`noisy_lift`):

- prior: every link direction uniform on the sphere, so the depth fraction ``u = |dZ| / l`` is
  uniform on [0, 1] (Archimedes' hat-box theorem) and the projected fraction is
  ``sqrt(1 - u**2)``;
- likelihood: a measured projected length is the true one plus two clicks' noise, a Rice
  distribution of spread ``sqrt(2) noise_px``;
- ``s`` is the maximum-likelihood scale over all links of the keyframe (Jeffreys prior
  ``1/s``), and each ``|dZ|`` the posterior mean of ``u l`` at that scale (the least squared
  depth error), each link given exactly its length along the measured image direction.

As the noise goes to 0 the likelihood is 0 above Taylor's bound and unbounded at it, so this
returns Taylor's ``s = s_min``.  ``noise_px = 0`` (the default) is Taylor's exact rule.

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
    bound ``max_k (|du_k| - 2 sqrt(2) noise_px) / l_k`` (two clicks, two standard deviations
    of noise discounted from each projected length) is nearly tight on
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
        Click noise (pixels, per coordinate): where above 0, the Bayesian lift of the module
        docstring (:func:`noisy_lift`); 0 = Taylor's exact rule.
    scale : array_like of shape (K,), optional
        Use these scales instead of bounding ``s`` from each keyframe alone (e.g. from
        :func:`sequence_scale`); links longer than ``s * l`` lie in the image plane.

    Returns
    -------
    joints_3d : ndarray of shape (K, J, 3)
        Camera frame, units of ``lengths``; pelvis ``z = 0``.  ``x, y = pixel / s`` for exact
        clicks; with noise each link keeps its length along its clicked image direction, so
        the joints project near, not onto, the clicks.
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
    s_min = scale_bounds(x, lengths)
    degenerate = np.flatnonzero(~(s_min > 0) | ~np.isfinite(s_min))
    if degenerate.size:
        raise EngineError(f"keyframe {names[degenerate[0]]}: all joints coincide, no scale s exists")
    given = None
    if scale is not None:
        given = np.broadcast_to(np.asarray(scale, dtype=np.float64), (k,)).copy()
        bad = np.flatnonzero(~(np.isfinite(given) & (given > 0)))
        if bad.size:
            raise EngineError(f"keyframe {names[bad[0]]}: scale must be positive, got {given[bad[0]]!r}")

    noisy = noise > 0
    s = margin * s_min if given is None else given
    # Taylor's exact rule where the clicks are exact; s >= s_min keeps the radicand >= 0 up to
    # rounding, and with a given scale a link longer than s * l lies in the image plane.
    planar = d ** 2 / s[:, None] ** 2                                 # (K, L)
    depth_abs = np.sqrt(np.clip(lengths ** 2 - planar, 0.0, None))
    flat = np.sqrt(np.maximum(lengths ** 2 - depth_abs ** 2, 0.0))   # image-plane length
    if noisy.any():
        s_n, u_n = noisy_lift(d[noisy], lengths, noise[noisy], None if given is None else given[noisy])
        s[noisy] = margin * s_n if given is None else s_n
        depth_abs[noisy] = u_n * lengths
        flat[noisy] = np.sqrt(1.0 - u_n ** 2) * lengths
    dz = flags * depth_abs
    # Each link keeps its length along the measured image direction (a zero-length link's
    # direction does not matter: it then points along the depth).
    unit = du / np.maximum(d, 1e-300)[..., None]
    dxy = np.where(noisy[:, None, None], unit * flat[..., None], du / s[:, None, None])

    vec = np.concatenate([dxy, dz[..., None]], axis=-1)             # (K, L, 3)
    joints_3d = np.empty((k, J, 3))
    joints_3d[:, ROOT, :2] = x[:, ROOT] / s[:, None]
    joints_3d[:, ROOT, 2] = 0.0
    for i, (p, c) in enumerate(LINKS):  # parents first: each link adds to its parent joint
        joints_3d[:, c] = joints_3d[:, p] + vec[:, i]
    return joints_3d, s


DEPTH_STEP = 1.0
"""Grid of the link's elevation out of the image plane in :func:`noisy_lift`: neighbouring
elevations project at most one noise standard deviation apart, where a sum over the grid of
a Gaussian likelihood is its integral to ~exp(-2 pi**2), about 1e-9."""
SCALE_RANGE = (0.5, 2.0)
"""Scales searched by :func:`noisy_lift`, as factors of Taylor's bound: noise can inflate the
bound (below 1) and a pose with every link foreshortened has a scale well above it."""
COARSE_STEP = 0.02
SCALE_STEP = 0.0025
"""Relative steps of that search (log-spaced, a coarse pass then a fine one about its best),
the fine one well below the scale's own uncertainty."""


def _rice_loglik(d, nu, sigma):
    """Log density of a measured length ``d`` given the true length ``nu`` (Rice), up to a
    constant in ``d`` and ``sigma``: ``-(d - nu)**2 / (2 sigma**2) + log i0e(d nu / sigma**2)``.

    ``log i0e`` is costly; above ``z = 4`` its asymptotic series (three terms, error < 1e-3,
    far below the likelihood's own spread) stands in for it.
    """
    from scipy.special import i0e
    d, nu = np.broadcast_arrays(d, nu)
    z = d * nu / sigma ** 2
    big = z > 4.0
    out = np.empty(z.shape)
    zb = z[big]
    out[big] = -0.5 * np.log(2.0 * np.pi * zb) + np.log1p(0.125 / zb + 0.0703125 / zb ** 2)
    out[~big] = np.log(i0e(z[~big]))
    return out - 0.5 * ((d - nu) / sigma) ** 2


def noisy_lift(d, lengths, noise_px, scale=None):
    """Scale and depth fractions of keyframes from noisy projected link lengths.

    The Bayesian version of Taylor's rule (module docstring): uniform link directions, Rice
    noise on each projected length, the maximum-likelihood scale over the keyframe's links and
    the posterior mean of each link's depth fraction.

    Parameters
    ----------
    d : ndarray of shape (K, L)
        Projected link lengths, pixels.
    lengths : ndarray of shape (L,)
    noise_px : ndarray of shape (K,)
        Click noise, pixels per coordinate, > 0.
    scale : ndarray of shape (K,), optional
        Known scales (pixels per length unit); only the depths are estimated.

    Returns
    -------
    s : ndarray of shape (K,)
    u : ndarray of shape (K, L)
        ``|dZ| / l`` in [0, 1].
    """
    sigma = np.sqrt(2.0) * np.asarray(noise_px, dtype=np.float64)     # noise of a difference
    # Elevation phi in [0, pi/2]: u = sin(phi) uniform means a density cos(phi); a grid in
    # phi resolves both the flat end (c = cos(phi) ~ 1) and the end-on end of the prior.
    reach = (d / lengths).max() * SCALE_RANGE[1] * lengths.max()     # longest projection, px
    bins = int(np.clip(np.ceil(0.5 * np.pi * reach / (DEPTH_STEP * sigma.min())), 64, 4096))
    phi = (np.arange(bins) + 0.5) * (0.5 * np.pi / bins)
    u, c, prior = np.sin(phi), np.cos(phi), np.log(np.cos(phi))
    k = len(d)
    if scale is None:
        s_min = (d / lengths).max(axis=1)
        s = np.empty(k)
        nu = lengths[None, :, None] * c                                 # (1, L, G) per unit s
        for i in range(k):   # (F, L, G) per keyframe: a few MB, whatever K is
            def best(cand):
                ll = _rice_loglik(d[i, None, :, None], cand[:, None, None] * nu, sigma[i]) + prior
                top = ll.max(axis=-1)
                evidence = top + np.log(np.exp(ll - top[..., None]).sum(axis=-1))   # (F, L)
                return cand[np.argmax(evidence.sum(axis=1) - np.log(cand))]
            # Coarse to fine: the evidence is smooth in log s at the noise's own scale.
            lo, hi = np.log(s_min[i] * np.asarray(SCALE_RANGE))
            coarse = best(np.exp(np.arange(lo, hi + COARSE_STEP / 2, COARSE_STEP)))
            fine = np.log(coarse) + np.arange(-COARSE_STEP, COARSE_STEP + SCALE_STEP / 2, SCALE_STEP)
            s[i] = best(np.exp(fine))
    else:
        s = np.asarray(scale, dtype=np.float64)
    ll = _rice_loglik(d[..., None], s[:, None, None] * lengths[None, :, None] * c, sigma[:, None, None])
    ll = ll + prior
    w = np.exp(ll - ll.max(axis=-1, keepdims=True))
    return s, (w * u).sum(axis=-1) / w.sum(axis=-1)
