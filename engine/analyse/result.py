"""The analysis' result (:class:`Analysis`) and localisations given as points."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .. import EngineError
from ..distance import PARTS
from ..edgels import EdgelSet, Edgels
from ..keyframes import KeyframeSet
from ..regions import RegionModel, subject_box


VERSION = 1
"""Cache format version; the cache key also hashes the stage's source files (:func:`_code_version`)."""
FLAG_NAMES = ("decode_failure", "subject_lost", "no_regions")
"""Bit ``b`` of ``Analysis.flags`` set means reason ``FLAG_NAMES[b]``."""
_MATRICES = "ABCD"


@dataclass
class Analysis:
    """What :func:`analyse` found.

    Attributes
    ----------
    n_frames : int
    fps : float
    size : tuple (w, h)
    localisation : Localisation
        ``head (N, 2)``, ``feet (N, 2, 2)``, ``bbox (N, 4)``, ``confidence (N,)``, ``lost (N,)``.
    upper, lower : KeyframeSet
    matrices : dict
        ``{"upper": {"C", "D"}, "lower": {...}}``, each (N, N) float16 memory-mapped from the
        cache (:mod:`engine.matrix_store`; A and B are not kept).
    beta : dict
        ``{"upper": float, "lower": float}``.
    flags : ndarray of shape (N,), uint8
        Bit mask over :data:`FLAG_NAMES`; 0 = measured.
    pictures : dict
        Name -> PNG path (``matrix_upper``, ``occurrence_upper``, ..., ``keyframes_both`` or
        ``keyframes_upper`` and ``keyframes_lower``).
    warnings : list of str
    regions : RegionModel
    edgels : EdgelSet
    cache_dir : Path or None
    key, features_key : str
        Cache keys of the selection and of the features.
    """
    n_frames: int
    fps: float
    size: tuple
    localisation: object
    upper: KeyframeSet
    lower: KeyframeSet
    matrices: dict
    beta: dict
    flags: np.ndarray
    pictures: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    regions: Optional[RegionModel] = None
    edgels: Optional[EdgelSet] = None
    cache_dir: Optional[Path] = None
    key: str = ""
    features_key: str = ""

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: frames measured (no flag)."""
        return self.flags == 0

    def keyframes(self, part: str) -> KeyframeSet:
        if part not in PARTS:
            raise EngineError(f"part must be one of {PARTS}, got {part!r}")
        return getattr(self, part)

    def keyframe_frames(self) -> np.ndarray:
        """(K,) sorted union of the upper and lower keyframes: the frames to annotate."""
        return np.union1d(self.upper.frames, self.lower.frames).astype(np.int64)

    def keyframe_parts(self) -> dict:
        """Frame -> list of the parts (``"upper"``, ``"lower"``) whose own selection chose it."""
        return {int(f): [p for p in PARTS if f in self.keyframes(p).own_frames] for f in self.keyframe_frames()}

    def flagged(self) -> dict:
        """Frame -> list of reasons, for every flagged frame."""
        return {int(i): [FLAG_NAMES[b] for b in range(len(FLAG_NAMES)) if self.flags[i] >> b & 1]
                for i in np.flatnonzero(self.flags)}

    def frame_edgels(self, i: int) -> Edgels:
        """Edge elements of frame ``i`` (image pixels, with its body transform)."""
        return self.edgels[i]

    def annotation_share(self) -> float:
        """Share of frames to annotate: ``len(keyframe_frames()) / n_frames``."""
        return len(self.keyframe_frames()) / max(self.n_frames, 1)


def localisation_from_points(head, feet, size, confidence=None, lost=None):
    """A :class:`engine.localise.Localisation` from known head and feet tracks.

    Parameters
    ----------
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    size : tuple (w, h)
    confidence : ndarray of shape (N,), optional
        Default 1.
    lost : ndarray of shape (N,), bool, optional
        Default: frames whose head or feet are not finite.
    """
    from ..localise import Localisation

    head = np.asarray(head, float).reshape(-1, 2)
    feet = np.asarray(feet, float).reshape(-1, 2, 2)
    n = len(head)
    bad = ~(np.isfinite(head).all(1) & np.isfinite(feet).all((1, 2)))
    lost = bad if lost is None else (np.asarray(lost, bool) | bad)
    head = np.where(bad[:, None], 0.0, head)
    feet = np.where(bad[:, None, None], 0.0, feet)
    bbox = np.array([subject_box(head[i], feet[i], size) for i in range(n)], float).reshape(n, 4)
    conf = np.ones(n) if confidence is None else np.asarray(confidence, float)
    conf = np.where(lost, 0.0, conf)
    scale = np.linalg.norm(feet.mean(1) - head, axis=1) / 0.905
    return Localisation(head=head, feet=feet, bbox=bbox, confidence=conf, lost=lost, scale=scale,
                        head_lost=lost.copy(), feet_lost=np.repeat(lost[:, None], 2, 1))


def _localisation_arrays(loc) -> dict:
    if hasattr(loc, "arrays"):
        return loc.arrays()
    from dataclasses import fields
    return {f.name: getattr(loc, f.name) for f in fields(loc)}


def _localisation_load(arrays):
    from ..localise import Localisation
    from dataclasses import fields
    return Localisation(**{f.name: np.asarray(arrays["loc_" + f.name]) for f in fields(Localisation)})
