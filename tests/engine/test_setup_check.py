"""The set-up check on cluttered frames: the local surround rescues marks the frame-wide colours
lose, weak marks are named, a frame without the person is refused with other frames proposed,
and OpenCV's people detector proposes a set-up on real footage."""
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine import localise as L
from keypose.engine.frames import open_frames
from keypose.engine.setup_check import check_setup, learn_subject

REAL = Path("/work/shared/data/real")
SHOE, FLOOR, WALL, SKIN, SHIRT = (45, 45, 50), (235, 235, 235), (120, 110, 160), (150, 180, 220), (30, 30, 30)
HEAD, FEET = (160, 60), ((148, 262), (172, 262))
SETUP = {"frame": 0, "head": HEAD, "l_foot": FEET[1], "r_foot": FEET[0]}


def cluttered(lettering: bool = True, person: bool = True) -> np.ndarray:
    """A person on a white floor before a wall covered in shoe-coloured lettering."""
    img = np.zeros((300, 320, 3), np.uint8)
    img[:] = WALL
    img[230:] = FLOOR
    if lettering:  # dark round letters: the shoes' colour is everywhere but at the feet
        for x in range(12, 320, 26):
            for y in (20, 120, 190):
                cv2.circle(img, (x, y), 7, SHOE, -1)
    if person:
        cv2.circle(img, HEAD, 13, SKIN, -1)
        cv2.rectangle(img, (140, 75), (180, 175), SHIRT, -1)
        for fx, fy in FEET:
            cv2.line(img, (fx, 175), (fx, fy - 6), SKIN, 10)
            cv2.ellipse(img, (fx, fy), (8, 5), 0, 0, 360, SHOE, -1)
    return np.clip(img + np.random.default_rng(0).normal(0, 2, img.shape), 0, 255).astype(np.uint8)


def test_local_surround_rescues_marks_the_whole_frame_loses():
    img = cluttered()
    with pytest.raises(EngineError, match="no round feet-coloured blob"):
        L.learn_head_feet(img, SETUP)                       # what real footage hit (exit 2)
    model, notes, weak = learn_subject(img, SETUP)
    assert weak == [] and any("surroundings" in n for n in notes)
    # The feet found on the frame inside the tracker's window are the marked ones.
    win = (120, 230, 200, 290)
    cand = L.detect_candidates(img, model, model.height, feet_window=win, head_window=(130, 30, 190, 90))
    d = np.linalg.norm(cand.feet[:2, None] - np.asarray(FEET, float)[None], axis=2).min(axis=0)
    assert (d < 4).all(), cand.feet[:3]
    assert np.linalg.norm(cand.head[0] - HEAD) < 4
    # A frame the whole-frame model handles is learnt as before, with nothing to say.
    plain = cluttered(lettering=False)
    model, notes, weak = learn_subject(plain, SETUP)
    assert notes == [] and weak == []


def test_frame_without_the_person_names_the_weak_mark_and_proposes_frames(tmp_path):
    folder = tmp_path / "v"
    folder.mkdir()
    for i in range(4):
        cv2.imwrite(str(folder / f"{i:05d}.png"), cluttered(person=False))
    src = open_frames(folder, fps=25)
    with pytest.raises(EngineError) as exc:
        check_setup(src, SETUP)
    msg = str(exc.value)
    assert "set-up frame 0" in msg and "weak" in msg and ("feet" in msg or "head" in msg)
    assert "choose another set-up frame" in msg


@pytest.mark.skipif(not (REAL / "clean_and_jerk.mp4").exists(), reason="needs ../shared/data/real")
def test_real_footage_gets_past_setup_and_the_detector_proposes_marks():
    from keypose.engine.person import propose_marks, rank_frames
    src = open_frames(REAL / "clean_and_jerk.mp4")
    setup = json.loads((REAL / "clean_and_jerk.setup.json").read_text())["setup"]
    notes = check_setup(src, setup)                        # no EngineError: the set-up is accepted
    assert any("surroundings" in n for n in notes)
    # The person marked by hand on frame 100 stands on the same spot on frame 41 (bar on the shoulders).
    (frame, _, person), = rank_frames(src, frames=[41])
    marks = propose_marks(person)
    H = L.estimate_height(setup)
    for name in ("head", "l_foot", "r_foot"):
        assert np.linalg.norm(np.subtract(marks[name], setup[name])) < 0.05 * H, (name, marks[name])


def test_person_gate_keeps_the_head_search_on_the_person():
    from keypose.engine.person_gate import PersonGate
    from keypose.engine.setup_check import person_gate
    img = cluttered()
    cv2.circle(img, (290, 40), 13, SKIN, -1)        # a head-like skin blob in the crowd
    model, notes, _ = learn_subject(img, SETUP)
    gate = person_gate(model, notes, (320, 300))
    assert isinstance(gate, PersonGate)             # cluttered: gated
    hw, fw = gate.windows(1, img, None, None)       # the tracker lost the subject: whole frame
    cand = L.detect_candidates(img, model, model.height, head_window=hw, feet_window=fw)
    assert np.linalg.norm(cand.head[0] - HEAD) < 4
    assert not (np.linalg.norm(cand.head - (290, 40), axis=1) < 10).any()
    # Footage the frame-wide colours handle is tracked as before: no gate.
    plain = cluttered(lettering=False)
    assert person_gate(*learn_subject(plain, SETUP)[:2], (320, 300)) is None
