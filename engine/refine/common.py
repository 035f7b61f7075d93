"""What both solvers share: constants, input checks, noise level, jumps, placement, low-pass."""
from __future__ import annotations

import warnings

import numpy as np
from scipy.signal import butter, sosfiltfilt

from .. import EngineError
from ..geometry import fit_similarity
from ..lift import forward_kinematics, link_directions
from ..skeleton import J, JOINT_NAMES, L, LINKS, ROOT

PAPER_STEP = 0.2
"""The paper's lambda."""
CUTOFF_HZ = 6.0
"""Low-pass cut-off for joint trajectories (Winter 2009)."""
DEFAULT_FPS = 25.0
"""Assumed frame rate when none is given (PAL, the paper's footage)."""
PRIOR_WEIGHT = 0.3
"""lsq: weight of the pull towards the smooth estimate relative to a 2D joint's: clearly
weaker, so the 2D joints rule what they see, while the smooth estimate keeps what they cannot
(depth, frames without 2D).  Chosen among 0.1, 0.3 and 1 (BENCHMARKS.md, "Refinement")."""
OUTLIER_Z = 5.0
"""Robust z above which a 2D joint is an outlier: for Gaussian 2D noise the chance of a
Rayleigh residual beyond 5 sigma is exp(-12.5) ~ 4e-6 per joint."""
HUBER_Z = 3.0
"""lsq: residuals beyond 3 noise standard deviations count linearly."""
NOISE_FLOOR = 0.002
"""Smallest 2D noise level assumed, as a fraction of the person's image height: real data is
never cleaner than about a pixel, and a zero estimate would make every residual an outlier."""
MODEL_ERROR = 0.01
"""Smallest residual scale of the outlier tests, as a fraction of the person's image height:
the scaled orthographic model of a perspective image is itself off by about the body's depth
extent over the camera distance times a joint's offset from the pelvis (+-0.3 m at 5-20 m,
joints up to half the height away: 0.8-3% of the height), so residuals below that are the
model's, not outliers (measured: BENCHMARKS.md, "Refinement")."""
WINDOW = 300
"""lsq: frames per solved window; overlap of WINDOW // 4 on each side is re-solved."""

_ANCESTOR = np.zeros((J, L), bool)
"""_ANCESTOR[j, k]: link k lies on the path from the pelvis to joint j."""
for _k, (_p, _c) in enumerate(LINKS):
    _ANCESTOR[_c] = _ANCESTOR[_p]
    _ANCESTOR[_c, _k] = True


def smoothness_weight(fps: float, cutoff: float = CUTOFF_HZ) -> float:
    """Second-difference weight (square root of the Whittaker lambda) for a cut-off frequency.

    Parameters
    ----------
    fps : float
        Frame rate.
    cutoff : float
        Half-power frequency in Hz.

    Returns
    -------
    float
        ``1 / (2 sin(pi * min(cutoff, fps / 2) / fps))**2``.
    """
    f = min(cutoff, 0.5 * fps) / fps
    return 1.0 / (2.0 * np.sin(np.pi * f)) ** 2


def _check(joints_3d, joints_2d, confidence):
    x3 = np.asarray(joints_3d, dtype=np.float64)
    x2 = np.asarray(joints_2d, dtype=np.float64)
    n = x3.shape[0]
    if x3.ndim != 3 or x3.shape[1:] != (J, 3):
        raise EngineError(f"initial estimate has shape {x3.shape}, expected (N, {J}, 3)")
    if x2.shape != (n, J, 2):
        raise EngineError(f"2D joints have shape {x2.shape}, expected ({n}, {J}, 2)")
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.shape != (n, J):
        raise EngineError(f"confidence has shape {conf.shape}, expected ({n}, {J})")
    if not np.isfinite(x3).all():
        f, j = np.argwhere(~np.isfinite(x3).all(-1))[0]
        raise EngineError(f"initial estimate is not finite at frame {f}, joint {JOINT_NAMES[j]}")
    conf = np.where(np.isfinite(x2).all(-1) & np.isfinite(conf), np.clip(conf, 0.0, None), 0.0)
    return x3, np.where(conf[..., None] > 0, x2, 0.0), conf


def person_height(lengths: np.ndarray) -> float:
    """Head-to-ankle extent of the skeleton standing straight, in length units."""
    chain = lambda j: sum(lengths[k] for k in np.flatnonzero(_ANCESTOR[j]))
    head = chain(JOINT_NAMES.index("head"))
    ankle = 0.5 * (chain(JOINT_NAMES.index("r_ankle")) + chain(JOINT_NAMES.index("l_ankle")))
    return float(head + ankle)


def noise_level(joints_2d, confidence, height_px: float) -> float:
    """Robust estimate of the 2D joints' noise (pixels, per coordinate) from their own jitter.

    White noise of standard deviation sigma gives second differences of standard deviation
    ``sigma * sqrt(6)``; smooth motion adds little at video rates, and the median ignores
    outliers.  Floored at :data:`NOISE_FLOOR` of the person's height.
    """
    x2 = np.where(confidence[..., None] > 0, joints_2d, np.nan)
    d2 = x2[:-2] - 2 * x2[1:-1] + x2[2:]
    d2 = d2[np.isfinite(d2)]
    sigma = 1.4826 * np.median(np.abs(d2)) / np.sqrt(6.0) if d2.size else 0.0
    return float(max(sigma, NOISE_FLOOR * height_px))


def _temporal_median(x2, valid, half):
    """(N, J, 2) median of each coordinate over a window of +-half frames, valid samples only."""
    pad = np.where(valid[..., None], x2, np.nan)
    pad = np.concatenate([np.full((half,) + pad.shape[1:], np.nan), pad,
                          np.full((half,) + pad.shape[1:], np.nan)])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # windows with no valid sample
        return np.nanmedian(win, axis=-1)


def detect_jumps(joints_2d, confidence, fps: float, sigma_px: float) -> np.ndarray:
    """2D joints that jump away from their own trajectory (section 7's discontinuities).

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
    confidence : ndarray of shape (N, J)
    fps : float
    sigma_px : float
        Noise level (pixels, per coordinate), e.g. from :func:`noise_level`.

    Returns
    -------
    outlier : ndarray of shape (N, J), bool
        Distance to the temporal median (window about 0.2 s, at least 5 frames) above
        ``OUTLIER_Z`` robust standard deviations of that joint's distances (at least
        ``sigma_px``).  A median window tolerates runs of up to ``half`` bad frames.
    """
    valid = confidence > 0
    half = max(2, int(round(0.1 * fps)))
    med = _temporal_median(joints_2d, valid, half)
    r = np.linalg.norm(joints_2d - med, axis=-1)
    r = np.where(valid & np.isfinite(r), r, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # Median of a 2D Gaussian's radius is 1.1774 sigma (Rayleigh).
        scale = np.nanmedian(r, axis=0) / 1.1774
    scale = np.maximum(np.nan_to_num(scale), sigma_px)
    return valid & (np.nan_to_num(r) > OUTLIER_Z * scale[None, :])


def fit_placement(joints_3d, joints_2d, confidence):
    """Step 1 of Fig. 9: each frame's scale and image translation for a pose.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)
    joints_2d : ndarray of shape (N, J, 2)
    confidence : ndarray of shape (N, J)

    Returns
    -------
    scale : ndarray of shape (N,)
        Pixels per unit; frames with fewer than two 2D joints are interpolated from the others.
    offset : ndarray of shape (N, 2)
        Pixel position of the pelvis, ``pixel = scale * (X - X_pelvis)[:2] + offset``.
    ok : ndarray of shape (N,), bool
        Frames fitted from their own 2D joints.
    """
    rel = joints_3d[..., :2] - joints_3d[:, [ROOT], :2]
    a, b, _, ok = fit_similarity(rel, joints_2d, confidence, rotation=False)
    ok &= a.real > 0
    t = np.arange(len(a))
    if not ok.any():
        raise EngineError("no frame has two or more 2D joints: nothing to fit the 3D motion to")
    scale = np.interp(t, t[ok], a.real[ok])
    offset = np.stack([np.interp(t, t[ok], b.real[ok]), np.interp(t, t[ok], b.imag[ok])], -1)
    return scale, offset, ok


def _lowpass(x, fps):
    """Zero-phase 2nd-order Butterworth at CUTOFF_HZ along axis 0 (identity if too short)."""
    n = x.shape[0]
    if CUTOFF_HZ >= 0.5 * fps or n < 4:
        return x
    sos = butter(2, CUTOFF_HZ / (0.5 * fps), output="sos")
    return sosfiltfilt(sos, x, axis=0, padlen=min(3 * 3, n - 1))


def _reset_lengths(joints, lengths):
    return forward_kinematics(joints[:, ROOT], link_directions(joints), lengths)
