"""Regions of homogeneous colour on the subject, learnt from the set-up frame (paper section 4.1).

The set-up marks (head and both feet, :data:`engine.annotations.SETUP_MARKS`) give the subject's
extent.  Pixels on thick lines head -> hip -> each foot are almost surely the subject (the
*core*); pixels outside the subject's box are background.  k-means in CIE Lab over both samples
finds the colours; a cluster is a subject region when it is common on the core and rare in the
background (likelihood ratio, :data:`SUBJECT_RATIO`).  A frame is then labelled pixel by pixel
with the nearest cluster centre (subject and background clusters compete), inside the subject's
box only, followed by a small morphological opening and closing.

Every length is a fraction of the head-to-feet distance ``d`` (head centre to the midpoint of
the feet in the image), so nothing depends on resolution or on a particular clip.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from . import EngineError

# Body geometry as fractions of the head-to-feet distance d.  Standing proportions from
# Winter (2009) as in engine.skeleton: head centre 0.936 H, hip 0.530 H, shoe centre ~0.03 H,
# so the hip lies (0.530 - 0.03) / (0.936 - 0.03) ~ 0.55 of the way from the feet to the head.
HIP_FRACTION = 0.55
"""Hip line: this fraction of the way from the feet midpoint to the head."""
BOX_SIDE, BOX_UP, BOX_DOWN = 0.55, 0.45, 0.12
"""Subject box beyond the hull of head and feet: sideways (arm span ~ d), up (raised hands), down."""
CORE_HALF_WIDTH = 0.035
"""Half-width of the head-hip-feet core lines: half a limb's width, surely on the subject."""
HEAD_RADIUS = 0.06

N_CLUSTERS = 10
SUBJECT_RATIO = 3.0
"""A cluster is on the subject when its share of core pixels is this many times its share of
background pixels (posterior >= 0.75 with equal priors)."""
MIN_CORE_SHARE = 0.03
"""...and it covers at least this share of the core (ignore stray colours)."""
RADIUS_SIGMAS = 3.0
"""A pixel joins a region only within this many RMS training distances of its centre."""
MIN_PART = 0.04
"""Components smaller than this fraction of d squared (a few pixels of noise) are dropped;
the smallest real region, a shoe or a hand, is about 0.08 x 0.05 d."""
MIN_RADIUS, MAX_RADIUS = 6.0, 30.0  # Lab units (Delta E); 6 ~ a plainly visible difference
_MAX_SAMPLES = 20000
_LUT_BITS = 6
_LUT_SHIFT = 8 - _LUT_BITS


@dataclass
class RegionModel:
    """Colour clusters learnt from the set-up frame.

    Attributes
    ----------
    centres : ndarray of shape (R, 3), float32
        Lab centres of the subject's regions; region ``r`` is label ``r``.
    radius : ndarray of shape (R,), float32
        Largest Lab distance at which a pixel still joins region ``r``.
    background : ndarray of shape (Q, 3), float32
        Lab centres of the background clusters (competitors in labelling).
    share : ndarray of shape (R,), float32
        Share of the set-up core each region covers (informational).
    warnings : list of str
    """
    centres: np.ndarray
    radius: np.ndarray
    background: np.ndarray
    share: np.ndarray
    warnings: list = field(default_factory=list)

    @property
    def n_regions(self) -> int:
        return int(self.centres.shape[0])

    def lut(self) -> np.ndarray:
        """(2**(3*_LUT_BITS),) int8 region of every quantised BGR colour, -1 for none.

        Labelling is a table look-up: nearest centre (subject or background) in Lab, kept when
        a subject centre within its radius.  Quantising to 6 bits per channel moves a colour by
        at most ~1.5 Delta E, well inside :data:`MIN_RADIUS`.
        """
        if getattr(self, "_lut", None) is None:
            levels = (np.arange(1 << _LUT_BITS, dtype=np.uint16) << _LUT_SHIFT) + (1 << _LUT_SHIFT) // 2
            b, g, r = np.meshgrid(levels, levels, levels, indexing="ij")
            bgr = np.stack([b, g, r], axis=-1).reshape(-1, 1, 3).astype(np.uint8)
            lab = to_lab(bgr).reshape(-1, 3)
            allc = np.vstack([self.centres, self.background])
            # Squared distances to every centre via |x|^2 - 2 x.c + |c|^2 (one small GEMM).
            d2 = (lab * lab).sum(1)[:, None] - 2.0 * lab @ allc.T + (allc * allc).sum(1)[None, :]
            best = np.argmin(d2, axis=1)
            R = self.n_regions
            ok = best < R
            ok[ok] = d2[ok, best[ok]] <= self.radius[best[ok]] ** 2
            self._lut = np.where(ok, best, -1).astype(np.int8)
        return self._lut

    def to_arrays(self) -> dict:
        return {"region_centres": self.centres, "region_radius": self.radius,
                "region_background": self.background, "region_share": self.share}


def from_arrays(arrays) -> RegionModel:
    """Inverse of :meth:`RegionModel.to_arrays`."""
    return RegionModel(centres=np.asarray(arrays["region_centres"], np.float32),
                       radius=np.asarray(arrays["region_radius"], np.float32),
                       background=np.asarray(arrays["region_background"], np.float32),
                       share=np.asarray(arrays["region_share"], np.float32))


def head_feet_distance(head, feet) -> float:
    """Distance from the head centre to the midpoint of the feet, pixels.

    Parameters
    ----------
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
    """
    head = np.asarray(head, float).reshape(2)
    mid = np.asarray(feet, float).reshape(2, 2).mean(axis=0)
    return float(np.hypot(*(mid - head)))


def subject_box(head, feet, size) -> np.ndarray:
    """The box that can hold the subject, from head and feet, clipped to the image.

    Parameters
    ----------
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)
    size : tuple (w, h)

    Returns
    -------
    box : ndarray of shape (4,), int
        ``(x0, y0, x1, y1)``, exclusive end; empty (x1 <= x0) when wholly outside the image.
    """
    pts = np.vstack([np.asarray(head, float).reshape(1, 2), np.asarray(feet, float).reshape(2, 2)])
    d = head_feet_distance(pts[0], pts[1:])
    x0, y0 = pts.min(axis=0) - (BOX_SIDE * d, BOX_UP * d)
    x1, y1 = pts.max(axis=0) + (BOX_SIDE * d, BOX_DOWN * d)
    w, h = size
    box = np.array([np.floor(x0), np.floor(y0), np.ceil(x1) + 1, np.ceil(y1) + 1])
    return np.clip(box, 0, [w, h, w, h]).astype(np.int64)


def part_of(points, head, feet) -> np.ndarray:
    """Upper (0) or lower (1) body for image points, by the hip line.

    The hip line is perpendicular to the head-feet axis, :data:`HIP_FRACTION` of the way from
    the feet to the head; points on the head's side are upper body.

    Parameters
    ----------
    points : ndarray of shape (M, 2)
    head : array_like of shape (2,)
    feet : array_like of shape (2, 2)

    Returns
    -------
    part : ndarray of shape (M,), int8
    """
    head = np.asarray(head, float).reshape(2)
    mid = np.asarray(feet, float).reshape(2, 2).mean(axis=0)
    axis = mid - head
    t = (np.asarray(points, float).reshape(-1, 2) - head) @ axis / max(axis @ axis, 1e-12)
    return (t >= 1.0 - HIP_FRACTION).astype(np.int8)


def to_lab(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> (H, W, 3) float32 CIE Lab (L in [0, 100])."""
    return cv2.cvtColor(image.astype(np.float32) * (1.0 / 255.0), cv2.COLOR_BGR2Lab)


def _core_mask(shape, head, feet, d) -> np.ndarray:
    mask = np.zeros(shape[:2], np.uint8)
    mid = feet.mean(axis=0)
    hip = mid + HIP_FRACTION * (head - mid)
    thick = max(1, int(round(2 * CORE_HALF_WIDTH * d)))
    shift = 4  # cv2 drawing in 1/16 px so marks keep their sub-pixel position
    p = lambda v: tuple(int(round(c * (1 << shift))) for c in v)  # noqa: E731
    for a, b in ((head, hip), (hip, feet[0]), (hip, feet[1])):
        cv2.line(mask, p(a), p(b), 1, thick, cv2.LINE_8, shift)
    cv2.circle(mask, p(head), int(round(HEAD_RADIUS * d * (1 << shift))), 1, -1, cv2.LINE_8, shift)
    return mask.astype(bool)


def learn_regions(image: np.ndarray, setup: dict, n_clusters: int = N_CLUSTERS, seed: int = 0) -> RegionModel:
    """Learn the subject's colour regions from the set-up frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
        The set-up frame.
    setup : dict
        ``{"head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}`` in pixels (the annotation
        file's ``setup``).
    n_clusters : int
        k of k-means over subject and background colours together.
    seed : int
        Seed of OpenCV's k-means initialisation, for repeatable results.

    Returns
    -------
    RegionModel

    Raises
    ------
    EngineError
        When the marks are missing, coincide, or leave too little of the subject in the image.
    """
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        raise EngineError("set-up frame: expected an (H, W, 3) BGR image")
    try:
        head = np.asarray(setup["head"], float).reshape(2)
        feet = np.asarray([setup["l_foot"], setup["r_foot"]], float).reshape(2, 2)
    except (KeyError, TypeError, ValueError):
        raise EngineError("set-up marks: need head, l_foot and r_foot as (x, y)") from None
    if not (np.isfinite(head).all() and np.isfinite(feet).all()):
        raise EngineError("set-up marks: head, l_foot and r_foot must all be placed")
    h, w = image.shape[:2]
    d = head_feet_distance(head, feet)
    if d < 8:
        raise EngineError(f"set-up marks: head and feet are only {d:.1f} px apart; mark the head centre and the shoes")
    warnings = []
    for name, pt in (("head", head), ("l_foot", feet[0]), ("r_foot", feet[1])):
        if not (0 <= pt[0] < w and 0 <= pt[1] < h):
            warnings.append(f"set-up mark {name} at ({pt[0]:.0f}, {pt[1]:.0f}) is outside the {w}x{h} image; "
                            "regions are learnt from the visible part only")
    core = _core_mask(image.shape, head, feet, d)
    x0, y0, x1, y1 = subject_box(head, feet, (w, h))
    outside = np.ones((h, w), bool)
    outside[y0:y1, x0:x1] = False
    if core.sum() < 50:
        raise EngineError("set-up marks: the subject's core (head to hip to feet) is not inside the image")
    if outside.sum() < 200:
        # The subject fills the frame: take box pixels far from the core as background.
        far = cv2.distanceTransform((~core).astype(np.uint8), cv2.DIST_L2, 3) > 0.3 * d
        outside = far & ~core
        warnings.append("set-up frame: subject fills the image; background model from pixels far from the body")

    lab = to_lab(image)
    rng = np.random.default_rng(seed)

    def sample(mask):
        pix = lab[mask]
        if len(pix) > _MAX_SAMPLES:
            pix = pix[rng.choice(len(pix), _MAX_SAMPLES, replace=False)]
        return pix

    core_px, bg_px = sample(core), sample(outside)
    data = np.ascontiguousarray(np.vstack([core_px, bg_px]), np.float32)
    k = int(min(n_clusters, len(data)))
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.2)
    _, lab_idx, centres = cv2.kmeans(data, k, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    lab_idx = lab_idx.ravel()
    core_idx, bg_idx = lab_idx[:len(core_px)], lab_idx[len(core_px):]
    p_core = np.bincount(core_idx, minlength=k) / max(len(core_idx), 1)
    p_bg = np.bincount(bg_idx, minlength=k) / max(len(bg_idx), 1)
    subject = (p_core >= MIN_CORE_SHARE) & (p_core >= SUBJECT_RATIO * p_bg)
    if not subject.any():
        raise EngineError("set-up frame: no colour is distinctly more common on the subject than in the "
                          "background; check the set-up marks")
    # k-means splits one smoothly shaded colour into several clusters; subject clusters closer
    # than their own spread are one region (else the pixels of one shirt alternate labels).
    for _ in range(k):
        dist = np.linalg.norm(data - centres[lab_idx], axis=1)
        rms = np.sqrt(np.bincount(lab_idx, dist ** 2, minlength=k) / np.maximum(np.bincount(lab_idx, minlength=k), 1))
        radius = np.clip(RADIUS_SIGMAS * rms, MIN_RADIUS, MAX_RADIUS)
        subj = np.flatnonzero(subject)
        gap = np.linalg.norm(centres[subj, None] - centres[None, subj], axis=2)
        reach = np.maximum(radius[subj, None], radius[None, subj])
        np.fill_diagonal(gap, np.inf)
        a, b = np.unravel_index(np.argmin(gap - reach), gap.shape)
        if gap[a, b] >= reach[a, b]:
            break
        keep, drop = subj[a], subj[b]
        lab_idx[lab_idx == drop] = keep
        subject[drop] = False
        centres[keep] = data[lab_idx == keep].mean(axis=0)
        centres[drop] = np.inf  # no longer a centre
    core_idx = lab_idx[:len(core_px)]
    p_core = np.bincount(core_idx, minlength=k) / max(len(core_idx), 1)
    alive = np.isfinite(centres).all(axis=1)
    order = np.flatnonzero(subject)[np.argsort(-p_core[subject], kind="stable")]  # biggest region = label 0
    return RegionModel(centres=centres[order].astype(np.float32), radius=radius[order].astype(np.float32),
                       background=centres[~subject & alive].astype(np.float32),
                       share=p_core[order].astype(np.float32), warnings=warnings)


def label_regions(image: np.ndarray, model: RegionModel, head, feet):
    """Label the subject's colour regions in one frame, inside the subject's box only.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    model : RegionModel
    head : array_like of shape (2,)
        Localised head, pixels.
    feet : array_like of shape (2, 2)
        Localised feet (left, right), pixels.

    Returns
    -------
    labels : ndarray of shape (h, w), int8
        Region index per pixel of the box, -1 for none.
    origin : tuple (x0, y0)
        Image position of ``labels[0, 0]``.
    """
    H, W = image.shape[:2]
    x0, y0, x1, y1 = subject_box(head, feet, (W, H))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.full((0, 0), -1, np.int8), (int(x0), int(y0))
    crop = image[y0:y1, x0:x1] >> _LUT_SHIFT
    index = (crop[..., 0].astype(np.int32) << 2 * _LUT_BITS) | (crop[..., 1].astype(np.int32) << _LUT_BITS) | crop[..., 2]
    labels = model.lut()[index]
    R = model.n_regions
    # Small cleanup at the person's scale: remove specks and fill pinholes narrower than ~1% of d.
    d = head_feet_distance(head, feet)
    ksize = max(3, int(round(0.012 * d)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ksize, ksize))
    min_area = (MIN_PART * d) ** 2
    # Box sides inside the image: the subject lies well within them (the box has margins),
    # so a component reaching one is background of the subject's colour (a court line, a wall).
    inner = (x0 > 0, y0 > 0, x1 < W, y1 < H)
    out = np.full_like(labels, -1)
    for r in range(R):
        m = (labels == r).astype(np.uint8)
        if not m.any():
            continue
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel)
        n, comp, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        left, top, w, h, area = (stats[:, k] for k in range(5))
        touches = ((inner[0] & (left == 0)) | (inner[1] & (top == 0)) |
                   (inner[2] & (left + w == m.shape[1])) | (inner[3] & (top + h == m.shape[0])))
        keep = (area >= min_area) & ~touches
        keep[0] = False  # component 0 is the outside of the mask
        out[keep[comp] & (out < 0)] = r
    return out, (int(x0), int(y0))
