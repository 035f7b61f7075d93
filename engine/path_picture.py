"""The player's path on the ground seen from above (issue 13): a picture for the report.

Plain OpenCV drawing on arrays, as :mod:`engine.pictures`.
"""
from __future__ import annotations

import cv2
import numpy as np

from .geometry import umeyama

_COLOURS = ((200, 90, 30), (40, 40, 220), (60, 160, 60))     # BGR: estimate, truth, more


def path_from_above(paths, contact_points=None, size=(640, 640), margin=40):
    """Draw ground paths (metres, x right, y up the picture) with a metre grid.

    Parameters
    ----------
    paths : sequence of (label, ndarray of shape (N, 2))
        Ground positions (x, y) in metres; the first is drawn last (on top).
    contact_points : ndarray of shape (M, 2), optional
        Where feet were planted, drawn as dots.
    size : (width, height)

    Returns
    -------
    image : ndarray of shape (height, width, 3) uint8 BGR

    Examples
    --------
    >>> img = path_from_above([("pelvis", np.c_[np.linspace(0, 3, 50), np.zeros(50)])])
    >>> img.shape
    (640, 640, 3)
    """
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    pts = np.concatenate([np.asarray(p, float) for _, p in paths]
                         + ([np.asarray(contact_points, float)] if contact_points is not None and len(contact_points) else []))
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = (pts.min(0), pts.max(0)) if len(pts) else (np.zeros(2), np.ones(2))
    span = max(float((hi - lo).max()), 1.0)
    centre = 0.5 * (lo + hi)
    scale = (min(w, h) - 2 * margin) / span

    def px(p):
        q = (np.asarray(p, float) - centre) * scale
        return np.c_[w / 2 + q[:, 0], h / 2 - q[:, 1]].round().astype(np.int32)

    step = 1.0 if span < 12 else 5.0
    for g in np.arange(np.floor((centre[0] - span) / step) * step, centre[0] + span, step):
        x = int(round(w / 2 + (g - centre[0]) * scale))
        cv2.line(img, (x, 0), (x, h), (230, 230, 230), 1)
    for g in np.arange(np.floor((centre[1] - span) / step) * step, centre[1] + span, step):
        y = int(round(h / 2 - (g - centre[1]) * scale))
        cv2.line(img, (0, y), (w, y), (230, 230, 230), 1)
    if contact_points is not None and len(contact_points):
        for q in px(contact_points):
            cv2.circle(img, (int(q[0]), int(q[1])), 2, (150, 150, 150), -1)
    for k in reversed(range(len(paths))):
        label, p = paths[k]
        q = px(p)
        colour = _COLOURS[k % len(_COLOURS)]
        cv2.polylines(img, [q.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        cv2.circle(img, (int(q[0, 0]), int(q[0, 1])), 5, colour, 2)
        cv2.putText(img, label, (10, 20 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    cv2.putText(img, f"grid {step:g} m; circle = first frame; grey = planted feet", (10, h - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (90, 90, 90), 1, cv2.LINE_AA)
    return img


def world_path_section(arrays, truth=None):
    """The report section for a result with world arrays: ``[(heading, note, figures)]`` or []."""
    if "joints_world" not in arrays:
        return []
    from .contact import FEET
    from .skeleton import ROOT
    jw = np.asarray(arrays["joints_world"], float)
    est = jw[:, ROOT, :2]
    contact = np.asarray(arrays.get("contact", np.zeros((len(jw), 2), bool)), bool)
    planted = jw[:, list(FEET), :2][contact]
    paths = [("estimate (pelvis)", est)]
    note = "The pelvis's path over the ground, from above, in the estimate's world (metres)."
    if truth is not None and "joints_world" in truth and len(truth["joints_world"]) == len(jw):
        tp = np.asarray(truth["joints_world"], float)[:, ROOT, :2]
        s, R, t = umeyama(tp, est)
        paths.append(("truth, one similarity fit", s * tp @ R.T + t))
        err = np.linalg.norm(paths[1][1] - est, axis=1)
        note += f" Truth aligned by one 2D similarity: median distance {np.median(err):.2f} m."
    return [("The path on the ground", note, [(path_from_above(paths, planted), "path from above")])]
