"""The canonical 15-joint skeleton every stage speaks.

Joints are indexed in the order of :data:`JOINT_NAMES`; links (rigid bones) form a tree
rooted at the pelvis and are listed parents-first, so walking :data:`LINKS` in order
visits every parent before its children.  Left/right are the subject's own.
"""
from __future__ import annotations

import numpy as np

JOINT_NAMES = (
    "head", "neck",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_shoulder", "l_elbow", "l_wrist",
    "pelvis",
    "r_hip", "r_knee", "r_ankle",
    "l_hip", "l_knee", "l_ankle",
)
J = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
ROOT = JOINT_INDEX["pelvis"]

# (parent, child) by name, parents first: a topological order of the tree.
_LINKS_BY_NAME = (
    ("pelvis", "neck"),          # spine
    ("neck", "head"),
    ("neck", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
    ("neck", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
    ("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
    ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
)
LINKS = np.array([(JOINT_INDEX[p], JOINT_INDEX[c]) for p, c in _LINKS_BY_NAME], dtype=np.intp)
"""(L, 2) int array of (parent, child) joint indices, parents first."""
L = len(LINKS)
LINK_NAMES = tuple(f"{p}-{c}" for p, c in _LINKS_BY_NAME)
LINK_INDEX = {name: i for i, name in enumerate(LINK_NAMES)}
PARENT = np.full(J, -1, dtype=np.intp)
PARENT[LINKS[:, 1]] = LINKS[:, 0]
"""(J,) parent joint of each joint, -1 for the root."""
LINK_OF_CHILD = {int(c): i for i, (_, c) in enumerate(LINKS)}
"""Joint index -> index of the link that ends at it (every joint but the root)."""

UPPER_BODY = np.array([JOINT_INDEX[n] for n in (
    "head", "neck", "r_shoulder", "r_elbow", "r_wrist", "l_shoulder", "l_elbow", "l_wrist")])
LOWER_BODY = np.array([JOINT_INDEX[n] for n in (
    "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle")])
BODY_PARTS = {"upper": UPPER_BODY, "lower": LOWER_BODY}

SYMMETRIC_JOINTS = tuple((JOINT_INDEX["l_" + n], JOINT_INDEX["r_" + n])
                         for n in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"))
"""(left, right) joint index pairs."""
SYMMETRIC_LINKS = tuple((LINK_INDEX[a.replace("r_", "l_")], LINK_INDEX[a])
                        for a in LINK_NAMES if "r_" in a)
"""(left, right) link index pairs."""

# Link lengths between joint centres, as fractions of standing height H.
# Limbs and trunk: P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia
# parameters", J. Biomech. 29(9):1223-1230, 1996, Table 1 (males, stature 1741 mm):
# upper arm 281.7 mm, forearm 268.9 mm, thigh 422.2 mm, shank 434.0 mm, trunk from the
# suprasternale to the mid-hip-joint-centre point 531.9 mm.
# Head centre and shoulder width: Drillis & Contini's proportions in D. A. Winter,
# "Biomechanics and Motor Control of Human Movement", 4th ed., 2009, Fig. 4.1: shoulder
# height 0.818H, eye height 0.936H (the head's centre sits near eye level), biacromial
# width 0.259H.
# Hip joint centres: Harrington et al., J. Biomech. 40:595-602, 2007, put each 0.33 PW +
# 7.3 mm from the midline (PW the inter-ASIS width, about 0.23 m in adults of 1.74 m),
# so 0.085 m = 0.049H.  Winter's "hip width" (0.191H) is the body's breadth, not the
# distance between joint centres, and would double it.
_FRACTION_OF_HEIGHT = {
    "pelvis-neck": 531.9 / 1741,
    "neck-head": 0.936 - 0.818,
    "neck-r_shoulder": 0.259 / 2, "neck-l_shoulder": 0.259 / 2,
    "r_shoulder-r_elbow": 281.7 / 1741, "l_shoulder-l_elbow": 281.7 / 1741,
    "r_elbow-r_wrist": 268.9 / 1741, "l_elbow-l_wrist": 268.9 / 1741,
    "pelvis-r_hip": 0.049, "pelvis-l_hip": 0.049,
    "r_hip-r_knee": 422.2 / 1741, "l_hip-l_knee": 422.2 / 1741,
    "r_knee-r_ankle": 434.0 / 1741, "l_knee-l_ankle": 434.0 / 1741,
}
DEFAULT_HEIGHT_M = 1.70


def default_limb_lengths(height: float = DEFAULT_HEIGHT_M) -> np.ndarray:
    """Anthropometric limb lengths for a person of the given standing height.

    Parameters
    ----------
    height : float
        Standing height in the unit wanted for the result (metres by default).

    Returns
    -------
    lengths : ndarray of shape (L,)
        Length of each link in :data:`LINK_NAMES` order, left/right equal.
    """
    return np.array([_FRACTION_OF_HEIGHT[n] for n in LINK_NAMES], dtype=np.float64) * height


def symmetrise_lengths(lengths: np.ndarray) -> np.ndarray:
    """Average left and right link lengths, as the paper's symmetry constraint does.

    Parameters
    ----------
    lengths : ndarray of shape (..., L)

    Returns
    -------
    ndarray of shape (..., L)
    """
    out = np.array(lengths, dtype=np.float64, copy=True)
    for left, right in SYMMETRIC_LINKS:
        mean = 0.5 * (out[..., left] + out[..., right])
        out[..., left] = mean
        out[..., right] = mean
    return out


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Length of every link.

    Parameters
    ----------
    joints : ndarray of shape (..., J, D)

    Returns
    -------
    ndarray of shape (..., L)
    """
    joints = np.asarray(joints)
    return np.linalg.norm(joints[..., LINKS[:, 1], :] - joints[..., LINKS[:, 0], :], axis=-1)
