"""A person region that head and feet candidates must lie in: the HOG box, tracked over time.

On cluttered footage the colour blobs of the head and shoes recur in the background (plates,
lettering, the crowd), and a tracker that loses the subject for a frame picks them up there.
The people detector (:mod:`engine.person`) sees the person as a whole; its box, followed
from the set-up marks and updated every few frames around where it was, bounds where the
head (its top part) and the feet (its bottom part) can be.  Where the detector finds nobody
the last box is kept, grown a little each time, so a person the detector misses for a while
is not cut off.
"""
from __future__ import annotations

import numpy as np

from .person import detect_people

EVERY = 3
"""Frames between detector runs (the person moves little in 0.1 s)."""
ROI = 0.6
"""The detector searches the last box grown by this share of its height on every side."""
SMOOTH = 0.5
"""Weight of a new detection against the box followed so far."""
GROW = 0.03
"""A box not confirmed by the detector grows by this share of its height per run."""
GATE_FEET = False
"""Feet candidates are not gated: on the one real clip measured, the gate kept the feet tracker
on the knees and shins (dark knee wraps, BENCHMARKS.md); the head gate is what helps."""
MIN_OVERLAP = 0.3
"""A detection is the subject when it overlaps the followed box at least this much (IoU)."""


def _iou(a, b) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _intersect(window, box):
    if window is None:
        return tuple(box)
    x0, y0, x1, y1 = max(window[0], box[0]), max(window[1], box[1]), min(window[2], box[2]), min(window[3], box[3])
    if x1 <= x0 or y1 <= y0:
        return (x0, y0, x0, y0)   # empty: nothing of the subject can be there
    return (x0, y0, x1, y1)


class PersonGate:
    """The subject's region, frame by frame, from the set-up marks and the people detector.

    Parameters
    ----------
    setup : dict
        ``{"head", "l_foot", "r_foot"}`` px on the set-up frame.
    height : float
        Person's image height (px) at the set-up frame.
    size : (w, h)
        Image size.

    Examples
    --------
    >>> import numpy as np
    >>> g = PersonGate({"head": (100, 40), "l_foot": (110, 200), "r_foot": (90, 200)}, 180.0, (320, 256))
    >>> hw, fw = g.windows(0, np.zeros((256, 320, 3), np.uint8), None, None)
    >>> bool(hw[1] < 40 < hw[3]), fw is None   # the feet search is left as the tracker set it
    (True, True)
    """

    def __init__(self, setup: dict, height: float, size):
        pts = np.array([setup["head"], setup["l_foot"], setup["r_foot"]], float)
        H = float(height)
        self.box = np.array([pts[:, 0].min() - 0.3 * H, pts[1:, 1].min() - 0.98 * H,
                             pts[:, 0].max() + 0.3 * H, pts[1:, 1].max() + 0.08 * H])
        self.size = tuple(size)
        self.found = 0

    def update(self, image: np.ndarray) -> None:
        """Move the box to the detection that overlaps it best, near where it was."""
        h, w = image.shape[:2]
        x0, y0, x1, y1 = self.box
        m = ROI * (y1 - y0)
        a0, b0 = int(max(0, x0 - m)), int(max(0, y0 - m))
        a1, b1 = int(min(w, x1 + m)), int(min(h, y1 + m))
        best, best_iou = None, MIN_OVERLAP
        if a1 - a0 >= 32 and b1 - b0 >= 64:
            for p in detect_people(image[b0:b1, a0:a1], faces=False):
                box = p.box + [a0, b0, a0, b0]
                iou = _iou(box, self.box)
                if iou > best_iou:
                    best, best_iou = box, iou
        if best is None:
            g = GROW * (y1 - y0)
            self.box = self.box + [-g, -g, g, g]
        else:
            self.box = SMOOTH * best + (1 - SMOOTH) * self.box
            self.found += 1

    def regions(self):
        """(head region, feet region) as ``(x0, y0, x1, y1)``: the box's top and bottom parts."""
        x0, y0, x1, y1 = self.box
        bh = y1 - y0
        mx = 0.15 * bh
        head = (x0 - mx, y0 - 0.15 * bh, x1 + mx, y0 + 0.5 * bh)
        feet = (x0 - mx, y0 + 0.55 * bh, x1 + mx, y1 + 0.15 * bh)
        return head, feet

    def windows(self, i: int, image: np.ndarray, head_window, feet_window):
        """The tracker's search windows for frame ``i``, cut to the person's region."""
        if i % EVERY == 0:
            self.update(image)
        head, feet = self.regions()
        return _intersect(head_window, head), (_intersect(feet_window, feet) if GATE_FEET else feet_window)
