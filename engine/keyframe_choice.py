"""Which keyframes the analysis uses: its own selection, kept around what the person annotated.

A person who clicked 27 keyframes must not start over because the selection changed (a new
set-up, another alpha): frames already annotated are always keyframes, and a new selection
only adds the frames still needed (``use="select"``); ``use="annotated"`` takes exactly the
annotated frames, whatever they cover.  Annotated frames that are flagged (subject lost,
undecodable) cannot carry a pose to other frames and are left out, with a warning.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .distance import PARTS
from .keyframes import KeyframeSet, pool_keyframes, select_keyframes, select_shared_keyframes

USES = ("select", "annotated")


def choose_keyframes(D: dict, C: dict, alpha: float, T: int, betas: dict, valid: np.ndarray,
                     shared: bool = False, annotated=None, use: str = "select"):
    """Keyframes of both parts, with every annotated (measured) frame among them.

    Parameters
    ----------
    D, C : dict of str -> ndarray of shape (N, N)
        Per part (:data:`engine.distance.PARTS`), the selection's matrix D and the matrix C
        frames are assigned by.
    alpha : float
    T : int
    betas : dict of str -> float
    valid : ndarray of shape (N,), bool
        Measured frames.
    shared : bool
        One selection for both parts (:func:`engine.keyframes.select_shared_keyframes`),
        else per part then pooled (:func:`engine.keyframes.pool_keyframes`).
    annotated : array_like of int, optional
        Frames (0-based, this sequence) the person annotated.
    use : {"select", "annotated"}
        ``"select"``: the annotated frames plus what the selection still needs;
        ``"annotated"``: exactly the annotated frames.

    Returns
    -------
    keysets : dict of str -> KeyframeSet
    warnings : list of str

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(60.0)
    >>> M = np.abs(t[:, None] - t[None, :]) / 60.0
    >>> D = {"upper": M, "lower": M}
    >>> ok = np.ones(60, bool)
    >>> ks, _ = choose_keyframes(D, D, 0.95, 10, {"upper": 0.05, "lower": 0.05}, ok, annotated=[7])
    >>> 7 in ks["upper"].frames and 7 in ks["lower"].frames
    True
    >>> ks, _ = choose_keyframes(D, D, 0.95, 10, {"upper": 0.05, "lower": 0.05}, ok, annotated=[7, 30],
    ...                          use="annotated")
    >>> ks["upper"].frames.tolist()
    [7, 30]
    """
    if use not in USES:
        raise EngineError(f"keyframes must be one of {', '.join(USES)}, got {use!r}")
    valid = np.asarray(valid, bool)
    n = valid.size
    warnings = []
    marked = np.unique(np.asarray([] if annotated is None else list(annotated), np.int64))
    outside = marked[(marked < 0) | (marked >= n)]
    if outside.size:
        warnings.append(f"annotated frame(s) {', '.join(map(str, outside[:10]))} lie outside this run's "
                        f"frames 0..{n - 1}: not used")
    marked = marked[(marked >= 0) & (marked < n)]
    flagged = marked[~valid[marked]]
    if flagged.size:
        warnings.append(f"annotated frame(s) {', '.join(map(str, flagged[:10]))} are flagged (subject lost or "
                        "unmeasured) in this analysis: not used as keyframes")
    seed = marked[valid[marked]]
    if use == "annotated":
        if seed.size == 0:
            raise EngineError("--keyframes annotated: no annotated, measured frame to use as a keyframe")
        given = {p: KeyframeSet(frames=seed, assign=np.zeros(n, np.int64), well=np.zeros(n, bool),
                                interp=np.zeros(n, bool), beta=float(betas[p]), cost=0.0, T=int(T),
                                alpha=float(alpha), order=seed) for p in PARTS}
        keysets = pool_keyframes(given, D, assign_by=C, valid=valid)
        for p in PARTS:
            covered = int(keysets[p].covered.sum())
            if covered < np.ceil(alpha * n - 1e-9):
                warnings.append(f"{p} body: the {seed.size} annotated keyframes represent or interpolate "
                                f"{covered} of {n} frames ({covered / n:.1%} < alpha = {alpha:.0%})")
        return keysets, warnings
    if shared:
        keysets = select_shared_keyframes(D, alpha=alpha, T=T, beta=betas, valid=valid, assign_by=C, seed=seed)
    else:
        keysets = pool_keyframes({p: select_keyframes(D[p], alpha=alpha, T=T, beta=betas[p], valid=valid, seed=seed)
                                  for p in PARTS}, D, assign_by=C, valid=valid)
    return keysets, warnings
