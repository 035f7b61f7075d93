"""Relative limb lengths estimated from the footage's own 2D joints.

Principle (Taylor 2000; Flamant's remark, method notes section 1): under scaled orthography a
link of length ``l`` projects to ``d_t = s_t * l * cos(theta_t)``, ``theta_t`` its angle to the
image plane.  Over a long sequence every limb is at some moment nearly parallel to the image
plane, so the upper end of ``d_t / s_t`` approaches ``l``.  Near the image plane ``cos`` is
stationary (it falls only quadratically), so those moments pile up just below ``l``: that pile
is what the estimate reads.

Steps (:func:`estimate_from_2d`):

1. Projected length ``d (N, L)`` of every link whose two ends are present and not a 2D jump
   (:func:`engine.refine.detect_jumps`), averaged over
   :data:`SMOOTH_S` (noise down by ``sqrt(m)``; near the image plane the length barely changes
   over that time), and de-biased for the noise's mean inflation ``E|d + e|^2 = d^2 + 4 sigma^2 / m``
   (``sigma`` per coordinate: the joints' own jitter, :func:`engine.refine.noise_level`, but at
   least :data:`JOINT_CENTRE` of the figure's height, since jitter misses lasting errors).
2. Scale ``s_t``: Taylor's noise-discounted bound ``max_k (d_k - 2 sqrt(2) sigma) / l_k`` with the
   current lengths, median over :data:`WINDOW_S` (the camera's scale is nearly constant over a
   second), :func:`engine.lift.sequence_scale`.  Any common bias of ``s`` cancels in relative
   lengths.
3. Each link's :data:`QUANTILE` of ``d / s`` over its frames, corrected for the noise's
   widening of the distribution (:func:`_deconvolved_quantile`).  Steps 2-3 are repeated
   :data:`ITERATIONS` times from the table: a link the table makes too short defines the bound
   in a minority of frames, which the median in step 2 removes, and its estimate grows.
4. Left and right frames are pooled into one sample (one limb, seen twice); the set is rescaled
   so that its median ratio to the table is 1 (lengths stay in the table's metres).
5. Blend with the table per link, in log length, by inverse variance:
   ``w = v_table / (v_table + v_footage)``, ``v_table = TABLE_CV**2`` (people and rigs differ
   from the table), ``v_footage = noise_rel**2 / n_eff + shortfall**2 + FOOTAGE_CV**2`` with
   ``noise_rel`` the smoothed length's noise as a share of the link's projected length,
   ``n_eff`` the link's independent observations (present frames / :data:`DECORRELATION_S`)
   and ``shortfall = 1 / ((n_eff + 1)(n_eff + 2))`` the foreshortening expected of the best of
   ``n_eff`` orientations (thin evidence: a few frames give w near 0).  A link with no present
   frame, or whose estimate is outside :data:`PLAUSIBLE` times the table (it was never near the
   image plane, or its 2D is wrong), takes the table (``w = 0``).

Pure numpy/scipy; no tuning to any clip: each constant's reason is in its docstring.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .lift import check_lengths, sequence_scale
from .refine import DEFAULT_FPS, detect_jumps, noise_level
from .skeleton import J, L, LINK_NAMES, LINKS, SYMMETRIC_LINKS, default_limb_lengths, symmetrise_lengths

WINDOW_S = 1.0
"""Scale window (seconds): a walker at 1.4 m/s 5 m or more from the camera changes its image
scale by under ~30% in a second, and a second holds several limbs near the image plane."""
SMOOTH_S = 0.1
"""Length averaging (seconds): a forearm swinging at 3 rad/s turns 0.15 rad in +-0.05 s, a
``1 - cos`` of about 1% at the image plane, while 3 frames at 30 fps cut the noise by 1.7."""
QUANTILE = 0.90
"""For directions spread over the sphere the share of time within angle a of the image plane
is sin(a): cos >= 0.98 holds 20% of the time, so the 90th percentile sits in the middle of that
pile (<= 2% short, and the noise spreading the pile moves its middle little), and up to 10% of
frames may carry gross 2D errors without reaching it."""
ITERATIONS = 3
"""Scale <-> lengths alternations.  The first moves links the table makes too short; further
ones change little (3 vs 6 alternations: 0.05% on truth 2D + 2 px, 0.5% on transferred 2D of
the 300- and 120-frame scenes), far below the estimate's own uncertainty (FOOTAGE_CV)."""
DECORRELATION_S = 0.5
"""Time after which a limb's orientation is a new sample (half a gait or swing cycle)."""
TABLE_CV = 0.10
"""Spread of a person's or rig's link length about the table (log scale): inter-individual
segment/stature ratios vary by 5-8% (Drillis & Contini; de Leva), and where a table and a rig
put joint centres (head, shoulder, hip) differs by as much again."""
FOOTAGE_CV = 0.03
"""Systematic uncertainty of the footage estimate (log scale): the quantile's foreshortening
bias (<= 2%, :data:`QUANTILE`) plus perspective (a link 5 cameras-depths away, ~2%)."""
PLAUSIBLE = 1.5
"""An estimate more than this factor from the table (after the common rescaling) is not a human
proportion: the link was never near the image plane (cos < 0.67, 48 degrees out of it the
whole time) or its 2D joints are wrong; it takes the table."""

JOINT_CENTRE = 0.015
"""Least 2D uncertainty of a joint (per coordinate) as a fraction of the figure's height: where
a joint centre lies inside a limb is itself uncertain by about a sixth of the limb's width,
~2.5 cm on a 1.7 m body (engine.reconstruct.CLICK_NOISE gives the same reasoning with a third)."""

_PAIRED = {k for pair in SYMMETRIC_LINKS for k in pair}
_GROUPS = [list(pair) for pair in SYMMETRIC_LINKS] + [[k] for k in range(L) if k not in _PAIRED]
"""Links of one length: a left/right pair is one limb seen twice as often, so its frames are
pooled before the quantile (a pair whose one side never nears the image plane still gets the
other side's evidence), rather than averaging two separate estimates."""


def _deconvolved_quantile(v: np.ndarray, noise: float) -> float:
    """:data:`QUANTILE` of the noise-free values behind noisy samples ``v (n,)``.

    Noise widens a distribution, so the noisy quantile overshoots: a link that never turns
    (its length constant) would read ``l + 1.28 noise``.  Under a Gaussian approximation the
    spread of the clean values is ``sqrt(spread**2 - noise**2)``; the quantile's distance from
    the median is shrunk by that ratio: no change when the link's own motion dominates (the pile
    at the image plane), the median when the spread is all noise.
    """
    med, q = np.median(v), np.quantile(v, QUANTILE)
    lo, hi = np.quantile(v, [0.158655, 0.841345])   # +-1 standard deviation, robust to outliers
    spread = 0.5 * (hi - lo)
    shrink = np.sqrt(max(0.0, 1.0 - (noise / spread) ** 2)) if spread > 0 else 0.0
    return float(med + (q - med) * shrink)


def _moving_mean(d: np.ndarray, m: int) -> np.ndarray:
    """(N, L) NaN-aware centred moving mean over m frames (odd); NaN where no sample."""
    if m <= 1:
        return d
    from scipy.ndimage import uniform_filter1d
    ok = np.isfinite(d)
    s = uniform_filter1d(np.where(ok, d, 0.0), m, axis=0, mode="constant")
    c = uniform_filter1d(ok.astype(np.float64), m, axis=0, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s / c
    # Only where the frame itself has the link: averaging must not invent observations.
    return np.where(ok & (c > 0), out, np.nan)


def _noise_px(x, conf, ok) -> float:
    """The 2D joints' noise level (px), at least :data:`JOINT_CENTRE` of the figure's height."""
    extent = np.where(ok, x[..., 1], np.nan)
    with np.errstate(invalid="ignore"):
        rows = ok.sum(1) >= 2
    height_px = float(np.nanmedian(np.nanmax(extent[rows], 1) - np.nanmin(extent[rows], 1))) if rows.any() else 0.0
    # Jitter misses errors that persist over frames (a transferred joint off by the same
    # pixels for a while), so never assume joints better placed than a joint centre is
    # defined: JOINT_CENTRE of the figure's height.
    return max(noise_level(x, np.where(ok, conf, 0.0), height_px), JOINT_CENTRE * height_px)


def estimate_from_2d(joints_2d, confidence, fps=None, table=None, noise_px=None, jumps=True):
    """Relative limb lengths from 2D joints over a sequence, blended with the table.

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
        Pixels; NaN allowed where ``confidence`` is 0.
    confidence : ndarray of shape (N, J)
        In [0, 1]; a link is used on frames where both its ends are above 0.
    fps : float, optional
        Frame rate; default :data:`engine.refine.DEFAULT_FPS`.
    table : array_like of shape (L,), optional
        Prior lengths; default :func:`engine.skeleton.default_limb_lengths`.
    noise_px : float, optional
        2D noise (pixels, per coordinate); default estimated from the joints' jitter.
    jumps : bool
        Leave out 2D jumps (:func:`engine.refine.detect_jumps`); False for frames that are not a
        sequence (keyframes far apart, clicked by a person).

    Returns
    -------
    lengths : ndarray of shape (L,)
        Positive, left/right equal, in the table's units: the footage estimate is rescaled to
        a median ratio of 1 to the table before the blend, so a fallback link is the table's.
    info : dict
        ``footage (L,)`` the raw symmetrised estimate (NaN where none), ``weight (L,)`` its
        share in the blend, ``frames (L,)`` present frames per link (pooled left/right),
        ``fallback (L,) bool`` the table was taken, ``implausible (L,) bool``,
        ``noise_px`` float, ``scale (N,)`` pixels per table metre.

    Raises
    ------
    EngineError
        Bad shapes, or no frame with a link with both ends present.
    """
    x = np.asarray(joints_2d, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (J, 2):
        raise EngineError(f"2D joints have shape {x.shape}, expected (N, {J}, 2)")
    n = len(x)
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.shape != (n, J):
        raise EngineError(f"confidence has shape {conf.shape}, expected ({n}, {J})")
    table = check_lengths(default_limb_lengths() if table is None else table)
    fps = DEFAULT_FPS if fps is None else float(fps)
    if not fps > 0:
        raise EngineError(f"fps must be positive, got {fps!r}")

    ok = (np.nan_to_num(conf) > 0) & np.isfinite(x).all(-1)
    both = ok[:, LINKS[:, 0]] & ok[:, LINKS[:, 1]]                          # (N, L)
    if not both.any():
        raise EngineError("no frame has a link with both ends in 2D: limb lengths cannot be estimated")
    sigma = float(_noise_px(x, conf, ok) if noise_px is None else noise_px)
    # Gross 2D errors (section 7's jumps) would read as long links: leave those joints out.
    if jumps:
        ok &= ~detect_jumps(x, np.where(ok, conf, 0.0), fps, sigma)
    both = ok[:, LINKS[:, 0]] & ok[:, LINKS[:, 1]]
    if not both.any():
        raise EngineError("no frame has a link with both ends in 2D: limb lengths cannot be estimated")

    xz = np.where(ok[..., None], x, 0.0)
    d_raw = np.linalg.norm(xz[:, LINKS[:, 1]] - xz[:, LINKS[:, 0]], axis=-1)
    d_raw = np.where(both, d_raw, np.nan)
    m = max(1, int(round(SMOOTH_S * fps)) | 1)
    d = _moving_mean(d_raw, m)
    # Remove the noise's mean inflation of a length (Rayleigh-like bias), which dominates short links.
    d = np.sqrt(np.clip(d ** 2 - 4.0 * sigma ** 2 / m, 0.0, None))

    window = max(1, int(round(WINDOW_S * fps)))
    lengths = table.copy()
    for _ in range(ITERATIONS):
        s = sequence_scale(x, ok.astype(np.float64), lengths, sigma, window)       # (N,)
        r = d / s[:, None]
        noise_r = np.sqrt(2.0 / m) * sigma / float(np.median(s))   # a smoothed length's noise
        est = np.full(L, np.nan)
        for group in _GROUPS:
            v = r[:, group].ravel()
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                est[group] = _deconvolved_quantile(v, noise_r)
        # Links without evidence keep the current value while iterating.
        lengths = np.where(np.isfinite(est), est, lengths)
        lengths = lengths / np.exp(np.median(np.log(lengths / table)))

    frames = both.sum(0).astype(np.int64)
    for a, b in SYMMETRIC_LINKS:
        frames[a] = frames[b] = frames[a] + frames[b]
    seen = frames > 0
    has = np.isfinite(est)
    footage = np.where(seen & has, lengths, np.nan)

    ratio = footage / table
    implausible = seen & has & ((ratio > PLAUSIBLE) | (ratio < 1.0 / PLAUSIBLE))
    s_med = float(np.median(s))
    noise_rel = np.sqrt(2.0 / m) * sigma / np.maximum(s_med * np.nan_to_num(footage, nan=1.0), 1e-12)
    n_eff = frames / max(1.0, DECORRELATION_S * fps)
    # Foreshortening left over when few orientations were seen: of n independent directions
    # spread over the sphere (sin(elevation) uniform) the one nearest the image plane is
    # short by about E[min u^2] / 2 = 1 / ((n + 1)(n + 2)) in log length.
    shortfall = 1.0 / ((n_eff + 1.0) * (n_eff + 2.0))
    with np.errstate(divide="ignore"):
        v_foot = np.where(n_eff > 0, noise_rel ** 2 / np.maximum(n_eff, 1e-12), np.inf) \
            + shortfall ** 2 + FOOTAGE_CV ** 2
    weight = TABLE_CV ** 2 / (TABLE_CV ** 2 + v_foot)
    weight = np.where(seen & has & ~implausible, weight, 0.0)
    log_l = weight * np.log(np.where(weight > 0, footage, 1.0)) + (1.0 - weight) * np.log(table)
    out = np.exp(log_l)
    # The blend rescales nothing on its own; keep the table's unit for the result too.
    out = symmetrise_lengths(out)
    info = {
        "footage": footage, "weight": weight, "frames": frames, "fallback": weight == 0.0,
        "implausible": implausible, "noise_px": sigma, "scale": s,
        "link_names": LINK_NAMES,
    }
    return check_lengths(out), info
