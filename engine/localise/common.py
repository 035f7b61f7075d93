"""Localisation's parameters (fractions of the person's height H) and its data: model, candidates, result."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional

import numpy as np


VERSION = 3  # 2: feet keep their sides through a merged blob; 3: the head guard

# Body proportions as fractions of standing height H (Winter 2009, Fig. 4.1, as in
# skeleton.py): the head spans chin 0.870 H to crown 1.0 H, so its centre sits at ~0.935 H
# and its radius is ~0.065 H; shoes are ~0.055 H wide and 0.152 H long, which seen from an
# elevated camera is a blob of equivalent radius ~0.035 H centred ~0.03 H above the floor.
HEAD_RADIUS = 0.065
FOOT_RADIUS = 0.035
HEAD_TO_FEET = 0.935 - 0.03
# FRST radii around each expected radius: covers a head seen from the side (an ellipse)
# and a shoe seen end-on or side-on, and the scale error of the running height estimate.
RADIUS_SPREAD = (0.75, 1.0, 1.33)
# Working resolution: the image is shrunk so a shoe is this many pixels in radius.  FRST
# cost falls with the square of the shrink, and 4 px still resolves a disc's centre.
FOOT_RADIUS_WORK = 4.0
# Motion per frame at 30 fps, as a fraction of H: a head moves ~1-2 m/s in sport (0.02-
# 0.04 H per frame for a 1.7 m person), a foot up to twice that in a step or a lunge.
SIGMA_HEAD = 0.04
SIGMA_FOOT = 0.06
DAMPING = 0.8        # share of the last velocity expected to go on (feet stop abruptly)
VELOCITY_MEMORY = 0.5  # exponential smoothing of the velocity, per frame
TAU = 3.0            # the motion cost saturates at 3 sigma (truncated quadratic)
MISS_SCORE = 0.15    # a candidate weaker than this share of the set-up response is worth
                     # less than declaring the target missing for that frame
FOLLOW_SCORE = 0.5   # the on-line follower trusts only detections this strong
N_CANDIDATES = 8     # per target and frame
FEET_BELOW_HEAD = 0.4  # a foot's centre lies at least this far (x H) below the head's: hip height
MAX_FOOT_SPREAD = 0.9  # feet further apart than 0.9 H in the image are not one person's
LOST_GRACE = 3       # frames of low confidence before the search widens to the whole frame


@dataclass
class HeadFeetModel:
    """What the set-up frame teaches about the subject.

    Attributes
    ----------
    head_hist, feet_hist : ndarray of shape (BL, BA, BB), float32
        P(target | Lab colour) in [0, 255]: the marked patch against the rest of the frame
        and the rest of the subject.
    height : float
        Person's image height H (px) at the set-up frame.
    head_ref, feet_ref : float
        FRST response at the marked head / mean of the marked feet, on the set-up frame:
        candidate scores are shares of these.
    setup : dict
        ``{"frame", "head", "l_foot", "r_foot"}`` as given.
    image_size : tuple (w, h)
    torso_hist : ndarray of shape (BL, BA, BB), float32, optional
        P(torso | Lab colour) for the head guard (:mod:`engine.localise.support`); None: no guard.
    torso_ref : float
        Torso support around the marked head on the set-up frame.
    """
    head_hist: np.ndarray
    feet_hist: np.ndarray
    height: float
    head_ref: float
    feet_ref: float
    setup: dict
    image_size: tuple
    torso_hist: Optional[np.ndarray] = None
    torso_ref: float = 0.0


@dataclass
class FrameCandidates:
    """Head and foot candidates of one frame, strongest first; rows beyond the found ones are NaN.

    Attributes
    ----------
    head, feet : ndarray of shape (K, 2)
        Candidate centres, px.
    head_score, feet_score : ndarray of shape (K,)
        FRST response as a share of the set-up frame's response (1 = as strong); 0 where absent.
    scale : float
        Person's image height H (px) used for this frame.
    window : ndarray of shape (4,)
        x0, y0, x1, y1 of the searched region.
    """
    head: np.ndarray
    head_score: np.ndarray
    feet: np.ndarray
    feet_score: np.ndarray
    scale: float
    window: np.ndarray

    @classmethod
    def empty(cls, scale: float, k: int = N_CANDIDATES) -> "FrameCandidates":
        """No candidates (a frame that failed to decode)."""
        nan = np.full((k, 2), np.nan)
        return cls(nan, np.zeros(k), nan.copy(), np.zeros(k), float(scale), np.zeros(4))


@dataclass
class Localisation:
    """Head, feet and bounding box of the subject in every frame.

    Attributes
    ----------
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
        Row 0 the left foot, row 1 the right (the subject's own).
    bbox : ndarray of shape (N, 4)
        x0, y0, x1, y1, clipped to the image.
    confidence : ndarray of shape (N,)
        In [0, 1]; 0 where lost.
    lost : ndarray of shape (N,), bool
        The head or both feet not found: positions interpolated from the neighbouring
        frames.  A single hidden foot is flagged in ``feet_lost`` only (and filled likewise).
    scale : ndarray of shape (N,)
        Person's image height H (px) followed over time.
    head_lost : ndarray of shape (N,), bool
    feet_lost : ndarray of shape (N, 2), bool
    """
    head: np.ndarray
    feet: np.ndarray
    bbox: np.ndarray
    confidence: np.ndarray
    lost: np.ndarray
    scale: np.ndarray
    head_lost: np.ndarray
    feet_lost: np.ndarray

    def __len__(self) -> int:
        return len(self.head)

    def arrays(self) -> dict:
        """The fields as a dict of arrays (for ``np.savez``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


# Lab colour histograms: lightness coarsely (shading varies), chroma finely.
_LAB_BINS = (8, 16, 16)
_LAB_RANGES = [0, 256, 0, 256, 0, 256]
