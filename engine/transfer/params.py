"""The transfer's parameters: lengths as fractions of the subject's image height, thresholds."""
from __future__ import annotations

import numpy as np

from ..skeleton import J, L, LINKS, LOWER_BODY


# -- parameters, as fractions of H (head-to-feet height in the frame) unless said otherwise ----
RADIUS = 0.10
"""Neighbourhood of a joint: about half a forearm (0.146 of standing height, Winter 2009)."""
MATCH_DISTANCE = 0.08
"""Farthest an edge element's correspondence may be (after the joint's current shift)."""
MAX_ANGLE_DEG = 45.0
"""Largest orientation difference of corresponding edge elements (paper section 4.1)."""
OTHER_LINK_WEIGHT = 0.25
"""Weight of a nearby edge element that belongs to a link not meeting at the joint."""
OTHER_PART_WEIGHT = 0.25
"""Weight of an edge element of the other body part (its pose comes from another keyframe)."""
ICP_ITERATIONS = 2
"""Re-matching rounds after the weighted-median start (more changed nothing measurable)."""
CONVERGED = 0.1
"""Re-matching stops once no joint's shift changes by more than this (px)."""
PATCH = 0.035
"""Half-size of the appearance patch around a joint."""
SEARCH = 0.035
"""Half-size of the window the patch is searched in (beyond the transferred position)."""
NCC_ACCEPT = 0.5
"""Correlation at which the refined position is trusted over the transferred one."""
NCC_GAIN = 0.05
"""Least gain of the correlation peak over the transferred position for the patch to move it."""
NCC_TIE = 0.02
"""Correlations closer than this to the peak are treated as equally good (image noise)."""
LIMB_TOLERANCE = 0.15
"""Relative change of a link's apparent length accepted before it is pulled back."""
AGREE = 0.04
"""Transfer/refinement disagreement at which confidence falls to exp(-1/2)."""
MIN_HEIGHT_PX = 8.0
"""Below this head-to-feet height the subject cannot be transferred (a lost frame)."""

KEYFRAMES_PER_FRAME = 2
"""Keyframes combined per frame and body part: the assigned one and the next nearest in C.
1 is the paper's method exactly; more average out the annotation errors of similar keyframes."""
PRIOR_MIN = 0.05
"""A further keyframe whose prior weight ``exp(-(d - d_assigned) / beta)`` is below this is skipped."""

METHODS = ("copy", "transfer", "full")
"""``copy``: aligned keyframe joints; ``transfer``: plus edge translation; ``full``: plus refinement."""

_COS_MAX_ANGLE = np.cos(np.deg2rad(MAX_ANGLE_DEG))
_LABEL_GAP = 1.0e6  # label axis spacing in the k-d tree: no cross-label neighbour within reach
_K_NEIGHBOURS = 6

# Links meeting at each joint: (J, L) bool.
_INCIDENT = np.zeros((J, L), bool)
_INCIDENT[LINKS[:, 0], np.arange(L)] = True
_INCIDENT[LINKS[:, 1], np.arange(L)] = True
_PART_OF_JOINT = np.zeros(J, np.int64)
_PART_OF_JOINT[LOWER_BODY] = 1
