"""Colour regions learnt from a set-up frame, on a constructed image with known colours."""
import cv2
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.regions import label_regions, learn_regions, part_of, subject_box, to_lab

BG, SHIRT, SHORTS, SKIN = (140, 90, 50), (40, 40, 200), (60, 30, 20), (150, 190, 230)
LINE = SKIN
HEAD, FEET = np.array([160.0, 60.0]), np.array([[145.0, 250.0], [175.0, 250.0]])


def person(shift=(0, 0), arm_up=False, noise_seed=0):
    """A 320x300 frame: court-blue background with a white line, and a figure."""
    img = np.zeros((300, 320, 3), np.uint8)
    img[:] = BG
    cv2.line(img, (0, 270), (319, 270), LINE, 3)   # a line of skin colour across the whole frame
    dx, dy = shift
    o = lambda x, y: (int(x + dx), int(y + dy))  # noqa: E731
    cv2.circle(img, o(160, 60), 14, SKIN, -1)
    cv2.rectangle(img, o(138, 78), o(182, 150), SHIRT, -1)
    cv2.rectangle(img, o(138, 150), o(182, 185), SHORTS, -1)
    cv2.line(img, o(148, 185), o(145, 250), SKIN, 12)
    cv2.line(img, o(172, 185), o(175, 250), SKIN, 12)
    arm_end = (200, 40) if arm_up else (195, 150)
    cv2.line(img, o(182, 85), o(*arm_end), SKIN, 8)
    rng = np.random.default_rng(noise_seed)  # sensor noise: any seed
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


def setup():
    return {"frame": 0, "head": HEAD, "l_foot": FEET[0], "r_foot": FEET[1]}


def lab_of(bgr):
    return to_lab(np.array([[bgr]], np.uint8))[0, 0]


def test_learns_subject_colours_not_background():
    model = learn_regions(person(), setup())
    found = [min(np.linalg.norm(model.centres - lab_of(c), axis=1)) for c in (SHIRT, SHORTS, SKIN)]
    assert max(found) < 8, found  # each subject colour has a region centre within ~8 Delta E
    assert min(np.linalg.norm(model.centres - lab_of(BG), axis=1)) > 20
    assert model.n_regions <= 6 and not model.warnings


def test_labels_follow_the_subject_and_drop_background():
    model = learn_regions(person(), setup())
    shirt = int(np.argmin(np.linalg.norm(model.centres - lab_of(SHIRT), axis=1)))
    img = person(shift=(30, 5), arm_up=True, noise_seed=1)
    head, feet = HEAD + (30, 5), FEET + (30, 5)
    labels, (x0, y0) = label_regions(img, model, head, feet)
    at = lambda x, y: labels[int(y) - y0, int(x) - x0]  # noqa: E731
    assert at(190, 120) == shirt           # shirt centre (shifted)
    assert at(240, 120) == -1              # background beside the subject
    assert at(198, 170) != shirt and at(198, 170) >= 0  # shorts: a region of their own
    assert at(225, 60) >= 0                # the raised arm: skin
    # The line crosses the whole box: background, although it has the colour of skin.
    assert at(177, 220) >= 0 and (labels[270 - y0, :] == -1).all()


def test_part_of_hip_line():
    pts = np.array([HEAD, [160, 120], [160, 170], FEET.mean(0)])
    # Hip at 0.55 of the way from feet (250) to head (60): y = 250 - 0.55 * 190 = 145.5
    np.testing.assert_array_equal(part_of(pts, HEAD, FEET), [0, 0, 1, 1])


def test_subject_box_clipped():
    box = subject_box(HEAD, FEET, (320, 300))
    d = 190.0
    assert box[0] == pytest.approx(145 - 0.55 * d, abs=1.5) and box[1] == 0
    assert box[2] == pytest.approx(175 + 0.55 * d, abs=2) and box[3] == pytest.approx(250 + 0.12 * d, abs=2)


def test_bad_setup():
    img = person()
    with pytest.raises(EngineError, match="apart"):
        learn_regions(img, {"head": (10, 10), "l_foot": (11, 12), "r_foot": (12, 11)})
    with pytest.raises(EngineError, match="l_foot"):
        learn_regions(img, {"head": (10, 10)})
    with pytest.raises(EngineError, match="not inside"):
        learn_regions(img, {"head": (1000, 1000), "l_foot": (1000, 1200), "r_foot": (1010, 1200)})
    partly = learn_regions(img, {"head": HEAD, "l_foot": FEET[0] + (0, 60), "r_foot": FEET[1]})
    assert any("outside" in w for w in partly.warnings)
