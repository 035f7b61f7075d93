"""Fitting the smooth estimate to every frame's 2D joints (paper section 6.2, Fig. 9; section 7).

Objective.  ``E = sum_tj c_tj |s_t * X_tj[:2] - x_tj|^2``: scaled orthographic projection with
a per-frame scale ``s_t`` (pixels per length unit); the image-plane translation is part of the
root position (``pixel = s_t * (x, y)`` in the caller's centred pixels).  ``c_tj`` is the joint's
confidence; confidence 0 (or NaN 2D) means missing.  Limb lengths never change: both solvers
return poses rebuilt along the link tree from the pelvis with the given lengths.

Two solvers:

``"paper"``
    Fig. 9 as stated.  Step 1 fits each frame's scale and translation (robust, no rotation:
    the key poses are already in the camera frame).  Then gradient descent on ``E`` with
    ``lambda = 0.2`` in coordinates normalised by the scale (so ``lambda`` is dimensionless:
    each step moves a joint's projection 40% of the way to its 2D joint), after each step a
    low-pass filter of every joint's trajectory and a reset of every limb to its length along
    the tree from the pelvis, until the largest joint move is below ``tol``.  Missing and
    outlying 2D joints are replaced by the projection of the smooth initial estimate, which
    is what the paper falls back to.

``"lsq"``
    Robust nonlinear least squares over every link's direction (two tangent-plane coordinates
    about the initial direction, so lengths are exact and there is no gauge freedom), the
    log-scale and translation of every frame, with residuals: the data term, a
    second-difference smoothness term on the 3D joints, scale and translation, and a
    prior towards the smooth initial estimate (which carries the key poses' depth ordering and
    is what frames without 2D fall back to).  Huber loss on each 2D joint; an analytic, banded
    sparse Jacobian; Levenberg-Marquardt steps solved by a banded Cholesky factorisation
    (:func:`scipy.linalg.solveh_banded`).  ``scipy.optimize.least_squares`` was tried first:
    its only sparse trust-region solver (lsmr) needed 10-50x longer on this ill-conditioned,
    smoothness-coupled system.  Solved in overlapping windows so cost and memory grow
    linearly with N.

Smoothness, from principles: the joint trajectories of human movement have little power above
about 6 Hz, the cut-off D. A. Winter recommends for low-pass filtering raw marker data of
walking (Biomechanics and Motor Control of Human Movement, 4th ed., Wiley 2009).  The paper solver's filter is a 2nd-order Butterworth at that cut-off; the
lsq smoothness weight is that of the Whittaker smoother with the same half-power frequency,
``lambda = 1 / (2 sin(pi fc / fs))**4``.

Outliers (section 7): a 2D joint that jumps away from its own temporal median by more than
``OUTLIER_Z`` robust standard deviations of that joint is treated as missing; after the lsq
fit, joints whose reprojection residual is an outlier of the fit are removed too and the fit
repeated.  Both tests' scale is at least the orthographic model's own error
(:data:`MODEL_ERROR`).  Their frames then follow the smooth neighbours (interpolation).
"""
from __future__ import annotations

import contextlib
import ctypes
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.linalg import solveh_banded
from scipy.signal import butter, sosfiltfilt

from . import EngineError
from .geometry import fit_similarity
from .lift import check_lengths, forward_kinematics, link_directions
from .progress import report
from .skeleton import J, JOINT_NAMES, L, LINKS, ROOT

PAPER_STEP = 0.2
"""The paper's lambda."""
CUTOFF_HZ = 6.0
"""Low-pass cut-off for joint trajectories (Winter 2009)."""
DEFAULT_FPS = 25.0
"""Assumed frame rate when none is given (PAL, the paper's footage)."""
PRIOR_WEIGHT = 0.3
"""lsq: weight of the pull towards the smooth estimate relative to a 2D joint's: clearly
weaker, so the 2D joints rule what they see, while the smooth estimate keeps what they cannot
(depth, frames without 2D).  Chosen among 0.1, 0.3, 1 and the data-driven ``"auto"``
(:func:`prior_weights`) on two scenes (measured PA-MPJPE / sequence MPJPE, mm): the
120-frame small scene with the transfer stage's 2D, 98.9/128.7, 91.3/128.1, 90.7/129.8,
97.7/129.4 (smooth estimate alone 91.8/131.3); the 300-frame scene with truth 2D + 2 px,
77.6/116.6, 76.4/127.5, 78.9/135.8, 77.1/133.1 (alone 85.3/142.6).  0.1 lets the fit trade
depth for 2D noise, 1 keeps key-pose errors."""
PRIOR_MAX = 3.0
"""lsq, ``prior_weight="auto"``: the pull never weighs more than 3 2D joints' worth."""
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
model's, not outliers.  Measured (lsq, footage lengths): the bench runs' transfer 2D, PA-MPJPE
83.3/71.0/55.3/63.4/81.5 -> 82.1/70.6/54.5/63.2/80.7 mm (cmu_002_07, cmu_005_02, cmu_006_02,
cmu_002_05, long_1800); exact truth 2D on every frame (cmu_002_07) 69.6 -> 64.4 mm, with 1234
-> 270 joints rejected.  Also raising the Huber threshold to it gave 56.8 mm on exact 2D but
0.2-3 mm worse on four of the five transfer runs, so the fit keeps the noise level."""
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


def solve_paper(initial, joints_2d, confidence, lengths, fps=None, step=PAPER_STEP, tol=1e-3,
                max_iter=500, progress=None):
    """The paper's Fig. 9 iteration (module docstring).

    Parameters
    ----------
    initial : ndarray of shape (N, J, 3)
        Smooth initial estimate (valid skeleton).
    joints_2d : ndarray of shape (N, J, 2)
        Centred pixels; ignored where ``confidence`` is 0.
    confidence : ndarray of shape (N, J)
    lengths : ndarray of shape (L,)
    fps : float, optional
    step : float
        lambda.
    tol : float
        Stop when no joint moves more than ``tol * person height`` in an iteration (0.1%:
        under a pixel for any person under 1000 px tall).  The length reset lets depths
        creep slowly afterwards (measured: 24 iterations to 1e-3, 550 to 1e-4, for a 0.1 px
        gain), so a tighter tolerance costs far more than it brings.
    max_iter : int
    progress : callable, optional

    Returns
    -------
    joints_3d : ndarray of shape (N, J, 3)
        Pelvis at ``z = 0``; ``pixel = scale * (x, y)``.
    scale : ndarray of shape (N,)
    iterations : int
    """
    x3, x2, conf = _check(initial, joints_2d, confidence)
    lengths = check_lengths(lengths)
    fps = DEFAULT_FPS if fps is None else float(fps)
    scale, offset, _ = fit_placement(x3, x2, conf)
    scale, offset = _lowpass(scale, fps), _lowpass(offset, fps)
    root_xy = offset / scale[:, None]
    # Pose relative to the fitted placement, in length units; targets likewise.
    pose = x3 - x3[:, [ROOT]]
    pose[..., :2] += root_xy[:, None]
    target = np.where(conf[..., None] > 0, x2 / scale[:, None, None], pose[..., :2])
    height = person_height(lengths)
    it = 0
    for it in range(1, max_iter + 1):
        prev = pose
        grad = 2.0 * (pose[..., :2] - target)               # dE/dX in normalised coordinates
        pose = pose.copy()
        pose[..., :2] -= step * grad
        pose = _reset_lengths(_lowpass(pose, fps), lengths)
        move = np.abs(pose - prev).max()
        if it % 20 == 0:
            report(progress, it, max_iter, "refining (paper)")
        if move < tol * height:
            break
    pose[..., 2] -= pose[:, [ROOT], 2]
    return pose, scale, it


# ---------------------------------------------------------------------------------------------
# lsq solver

def _tangent_basis(d):
    """Two unit vectors orthogonal to each unit vector ``d`` (..., 3), and to each other."""
    helper = np.where(np.abs(d[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(d, e1)


class _Problem:
    """One window of the lsq problem; variables per frame: (a, b) per link, log-scale, (tx, ty)."""

    NV = 2 * L + 3

    def __init__(self, d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref):
        self.n = n = d0.shape[0]
        self.d0, self.pose0, self.s0, self.off0 = d0, pose0, s0, off0
        self.e1, self.e2 = _tangent_basis(d0)
        self.x2, self.sw = x2, np.sqrt(w)
        self.lengths = lengths
        self.ws, self.sigma, self.s_ref = ws, sigma, s_ref
        self.wp = np.broadcast_to(np.asarray(wp, dtype=np.float64), (n,))[:, None, None]
        self.h_px = person_height(lengths) * s_ref
        self._build_structure()

    def unpack(self, theta):
        v = theta.reshape(self.n, self.NV)
        ab = v[:, :2 * L].reshape(self.n, L, 2)
        return ab, v[:, 2 * L], v[:, 2 * L + 1:]

    def directions(self, ab):
        v = self.d0 + ab[..., :1] * self.e1 + ab[..., 1:] * self.e2
        norm = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / norm, norm

    def pose(self, theta):
        ab, ls, dt = self.unpack(theta)
        d, _ = self.directions(ab)
        return forward_kinematics(np.zeros((self.n, 3)), d, self.lengths), self.s0 * np.exp(ls), self.off0 + dt

    def residuals(self, theta):
        ab, ls, dt = self.unpack(theta)
        d, _ = self.directions(ab)
        P = forward_kinematics(np.zeros((self.n, 3)), d, self.lengths)
        s = self.s0 * np.exp(ls)
        off = self.off0 + dt
        k = self.s_ref / self.sigma
        data = self.sw[..., None] * (s[:, None, None] * P[..., :2] + off[:, None] - self.x2) / self.sigma
        sp = self.ws * k * (P[:-2] - 2 * P[1:-1] + P[2:])
        ss = self.ws * (self.h_px / self.sigma) * (ls[:-2] - 2 * ls[1:-1] + ls[2:])
        so = self.ws / self.sigma * (dt[:-2] - 2 * dt[1:-1] + dt[2:] + self.off0[:-2] - 2 * self.off0[1:-1] + self.off0[2:])
        pr = self.wp * k * (P - self.pose0)
        return np.concatenate([data.ravel(), sp.ravel(), ss.ravel(), so.ravel(), pr.ravel()])

    def _build_structure(self):
        """Row/column index pattern of the Jacobian (fixed), in the order values are produced."""
        n, NV = self.n, self.NV
        jj, kk = np.nonzero(_ANCESTOR)                       # (pairs,) joint j depends on link k
        self._pairs = (jj, kk)
        rows, cols = [], []
        r0 = 0
        t = np.arange(n)
        # data rows (t, j, c): link params (2 per link on the path), log-scale, offset c
        row = r0 + (t[:, None, None] * J + jj[None, :, None]) * 2 + np.arange(2)[None, None, :]  # (n,P,2)
        for q in range(2):                                   # a, b of link k
            rows.append(row)
            cols.append(np.broadcast_to((t[:, None] * NV + 2 * kk[None, :] + q)[..., None], row.shape))
        rows.append((r0 + (t[:, None, None] * J + np.arange(J)[None, :, None]) * 2 + np.arange(2)).ravel())
        cols.append(np.broadcast_to((t * NV + 2 * L)[:, None, None], (n, J, 2)).ravel())
        rows.append((r0 + (t[:, None, None] * J + np.arange(J)[None, :, None]) * 2 + np.arange(2)).ravel())
        cols.append(np.broadcast_to((t[:, None, None] * NV + 2 * L + 1 + np.arange(2)), (n, J, 2)).ravel())
        r0 += n * J * 2
        # smoothness of the pose rows (t, j, c) for t in 0..n-3, depending on frames t, t+1, t+2
        m = max(n - 2, 0)
        tm = np.arange(m)
        prow = r0 + (tm[:, None, None] * J + jj[None, :, None]) * 3 + np.arange(3)    # (m,P,3)
        for off in range(3):
            for q in range(2):
                rows.append(prow)
                cols.append(np.broadcast_to(((tm + off)[:, None] * NV + 2 * kk[None, :] + q)[..., None], prow.shape))
        r0 += m * J * 3
        for off in range(3):                                 # log-scale smoothness
            rows.append(r0 + tm)
            cols.append((tm + off) * NV + 2 * L)
        r0 += m
        for off in range(3):                                 # offset smoothness
            rows.append(r0 + tm[:, None] * 2 + np.arange(2))
            cols.append((tm + off)[:, None] * NV + 2 * L + 1 + np.arange(2))
        r0 += m * 2
        prow2 = r0 + (t[:, None, None] * J + jj[None, :, None]) * 3 + np.arange(3)     # prior (n,P,3)
        for q in range(2):
            rows.append(prow2)
            cols.append(np.broadcast_to((t[:, None] * NV + 2 * kk[None, :] + q)[..., None], prow2.shape))
        r0 += n * J * 3
        self.n_rows = r0
        rows = np.concatenate([np.ravel(r) for r in rows])
        cols = np.concatenate([np.ravel(c) for c in cols])
        # The pattern never changes: sort it into CSR order once, then only values move.
        self._order = np.lexsort((cols, rows))
        self._indices = cols[self._order].astype(np.int32)
        self._indptr = np.searchsorted(rows[self._order], np.arange(r0 + 1)).astype(np.int32)

    def jacobian(self, theta):
        n = self.n
        ab, ls, dt = self.unpack(theta)
        d, norm = self.directions(ab)
        jj, kk = self._pairs
        # dd/da = (I - d d^T) e1 / |v|, likewise for b: (n, L, 2 params, 3)
        dd = []
        for e in (self.e1, self.e2):
            dd.append((e - d * np.sum(d * e, axis=-1, keepdims=True)) / norm)
        dd = np.stack(dd, axis=2)                                     # (n, L, 2, 3)
        dP = dd * self.lengths[None, :, None, None]                   # dP_j/d(a,b)_k for k on path
        s = self.s0 * np.exp(ls)
        P = forward_kinematics(np.zeros((n, 3)), d, self.lengths)
        k = self.s_ref / self.sigma
        vals = []
        sw = self.sw[:, jj]                                           # (n, P)
        for q in range(2):
            vals.append(sw[..., None] * s[:, None, None] * dP[:, kk, q, :2] / self.sigma)
        sjw = self.sw[..., None] / self.sigma
        vals.append((sjw * s[:, None, None] * P[..., :2]).ravel())
        vals.append(np.broadcast_to(sjw, (n, J, 2)).ravel())
        m = max(n - 2, 0)
        for off, c in zip(range(3), (1.0, -2.0, 1.0)):
            for q in range(2):
                vals.append(self.ws * k * c * dP[off:off + m][:, kk, q, :])
        for c in (1.0, -2.0, 1.0):
            vals.append(np.full(m, self.ws * (self.h_px / self.sigma) * c))
        for c in (1.0, -2.0, 1.0):
            vals.append(np.full((m, 2), self.ws / self.sigma * c))
        for q in range(2):
            vals.append(self.wp * k * dP[:, kk, q, :])  # (n,1,1) * (n,P,3)
        vals = np.concatenate([np.ravel(v) for v in vals])[self._order]
        jac = sparse.csr_matrix((vals, self._indices, self._indptr), shape=(self.n_rows, n * self.NV))
        jac.has_canonical_format = True
        return jac


_BLAS_LIBS = None


def _blas_set_threads_functions():
    """``openblas_set_num_threads_local`` of the OpenBLAS builds scipy/numpy ship, if any."""
    global _BLAS_LIBS
    if _BLAS_LIBS is None:
        import numpy
        import scipy
        found = []
        for pkg in (scipy, numpy):
            libs = Path(pkg.__file__).resolve().parent.parent / f"{pkg.__name__}.libs"
            for path in sorted(libs.glob("*openblas*")) if libs.is_dir() else []:
                try:
                    fn = ctypes.CDLL(str(path)).openblas_set_num_threads_local
                except (OSError, AttributeError):
                    continue
                fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
                found.append(fn)
        _BLAS_LIBS = found
    return _BLAS_LIBS


@contextlib.contextmanager
def _single_threaded_blas():
    """Run LAPACK on one thread (this thread only), restoring the setting afterwards.

    The banded factorisations here are small (a band of ~80); OpenBLAS splits their blocks
    over threads, and on a busy machine the threads' synchronisation made each solve ~100x
    slower (3.5 s instead of 0.04 s measured on the 2-core build machine).  Without an
    OpenBLAS that exposes the call (another BLAS, another platform) nothing changes.
    """
    fns = _blas_set_threads_functions()
    old = [fn(1) for fn in fns]
    try:
        yield
    finally:
        for fn, n in zip(fns, old):
            fn(n)


def _robust_cost(r, n_data):
    """Huber on each 2D joint's residual (data rows, pairs), squares elsewhere."""
    rd = np.hypot(r[:n_data:2], r[1:n_data:2])
    c = HUBER_Z
    data = np.where(rd <= c, rd ** 2, 2 * c * rd - c ** 2).sum()
    return data + np.sum(r[n_data:] ** 2)


def _levenberg_marquardt(prob, max_iter, tol=1e-2):
    """Minimise the robust cost of ``prob`` from zero: Levenberg-Marquardt with IRLS (Huber).

    Stops when a step lowers the cost by less than ``tol`` (1%): from the smooth estimate
    the cost falls ~8x in three steps and then creeps (measured on the 300-frame scene:
    2e4 -> 9.4e3 -> 9.0e3 over steps 2-9) while the 3D error no longer improves, since what is
    left is fitting 2D noise with depth changes the 2D cannot see.

    Each step solves the damped normal equations by a banded Cholesky factorisation
    (:func:`scipy.linalg.solveh_banded`): variables are stored frame by frame and every
    residual touches at most three consecutive frames, so the system is banded and the solve
    is linear in the window length, where an iterative solver (least_squares' lsmr) needs
    hundreds of products per step on this ill-conditioned (smoothness-coupled) system.
    """
    n_data = prob.n * J * 2
    theta = np.zeros(prob.n * prob.NV)
    r = prob.residuals(theta)
    cost = _robust_cost(r, n_data)
    mu = 1e-2
    it = 0
    for it in range(1, max_iter + 1):
        jac = prob.jacobian(theta)
        rd = np.hypot(r[:n_data:2], r[1:n_data:2])
        sw = np.ones(len(r))
        sw[:n_data] = np.repeat(np.sqrt(np.minimum(1.0, HUBER_Z / np.maximum(rd, 1e-12))), 2)
        jac.data *= np.repeat(sw, np.diff(jac.indptr))      # rows scaled by sqrt(IRLS weight)
        A = (jac.T @ jac).tocoo()
        g = jac.T @ (sw * r)
        # Frame-major variables make A banded: store its upper band for LAPACK's Cholesky.
        up = A.row <= A.col
        u = int((A.col[up] - A.row[up]).max())
        band = np.zeros((u + 1, A.shape[0]))
        band[u + A.row[up] - A.col[up], A.col[up]] = A.data[up]
        diag = band[u].copy()
        improved = False
        while mu < 1e10:
            damped = band.copy()
            damped[u] += mu * (diag + 1e-9)
            try:
                with _single_threaded_blas():
                    step = solveh_banded(damped, -g, check_finite=False)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            r_new = prob.residuals(theta + step)
            c_new = _robust_cost(r_new, n_data)
            if np.isfinite(c_new) and c_new < cost:
                improved = True
                break
            mu *= 10.0
        if not improved:
            break
        theta = theta + step
        done = cost - c_new < tol * cost
        r, cost, mu = r_new, c_new, max(mu / 3.0, 1e-12)
        if done:
            break
    return theta, it


def _solve_window(d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref, max_iter):
    prob = _Problem(d0, pose0, s0, off0, x2, w, lengths, ws, wp, sigma, s_ref)
    theta, iters = _levenberg_marquardt(prob, max_iter)
    P, s, off = prob.pose(theta)
    return P, s, off, iters


def prior_weights(initial, joints_2d, confidence, sigma_px, fps) -> np.ndarray:
    """How much to trust the smooth estimate in each frame, from its own fit to the 2D joints.

    The prior is a Gaussian around the smooth estimate whose spread is what the 2D data says
    the estimate is off by: per frame, the robust per-coordinate variance of the estimate's
    reprojection residual (after the scale/translation fit) minus the noise variance, the
    median over about 1 s.  Its weight relative to a 2D joint is then ``sigma_px / spread``:
    near exact key poses the estimate is held (depth the 2D cannot see is not traded for
    noise); far from them the 2D data rule.  Capped at :data:`PRIOR_MAX`.

    Returns
    -------
    ndarray of shape (N,)
    """
    s, off, _ = fit_placement(initial, joints_2d, confidence)
    rel = initial[..., :2] - initial[:, [ROOT], :2]
    r2 = np.sum((s[:, None, None] * rel + off[:, None] - joints_2d) ** 2, axis=-1)
    r2 = np.where(confidence > 0, r2, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # frames without 2D
        var = np.nanmedian(r2, axis=1) / (2.0 * np.log(2.0))   # median |r|^2 of a 2D Gaussian
    t = np.arange(len(var))
    ok = np.isfinite(var)
    var = np.interp(t, t[ok], var[ok]) if ok.any() else np.full(len(var), sigma_px ** 2)
    half = max(1, int(round(0.5 * fps)))
    var = _temporal_median(var[:, None, None], np.ones((len(var), 1), bool), half)[:, 0, 0]
    spread = np.sqrt(np.maximum(var - sigma_px ** 2, (sigma_px / PRIOR_MAX) ** 2))
    return sigma_px / spread


def solve_lsq(initial, joints_2d, confidence, lengths, fps=None, prior_weight=PRIOR_WEIGHT,
              sigma_px=None, window=WINDOW, max_iter=10, start=None, only=None, progress=None):
    """Least-squares fit of the skeleton to the 2D joints (module docstring).

    Parameters
    ----------
    initial : ndarray of shape (N, J, 3)
        Smooth initial estimate, also the prior.
    joints_2d : ndarray of shape (N, J, 2)
        Centred pixels; ignored where ``confidence`` is 0.
    confidence : ndarray of shape (N, J)
    lengths : ndarray of shape (L,)
    fps : float, optional
    prior_weight : float, ndarray of shape (N,), or "auto"
        Weight of the pull towards ``initial`` relative to a 2D joint (:data:`PRIOR_WEIGHT`);
        "auto": per frame from the data (:func:`prior_weights`).
    sigma_px : float, optional
        2D noise level; default :func:`noise_level`.
    window : int
        Frames per least-squares problem; each is solved with at least 1 s (or an eighth of
        a window) of its neighbours on both sides and only its centre is kept, so the seams
        see both neighbours.
    max_iter : int
        Levenberg-Marquardt iteration cap per window.
    start : ndarray of shape (N, J, 3), optional
        Where to start the search (default ``initial``); the prior stays ``initial``.
    only : ndarray of shape (N,), bool, optional
        Solve only the windows holding one of these frames; the others are returned as
        ``nan`` (the caller keeps what it had), ``info["solved"]`` says which frames were.
    progress : callable, optional

    Returns
    -------
    joints_3d : ndarray of shape (N, J, 3)
        Pelvis ``z = 0``, ``pixel = scale * (x, y)``.
    scale : ndarray of shape (N,)
    info : dict
        ``sigma_px``, ``iterations`` (summed over windows), ``solved (N,) bool``.
    """
    x3, x2, conf = _check(initial, joints_2d, confidence)
    lengths = check_lengths(lengths)
    fps = DEFAULT_FPS if fps is None else float(fps)
    n = x3.shape[0]
    x0 = x3 if start is None else _check(start, x2, conf)[0]
    s0, off0, _ = fit_placement(x0, x2, conf)
    s0 = np.maximum(_lowpass(s0, fps), 1e-9 * np.median(s0))
    off0 = _lowpass(off0, fps)
    pose0 = x3 - x3[:, [ROOT]]
    d0 = link_directions(x0)
    s_ref = float(np.median(s0))
    height_px = person_height(lengths) * s_ref
    sigma = noise_level(x2, conf, height_px) if sigma_px is None else float(sigma_px)
    ws = smoothness_weight(fps)
    if isinstance(prior_weight, str):
        if prior_weight != "auto":
            raise EngineError(f"prior_weight must be a number or 'auto', got {prior_weight!r}")
        wp = prior_weights(x3, x2, conf, sigma, fps)
    else:
        wp = np.broadcast_to(np.asarray(prior_weight, dtype=np.float64), (n,))

    core = max(8, int(window))
    pad = max(int(np.ceil(fps)), core // 8)   # >= 1 s: far beyond the smoother's reach
    P = np.empty((n, J, 3))
    scale = np.empty(n)
    off = np.empty((n, 2))
    nfev = 0
    starts = list(range(0, n, core))
    solved = np.zeros(n, bool)
    P[:], scale[:], off[:] = np.nan, np.nan, np.nan
    for i, a in enumerate(starts):
        b = min(a + core, n)
        lo, hi = max(0, a - pad), min(n, b + pad)
        if only is not None and not np.asarray(only)[lo:hi].any():
            continue
        solved[a:b] = True
        # Seam continuity: the left padding starts from what the previous window solved.
        d_init = d0[lo:hi].copy()
        if a > 0 and solved[a - 1]:
            d_init[:a - lo] = link_directions(P[lo:a])
        Pw, sw_, ow, nf = _solve_window(d_init, pose0[lo:hi], s0[lo:hi], off0[lo:hi], x2[lo:hi],
                                        conf[lo:hi], lengths, ws, wp[lo:hi], sigma, s_ref, max_iter)
        P[a:b], scale[a:b], off[a:b] = Pw[a - lo:b - lo], sw_[a - lo:b - lo], ow[a - lo:b - lo]
        nfev += nf
        report(progress, i + 1, len(starts), "refining (lsq)")
    joints = P.copy()
    joints[..., :2] += (off / scale[:, None])[:, None, :]
    return joints, scale, {"sigma_px": sigma, "iterations": nfev, "solved": solved}


def reprojection_outliers(joints_3d, scale, joints_2d, confidence, sigma_px) -> np.ndarray:
    """(N, J) bool: 2D joints the fitted skeleton cannot reach, beyond OUTLIER_Z noise levels.

    The scale of the residuals is the larger of ``sigma_px`` and their own robust spread
    (median Rayleigh radius), so a fit that is systematically loose does not flag everything.
    """
    r = np.linalg.norm(scale[:, None, None] * joints_3d[..., :2] - joints_2d, axis=-1)
    valid = confidence > 0
    spread = np.median(r[valid]) / 1.1774 if valid.any() else 0.0
    return valid & (r > OUTLIER_Z * max(sigma_px, spread))


def refine(initial, joints_2d, confidence, lengths, solver="lsq", fps=None, progress=None):
    """Fit the smooth estimate to the 2D joints with outlier rejection (sections 6.2 and 7).

    Parameters
    ----------
    initial : ndarray of shape (N, J, 3)
    joints_2d : ndarray of shape (N, J, 2)
        Centred pixels.
    confidence : ndarray of shape (N, J)
    lengths : ndarray of shape (L,)
    solver : {"lsq", "paper"}
    fps : float, optional
    progress : callable, optional

    Returns
    -------
    dict
        ``joints_3d (N, J, 3)``, ``scale (N,)``, ``outlier (N, J) bool`` (2D joints treated as
        missing), ``sigma_px``, ``seconds``, ``iterations``.
    """
    if solver not in ("lsq", "paper"):
        raise EngineError(f"unknown solver {solver!r}; choose 'lsq' or 'paper'")
    t0 = time.perf_counter()
    x3, x2, conf = _check(initial, joints_2d, confidence)
    lengths = check_lengths(lengths)
    fps = DEFAULT_FPS if fps is None else float(fps)
    s0, _, _ = fit_placement(x3, x2, conf)
    height_px = person_height(lengths) * float(np.median(s0))
    sigma = noise_level(x2, conf, height_px)
    # Outliers are judged against the model's own error as well as the noise.
    sigma_out = max(sigma, MODEL_ERROR * height_px)
    outlier = detect_jumps(x2, conf, fps, sigma_out)
    use = np.where(outlier, 0.0, conf)
    if solver == "paper":
        joints, scale, iters = solve_paper(x3, x2, use, lengths, fps=fps, progress=progress)
    else:
        joints, scale, info = solve_lsq(x3, x2, use, lengths, fps=fps, sigma_px=sigma, progress=progress)
        iters = info["iterations"]
        more = reprojection_outliers(joints, scale, x2, use, sigma_out)
        if more.any():
            outlier |= more
            use = np.where(outlier, 0.0, conf)
            # Re-solve only the windows that lost a joint: the others see the same data and
            # would start where they ended.
            again, s2, info = solve_lsq(x3, x2, use, lengths, fps=fps, sigma_px=sigma, start=joints,
                                        only=more.any(axis=1), progress=progress)
            joints = np.where(info["solved"][:, None, None], again, joints)
            scale = np.where(info["solved"], s2, scale)
            iters += info["iterations"]
    return {"joints_3d": joints, "scale": scale, "outlier": outlier, "sigma_px": sigma,
            "seconds": time.perf_counter() - t0, "iterations": iters}
