"""The head's own appearance as one more candidate: a patch matched near where the head was.

With the arms raised beside a frontal face, face and forearms are one skin-coloured shape, and
the radial-symmetry detector finds no round blob at the head; what it finds are the hands, the
plates of a barbell, the torso's side.  The head patch (head and what surrounds it) of the last
frame where the detector confirmed the head changes little from frame to frame, so normalised
cross-correlation finds it again near the predicted place.  :class:`HeadTemplate` adds that
match as a candidate; it is updated only from the detector's own confirmed heads, never from
its own matches (which would let it drift).
"""
from __future__ import annotations

import cv2
import numpy as np

from .common import FOLLOW_SCORE, FrameCandidates

ENABLED = True
"""Whether :func:`engine.localise.localise` adds the match (only on cluttered footage, where the
person gate runs)."""
HALF = 0.10
"""Half-size of the patch (x H): the head (radius 0.065 H) and a margin of what is around it."""
SEARCH = 0.15
"""The match is searched this far (x H) around the predicted head."""
NCC_FLOOR, NCC_FULL = 0.5, 0.9
"""Correlation giving score 0 and the full :data:`SCORE`."""
SCORE = 0.6
"""Score of a perfect match, as a share of the set-up response: above the follower's threshold
(0.5), below a clear detection."""
CONFIRM = 0.03
"""A detection within this distance (x H) of the followed head confirms it (template update)."""


class HeadTemplate:
    """The head patch of the last confirmed frame.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
        The set-up frame.
    head : (x, y)
        The marked head, px.
    height : float
        Person's image height H, px.
    """

    def __init__(self, image: np.ndarray, head, height: float):
        self.patch = None
        self.update(image, head, height)

    def update(self, image: np.ndarray, head, height: float) -> None:
        """Cut the patch around ``head`` (kept unchanged when it would leave the image)."""
        r = max(3, int(round(HALF * height)))
        x, y = int(round(head[0])), int(round(head[1]))
        h, w = image.shape[:2]
        if x - r < 0 or y - r < 0 or x + r + 1 > w or y + r + 1 > h:
            return
        self.patch = image[y - r:y + r + 1, x - r:x + r + 1].copy()

    def match(self, image: np.ndarray, predicted, height: float):
        """Best match near ``predicted``: (position (2,) px, score) or (None, 0)."""
        if self.patch is None:
            return None, 0.0
        r = self.patch.shape[0] // 2
        s = int(round(SEARCH * height)) + r
        x, y = int(round(predicted[0])), int(round(predicted[1]))
        h, w = image.shape[:2]
        x0, y0, x1, y1 = max(0, x - s), max(0, y - s), min(w, x + s + 1), min(h, y + s + 1)
        if x1 - x0 <= 2 * r + 1 or y1 - y0 <= 2 * r + 1:
            return None, 0.0
        ncc = cv2.matchTemplate(image[y0:y1, x0:x1], self.patch, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(ncc)
        score = SCORE * float(np.clip((best - NCC_FLOOR) / (NCC_FULL - NCC_FLOOR), 0.0, 1.0))
        return np.array([x0 + bx + r, y0 + by + r], float), score

    def add(self, image: np.ndarray, c: FrameCandidates, predicted, height: float) -> FrameCandidates:
        """``c`` with the match as one more head candidate (in place of the weakest)."""
        pos, score = self.match(image, predicted, height)
        if pos is None or score <= 0:
            return c
        head, head_score = c.head.copy(), c.head_score.copy()
        k = int(np.argmin(np.where(np.isnan(head[:, 0]), -1.0, head_score)))
        head[k], head_score[k] = pos, score
        return FrameCandidates(head, head_score, c.feet, c.feet_score, c.scale, c.window)

    def confirm(self, image: np.ndarray, c: FrameCandidates, head, height: float) -> None:
        """Update the patch where a clear detection of the detector's own lies on the followed head."""
        own = (c.head_score >= FOLLOW_SCORE) & ~np.isnan(c.head[:, 0])
        if not own.any():
            return
        d = np.linalg.norm(c.head[own] - np.asarray(head, float), axis=1)
        if d.min() <= CONFIRM * height:
            self.update(image, c.head[own][int(np.argmin(d))], height)
