"""The scenes' flat colours and court layout (plain Python, so tests can check rendered
pixels against them).

sRGB 0-255.  Materials store the linear values; the Standard view transform and flat
lighting render each one back as exactly this colour (up to anti-aliased edges).
"""
from __future__ import annotations

import numpy as np

COLOURS = {
    "skin": (226, 176, 140), "hair": (45, 30, 22), "shirt": (196, 38, 48),
    "shorts": (28, 32, 44), "shoes": (246, 246, 246),
    "court": (52, 96, 150), "surround": (62, 122, 82), "lines": (250, 250, 250),
    "racket": (34, 34, 34), "strings": (232, 222, 160), "world": (172, 186, 200),
}
BODY = ("skin", "hair", "shirt", "shorts", "shoes")
"""Colours of the person (the racket is not the person)."""


def srgb_to_linear(rgb) -> np.ndarray:
    """(..., 3) 0-255 sRGB -> linear floats in [0, 1]."""
    c = np.asarray(rgb, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# ITF court, metres.  The player's mean position is the world origin, facing +y; the near
# baseline's centre line is BASELINE_Y in front of them.
COURT_LENGTH, COURT_DOUBLES, COURT_SINGLES = 23.77, 10.97, 8.23
SERVICE_FROM_BASELINE = 11.885 - 6.40
BASELINE_Y, BASELINE_WIDTH, LINE_WIDTH = 0.4, 0.10, 0.05
LINE_HEIGHT = 0.008                 # above the ground (z = 0) and the court (0.004)
