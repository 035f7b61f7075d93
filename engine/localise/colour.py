"""Colour models of head and feet learnt from the set-up frame (Lab histograms, back-projection)."""
from __future__ import annotations

from typing import Optional, Sequence

import cv2
import numpy as np
from scipy import ndimage

from .. import EngineError
from ..annotations import SETUP_MARKS
from .candidates import detect_candidates
from .support import torso_support
from .common import FOOT_RADIUS, HEAD_RADIUS, HEAD_TO_FEET, HeadFeetModel, _LAB_BINS




def _disc_mask(shape, centres, radius) -> np.ndarray:
    mask = np.zeros(shape[:2], np.uint8)
    for c in centres:
        cv2.circle(mask, (int(round(c[0])), int(round(c[1]))), max(int(round(radius)), 1), 255, -1)
    return mask


def _bin_index(lab: np.ndarray) -> np.ndarray:
    """(H, W) flat histogram bin of each pixel, the uniform binning calcBackProject uses."""
    q = lab >> np.array([5, 4, 4], np.uint8)  # 256 / 8 and 256 / 16 levels per bin
    return (q[..., 0].astype(np.intp) * _LAB_BINS[1] + q[..., 1]) * _LAB_BINS[2] + q[..., 2]


def _histogram(bins: np.ndarray, weights: np.ndarray) -> np.ndarray:
    h = np.bincount(bins.ravel(), weights=weights.ravel(), minlength=int(np.prod(_LAB_BINS)))
    h = h.reshape(_LAB_BINS) / max(h.sum(), 1e-12)
    # A patch of a few hundred pixels leaves most bins empty: spread each count over its
    # neighbours in lightness, so that the same colour under other shading still scores;
    # hardly in chroma, where a neighbouring bin is another material (white shoe, cream
    # racket strings) and the patch's own pixels already show its noise.
    return ndimage.gaussian_filter(h, (0.7, 0.35, 0.35), mode="constant")


def _ratio_histogram(bins: np.ndarray, fg: np.ndarray, bg: Sequence[np.ndarray]) -> np.ndarray:
    """P(target | colour) in [0, 255]: target pixel weights against background weights.

    ``bg`` is a list of weight images, each normalised on its own, so that a small but
    telling background (the rest of the subject) counts as much as the whole frame.
    """
    h_fg = _histogram(bins, fg)
    h_bg = np.mean([_histogram(bins, b) for b in bg], axis=0)
    post = h_fg / (h_fg + h_bg + 1e-12)
    post[h_fg < 1e-3 * h_fg.max()] = 0.0  # colours hardly seen on the target
    return (255.0 * post).astype(np.float32)


def _kernel_weights(shape, centres, radius) -> np.ndarray:
    """Epanechnikov weights within ``radius`` of each centre: the patch's middle counts most,
    its rim (partly background, partly a neighbouring body part) least."""
    h, w = shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w))
    for c in centres:
        d2 = ((xs - c[0]) ** 2 + (ys - c[1]) ** 2) / max(radius, 1.0) ** 2
        out += np.clip(1.0 - d2, 0.0, None)
    return out


def _body_strip(shape, setup: dict, height: float) -> np.ndarray:
    """(H, W) uint8 mask of a band from the head to the feet, 0.2 H wide (torso width)."""
    mask = np.zeros(shape[:2], np.uint8)
    feet = (np.asarray(setup["l_foot"], float) + np.asarray(setup["r_foot"], float)) / 2
    a = tuple(int(round(v)) for v in setup["head"])
    b = tuple(int(round(v)) for v in feet)
    cv2.line(mask, a, b, 255, max(int(round(0.2 * height)), 1))
    return mask


def estimate_height(setup: dict) -> float:
    """Person's image height (px) from the set-up marks: head centre to mid-feet / 0.905."""
    head = np.asarray(setup["head"], float)
    feet = (np.asarray(setup["l_foot"], float) + np.asarray(setup["r_foot"], float)) / 2
    return float(np.linalg.norm(head - feet) / HEAD_TO_FEET)


def _check_setup(image: Optional[np.ndarray], setup: dict, where: str = "set-up") -> None:
    if setup is None:
        raise EngineError(f"{where}: no set-up marks (head, l_foot, r_foot) given")
    missing = [m for m in ("frame",) + SETUP_MARKS if m not in setup or setup[m] is None]
    if missing:
        raise EngineError(f"{where}: set-up lacks {missing}")
    frame = setup["frame"]
    if image is None:
        raise EngineError(f"{where}: set-up frame {frame} cannot be decoded")
    h, w = image.shape[:2]
    for m in SETUP_MARKS:
        x, y = (float(v) for v in setup[m])
        if not (np.isfinite(x) and np.isfinite(y) and 0 <= x < w and 0 <= y < h):
            raise EngineError(f"{where}: set-up mark {m} ({x:.1f}, {y:.1f}) of frame {frame} "
                              f"is outside the {w}x{h} image")
    if estimate_height(setup) < 10:
        raise EngineError(f"{where}: set-up marks of frame {frame} put the head and feet "
                          f"only {estimate_height(setup) * HEAD_TO_FEET:.1f} px apart")


def learn_head_feet(image: np.ndarray, setup: dict) -> HeadFeetModel:
    """Learn the head and feet colour models and responses from the set-up frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
        The set-up frame.
    setup : dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}`` px.

    Returns
    -------
    HeadFeetModel

    Raises
    ------
    EngineError
        A mark outside the image (naming the mark and frame), or marks too close together.
    """
    _check_setup(image, setup)
    height = estimate_height(setup)
    bins = _bin_index(cv2.cvtColor(image, cv2.COLOR_BGR2Lab))
    r_head, r_foot = HEAD_RADIUS * height, FOOT_RADIUS * height
    heads, feet = [setup["head"]], [setup["l_foot"], setup["r_foot"]]
    body = _body_strip(image.shape, setup, height) > 0
    hists = []
    for marks, radius in ((heads, r_head), (feet, r_foot)):
        # Background: the frame and, weighted as much, the rest of the subject (a foot
        # patch holds some leg, a head patch some neck), both without a margin around the
        # marked patches, whose rim is partly target and partly not.
        keep = _disc_mask(image.shape, marks, 1.5 * radius) == 0
        hists.append(_ratio_histogram(bins, _kernel_weights(image.shape, marks, radius),
                                      [keep.astype(float), (keep & body).astype(float)]))
    model = HeadFeetModel(hists[0], hists[1], height, 1.0, 1.0, dict(setup), (image.shape[1], image.shape[0]))
    # Reference responses: the strongest FRST peak near each mark on the set-up frame.
    cand = detect_candidates(image, model, height)
    marks = {"head": np.asarray([setup["head"]], float),
             "feet": np.asarray([setup["l_foot"], setup["r_foot"]], float)}
    for name, radius in (("head", r_head), ("feet", 2 * r_foot)):
        pos, score = getattr(cand, name), getattr(cand, name + "_score")
        d = np.linalg.norm(pos[None, :, :] - marks[name][:, None, :], axis=2)  # (marks, K)
        near = np.where(d < radius, score[None, :], 0.0).max(axis=1)
        if not np.any(near > 0):  # one foot merged into a line or the other foot is tolerated
            raise EngineError(f"set-up frame {setup['frame']}: no round {name}-coloured blob at the "
                              f"marked {name}; check the marks sit on the {name}, or choose a set-up "
                              f"frame where the {name} is in plain view")
        setattr(model, name + "_ref", float(near[near > 0].mean()))
    return model


CHEST_BELOW_HEAD = 0.215
"""Chest centre below the head centre (x H): mid-way between shoulders (0.818 H) and the
navel (0.6 H) of Winter's proportions, head centre 0.935 H."""
CHEST_RADIUS = 0.07


def learn_torso(image: np.ndarray, setup: dict, height: float) -> np.ndarray:
    """P(torso | Lab colour) in [0, 255] from the set-up frame: a chest disc against the frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    setup : dict
        ``{"head", "l_foot", "r_foot"}`` px.
    height : float
        Person's image height H, px.

    Returns
    -------
    ndarray of shape (BL, BA, BB), float32
    """
    head = np.asarray(setup["head"], float)
    feet = (np.asarray(setup["l_foot"], float) + np.asarray(setup["r_foot"], float)) / 2
    axis = (feet - head) / max(np.linalg.norm(feet - head), 1e-9)
    chest = head + CHEST_BELOW_HEAD * height * axis
    bins = _bin_index(cv2.cvtColor(image, cv2.COLOR_BGR2Lab))
    r = CHEST_RADIUS * height
    # Background: the frame outside the subject's box (arms and legs may share the torso's
    # colours; they are the subject too, so they are not held against it).
    x0, y0 = head[0] - 0.5 * height, head[1] - 0.2 * height
    x1, y1 = head[0] + 0.5 * height, feet[1] + 0.1 * height
    outside = np.ones(image.shape[:2], bool)
    outside[int(max(0, y0)):int(max(0, y1)), int(max(0, x0)):int(max(0, x1))] = False
    return _ratio_histogram(bins, _kernel_weights(image.shape, [chest], r), [outside.astype(float)])


def attach_torso(model, image: np.ndarray):
    """Give a :class:`HeadFeetModel` its torso colours and the set-up frame's support; the model."""
    model.torso_hist = learn_torso(image, model.setup, model.height)
    model.torso_ref = float(torso_support(image, np.asarray([model.setup["head"]], float), model.torso_hist,
                                          model.height)[0])
    return model
