"""The head guard on constructed frames: a head has the torso beside it, a raised hand little and
a plate none (engine/localise/support.py); the head's patch is found again where the detector
sees no round blob, and is renewed only from the detector's own heads (head_template.py)."""
import cv2
import numpy as np
import pytest

from keypose.engine.localise import FrameCandidates
from keypose.engine.localise.colour import attach_torso, learn_torso
from keypose.engine.localise.head_template import HeadTemplate
from keypose.engine.localise.support import guard_scores, torso_support

BG, SHIRT, SKIN, PLATE = (150, 140, 200), (30, 30, 30), (120, 160, 220), (40, 40, 60)
H = 180.0


def person(arms_up: bool = True, plate=(260, 40)) -> np.ndarray:
    """A 320x256 frame: head (160, 52), singlet below it, arms beside the head, a dark plate."""
    img = np.zeros((256, 320, 3), np.uint8)
    img[:] = BG
    cv2.rectangle(img, (135, 70), (185, 140), SHIRT, -1)          # torso from 0.1 H under the head
    cv2.circle(img, (160, 52), 12, SKIN, -1)
    for sx in (135, 185):
        end = (sx + (sx - 160) // 2, 15) if arms_up else (sx + (sx - 160), 130)
        cv2.line(img, (sx, 75), end, SKIN, 9)
    cv2.circle(img, plate, 20, PLATE, -1)
    cv2.line(img, (120, 15), (300, 15), (200, 200, 200), 3)
    return img


SETUP = {"frame": 0, "head": (160.0, 52.0), "l_foot": (175.0, 215.0), "r_foot": (145.0, 215.0)}


def test_the_head_has_the_torso_beside_it_a_hand_and_a_plate_do_not():
    img = person()
    hist = learn_torso(person(arms_up=False), SETUP, H)
    head, hand, plate = (160, 52), (122, 18), (260, 40)
    s = torso_support(img, np.array([head, hand, plate, (np.nan, np.nan)], float), hist, H)
    assert s[0] > 0.1
    assert s[1] < 0.8 * s[0] and s[2] < 0.2 * s[0] and s[3] == 0
    g = guard_scores(np.ones(4), s, s[0])
    assert g[0] == pytest.approx(1.0) and g[2] < 0.05 and g[3] == 0


def test_attach_torso_sets_the_setup_support():
    class M:                                    # the fields attach_torso reads and writes
        setup, height = SETUP, H
    m = attach_torso(M(), person(arms_up=False))
    assert m.torso_hist.shape == (8, 16, 16) and m.torso_ref > 0.1


def test_the_head_patch_is_found_again_and_renewed_only_by_the_detector():
    rng = np.random.default_rng(0)
    frame0 = person()
    tex = rng.integers(0, 60, (17, 17, 3)).astype(np.uint8)       # a face's texture
    frame0[44:61, 152:169] = np.clip(frame0[44:61, 152:169].astype(int) + tex - 30, 0, 255)
    t = HeadTemplate(frame0, (160, 52), H)
    moved = np.roll(frame0, (3, -4), axis=(0, 1))                 # the head now at (156, 55)
    pos, score = t.match(moved, (160, 52), H)
    assert np.linalg.norm(pos - (156, 55)) <= 1 and score > 0.5
    c = FrameCandidates.empty(H, 4)
    c.head[0], c.head_score[0] = (260, 40), 1.0                  # only the plate was detected
    added = t.add(moved, c, (160, 52), H)
    assert np.nanmin(np.linalg.norm(added.head - (156, 55), axis=1)) <= 1 and added.head_score[0] == 1.0
    before = t.patch.copy()
    t.confirm(moved, c, (156, 55), H)         # the detector saw no head there: patch kept...
    assert np.array_equal(t.patch, before)
    c.head[1], c.head_score[1] = (156.5, 55.0), 0.9
    lit = cv2.add(moved, np.full_like(moved, 12))                 # the same head, lit otherwise
    t.confirm(lit, c, (156, 55), H)           # ...a clear detection on the followed head renews it
    assert np.array_equal(t.patch, lit[55 - 18:55 + 19, 156 - 18:156 + 19])
