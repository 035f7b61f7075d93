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
    is what frames without 2D fall back to).  Each is one block of :mod:`.terms` that
    declares its rows, residuals and Jacobian; a new term (a pose prior, foot contact) is
    one new block passed as ``extra_terms``.  Huber loss on each 2D joint; an analytic, banded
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

Modules: :mod:`.common` (constants, checks, noise, jumps, placement), :mod:`.paper`
(``"paper"``), :mod:`.terms` (the lsq residual blocks and their interface), :mod:`.lsq`
(``"lsq"``), :mod:`.blas` (LAPACK on one thread), :mod:`.driver` (:func:`refine`).
"""
from .common import (  # noqa: F401
    CUTOFF_HZ, DEFAULT_FPS, HUBER_Z, MODEL_ERROR, NOISE_FLOOR, OUTLIER_Z, PAPER_STEP, PRIOR_WEIGHT, WINDOW,
    detect_jumps, fit_placement, noise_level, person_height, smoothness_weight)
from .driver import refine, reprojection_outliers  # noqa: F401
from .lsq import solve_lsq  # noqa: F401
from .paper import solve_paper  # noqa: F401
from .terms import Term, default_terms  # noqa: F401
