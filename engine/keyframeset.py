"""The keyframes of one body part and how every frame relates to them (:class:`KeyframeSet`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


REFERENCE_T = 10
"""The paper's interpolation span at 25 fps (also :data:`engine.keyframes.REFERENCE_T`)."""


@dataclass
class KeyframeSet:
    """Keyframes chosen for one body part, and how every frame relates to them.

    Attributes
    ----------
    frames : ndarray of shape (K,), int
        Keyframe indices, sorted ascending, unique.
    assign : ndarray of shape (N,), int
        Index into ``frames`` of each frame's closest keyframe by ``D(k, i)`` (an unmeasured
        frame takes that of the nearest measured frame in time).
    well : ndarray of shape (N,), bool
        W: frames within ``beta`` of some keyframe (keyframes included).
    interp : ndarray of shape (N,), bool
        J: frames not in W lying between two frames of W fewer than ``T`` frames apart.
    beta : float
        Well-represented threshold used.
    cost : float
        Final ``C_K`` of equation (2), ends treated as in the module docstring.
    T : int
        Interpolation span in frames of this sequence.
    alpha : float
        Required share of W u J.
    order : ndarray of shape (K,), int
        Keyframe indices in the order the greedy picked them (first = most useful).
    chosen : ndarray of shape (K,), bool
        Which of ``frames`` this part's own selection chose (all, unless pooled with another
        part's by :func:`pool_keyframes`); None means all.
    """
    frames: np.ndarray
    assign: np.ndarray
    well: np.ndarray
    interp: np.ndarray
    beta: float
    cost: float
    T: int = REFERENCE_T
    alpha: float = 0.95
    order: np.ndarray = None
    chosen: np.ndarray = None

    @property
    def own_frames(self) -> np.ndarray:
        """(K_own,) int: the keyframes this part's own selection chose."""
        return self.frames if self.chosen is None else self.frames[np.asarray(self.chosen, bool)]

    @property
    def covered(self) -> np.ndarray:
        """(N,) bool: W u J."""
        return self.well | self.interp

    @property
    def n_frames(self) -> int:
        return int(self.assign.shape[0])

    def to_arrays(self, prefix: str = "") -> dict:
        """Arrays for ``np.savez`` (inverse: :func:`from_arrays`)."""
        return {f"{prefix}frames": self.frames, f"{prefix}assign": self.assign,
                f"{prefix}well": self.well, f"{prefix}interp": self.interp,
                f"{prefix}order": self.order,
                f"{prefix}chosen": np.ones(len(self.frames), bool) if self.chosen is None else self.chosen,
                f"{prefix}scalars": np.array([self.beta, self.cost, self.T, self.alpha], np.float64)}


def from_arrays(arrays, prefix: str = "") -> KeyframeSet:
    """Rebuild a :class:`KeyframeSet` from :meth:`KeyframeSet.to_arrays` output (or an npz)."""
    beta, cost, T, alpha = (float(v) for v in arrays[f"{prefix}scalars"])
    return KeyframeSet(frames=np.asarray(arrays[f"{prefix}frames"], np.int64),
                       assign=np.asarray(arrays[f"{prefix}assign"], np.int64),
                       well=np.asarray(arrays[f"{prefix}well"], bool),
                       interp=np.asarray(arrays[f"{prefix}interp"], bool),
                       beta=beta, cost=cost, T=int(T), alpha=alpha,
                       order=np.asarray(arrays[f"{prefix}order"], np.int64),
                       chosen=np.asarray(arrays[f"{prefix}chosen"], bool) if f"{prefix}chosen" in arrays else None)
