"""The paper's solver (Fig. 9): gradient steps, a low-pass filter and a limb-length reset per iteration."""
from __future__ import annotations

import numpy as np

from ..lift import check_lengths
from ..progress import report
from ..skeleton import ROOT
from .common import DEFAULT_FPS, PAPER_STEP, _check, _lowpass, _reset_lengths, fit_placement, person_height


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
        creep slowly afterwards, so a tighter tolerance costs far more than it brings
        (BENCHMARKS.md, "Refinement").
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
