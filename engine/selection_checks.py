"""Checks on a keyframe selection that a person should hear about.

One keyframe for a whole clip of a moving person means the same-pose threshold beta admits
every pair of frames: the flagged frames pushed it up (a set-up frame that shows the head
from behind loses the subject on many frames), or the person barely moves.  The analysis then
says so, with the figures to decide which, instead of handing over one frame to annotate.
"""
from __future__ import annotations

import numpy as np

from .keyframes import choose_beta

MIN_FRAMES_FOR_CHECK = 2
"""The check applies to clips longer than this many interpolation spans T."""
MOVING_SHARE = 0.5
"""A clip shows motion when at least this share of its measured frame pairs differ by more
than the measured frames' own beta (by its definition about 10% do for a still subject)."""


def collapse_warnings(keysets: dict, C: dict, valid: np.ndarray, fps: float, beta_given: bool = False) -> list:
    """Warnings for parts whose selection collapsed to one keyframe on a clip with motion.

    Parameters
    ----------
    keysets : dict of str -> KeyframeSet
        Per part, the selection.
    C : dict of str -> ndarray of shape (N, N)
        Per part, the direct distance matrix C.
    valid : ndarray of shape (N,), bool
        Frames measured (no flag).
    fps : float
    beta_given : bool
        The person chose beta (the advice then says to lower it).

    Returns
    -------
    list of str
        One message per collapsed part: why, and what to do.

    Examples
    --------
    >>> import numpy as np
    >>> from keypose.engine.keyframes import select_keyframes
    >>> t = np.arange(100.0)
    >>> C = np.abs(t[:, None] - t[None, :]) / 100.0       # a steady motion
    >>> ks = select_keyframes(C, beta=2.0)                # beta too large: one keyframe
    >>> len(collapse_warnings({"upper": ks}, {"upper": C}, np.ones(100, bool), 25.0, True))
    1
    """
    valid = np.asarray(valid, bool)
    n = valid.size
    out = []
    for part, ks in keysets.items():
        if len(ks.own_frames) > 1 or n <= MIN_FRAMES_FOR_CHECK * ks.T:
            continue
        Cp = np.asarray(C[part])
        idx = np.flatnonzero(valid)
        if idx.size < 2:
            continue
        # Motion: most pairs of measured frames differ by more than near-simultaneous frames
        # do (the beta of the measured frames alone); a still subject's pairs mostly do not.
        beta_valid = choose_beta(Cp, fps=fps, valid=valid)
        far = float(np.mean(Cp[np.ix_(idx, idx)] > beta_valid))
        if far < MOVING_SHARE:
            continue  # a still subject: one keyframe is right
        flagged = int((~valid).sum())
        why = (f"{part} body: one keyframe (frame {int(ks.own_frames[0])}) for all {n} frames of a moving "
               f"person ({far:.0%} of the measured pairs of frames differ more than frames 1/25 s apart), "
               f"because beta = {ks.beta:.4g} counts nearly every pair as the same pose")
        if beta_given:
            advice = f"lower beta (the measured frames alone suggest {beta_valid:.4g})"
        elif flagged:
            advice = (f"{flagged} of {n} frames are flagged (subject lost or unmeasured): choose a set-up "
                      "frame where the head and both feet are clearly visible")
        else:
            advice = "pass a smaller beta, or check the set-up marks"
        out.append(f"{why}; {advice}")
    return out
