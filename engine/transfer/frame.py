"""One frame: each body part transferred from its keyframes and combined."""
from __future__ import annotations

from typing import Optional

import numpy as np

from .. import EngineError
from ..geometry import apply_affine
from ..skeleton import J, L, LINKS, LOWER_BODY, UPPER_BODY
from .appearance import refine_ncc
from .limbs import enforce_limb_ratios, joint_confidence
from .matching import FrameEdgels, estimate_translations
from .model import KeyframeModel, _scale, align_head_feet, body_height
from .params import METHODS, NCC_ACCEPT, NCC_GAIN, PATCH, SEARCH, _PART_OF_JOINT


def transfer_part(model: KeyframeModel, joint_ids, frame_image: Optional[np.ndarray],
                  frame_edgels: Optional[FrameEdgels], head, feet, method: str = "full"):
    """Joints of one body part in one frame from one keyframe.

    Parameters
    ----------
    model : KeyframeModel
    joint_ids : array_like of shape (n,), int
    frame_image : ndarray of shape (H, W, 3) uint8 or None
        Needed for ``method="full"``; None skips the appearance refinement.
    frame_edgels : FrameEdgels or None
        Needed for ``"transfer"`` and ``"full"``; None skips the transfer (plain copy).
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
        The frame's localisation.
    method : {"copy", "transfer", "full"}

    Returns
    -------
    joints : ndarray of shape (n, 2)
        NaN where the keyframe lacks the joint.
    confidence : ndarray of shape (n,)
        0 exactly where ``joints`` is NaN.
    target : ndarray of shape (L,)
        Apparent link lengths of the keyframe scaled into the frame (NaN if unknown).
    """
    if method not in METHODS:
        raise EngineError(f"transfer method must be one of {METHODS}, got {method!r}")
    joint_ids = np.asarray(joint_ids, np.int64)
    n = joint_ids.size
    A = align_head_feet(model.head, model.feet, head, feet)
    if A is None:
        return np.full((n, 2), np.nan), np.zeros(n), np.full(L, np.nan)
    height = body_height(head, feet)
    key = model.joints[joint_ids]
    have = np.isfinite(key).all(1)
    pos = apply_affine(A, key)
    share = np.zeros(n)
    if method != "copy" and frame_edgels is not None:
        shift, share = estimate_translations(model, A, frame_edgels, joint_ids, height)
        pos = pos + shift
    score = np.zeros(n)
    disagree = np.zeros(n)
    if method == "full" and frame_image is not None:
        refined, score, at_start = refine_ncc(model.crop, model.crop_origin, A, key, frame_image, pos,
                                              half=int(round(PATCH * height)), search=int(round(SEARCH * height)))
        # Move only on evidence: a good peak that is clearly better than where the edges put
        # the joint (hidden joints and plain cloth correlate almost as well anywhere).
        accept = (score >= NCC_ACCEPT) & (score - at_start >= NCC_GAIN)
        disagree = np.where(accept, np.linalg.norm(refined - pos, axis=1), 0.0)
        pos = np.where(accept[:, None], refined, pos)
    if method == "copy":
        conf = np.full(n, 0.5)  # no evidence either way: neither trusted nor discarded
    else:
        conf = joint_confidence(share, score, disagree, height)
    pos[~have] = np.nan
    conf[~have] = 0.0
    target = _scale(A) * np.linalg.norm(model.joints[LINKS[:, 1]] - model.joints[LINKS[:, 0]], axis=1)
    return pos, conf, target


def _as_candidates(models) -> list:
    """None, a KeyframeModel, or a sequence of ``(KeyframeModel, prior)`` -> list of pairs."""
    if models is None:
        return []
    if isinstance(models, KeyframeModel):
        return [(models, 1.0)]
    return [(m, float(w)) for m, w in models if m is not None and w > 0]


def transfer_frame(upper, lower, frame_image: Optional[np.ndarray], frame_edgels, head, feet,
                   method: str = "full", enforce: bool = True):
    """All joints of one frame: upper body from ``upper``, lower body from ``lower``.

    Parameters
    ----------
    upper, lower : KeyframeModel, sequence of (KeyframeModel, prior), or None
        The keyframe(s) of each body part.  With several, each joint is the ``prior``-weighted
        mean of the keyframes' transfers (independent annotation errors of similar keyframes
        average out); the first (assigned) keyframe gives the confidence, the limb lengths
        and the appearance refinement, and a joint it lacks stays missing.
        None (no annotated keyframe) leaves that part missing.
    frame_image : ndarray of shape (H, W, 3), uint8, or None
    frame_edgels : edge elements of the frame (``points``, ``tangents``, ``labels``) or
        :class:`FrameEdgels`, or None
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
    method : {"copy", "transfer", "full"}
    enforce : bool
        Apply :func:`enforce_limb_ratios` (only with ``method="full"``).

    Returns
    -------
    joints : ndarray of shape (J, 2)
    confidence : ndarray of shape (J,)
        0 exactly where ``joints`` is NaN; joints outside the image are missing.
    """
    joints = np.full((J, 2), np.nan)
    conf = np.zeros(J)
    target = np.full(L, np.nan)
    if frame_edgels is not None and not isinstance(frame_edgels, FrameEdgels):
        frame_edgels = FrameEdgels(frame_edgels)
    child_part = _PART_OF_JOINT[LINKS[:, 1]]
    for part, (models, ids) in enumerate(((upper, UPPER_BODY), (lower, LOWER_BODY))):
        cands = _as_candidates(models)
        if not cands:
            continue
        wsum = np.zeros(ids.size)
        xsum = np.zeros((ids.size, 2))
        for r, (model, prior) in enumerate(cands):
            # The appearance search only for the assigned keyframe: the others add edge
            # evidence and average annotation errors at a third of the cost.
            m = "transfer" if (r > 0 and method == "full") else method
            pos, c, t = transfer_part(model, ids, frame_image, frame_edgels, head, feet, m)
            if r == 0:
                target[child_part == part] = t[child_part == part]
                conf[ids] = c          # the assigned keyframe's evidence; 0 where it lacks the joint
            w = np.where(c > 0, prior, 0.0)
            wsum += w
            xsum += w[:, None] * np.nan_to_num(pos)
        have = (wsum > 0) & (conf[ids] > 0)
        joints[ids[have]] = xsum[have] / wsum[have, None]
    if method == "full" and enforce:
        joints = enforce_limb_ratios(joints, target, conf)
    if frame_image is not None:
        h, w = frame_image.shape[:2]
        with np.errstate(invalid="ignore"):
            inside = (joints[:, 0] >= 0) & (joints[:, 0] <= w - 1) & (joints[:, 1] >= 0) & (joints[:, 1] <= h - 1)
        joints[~inside] = np.nan
        conf[~inside] = 0.0
    conf[~np.isfinite(joints).all(1)] = 0.0
    joints[conf == 0] = np.nan
    return joints, conf
