"""The batch checks the annotation file against the video before any work (issue 17)."""
import json

import cv2
import numpy as np
import pytest

from keypose.addon import batch
from keypose.engine.skeleton import JOINT_NAMES


@pytest.fixture
def frames_dir(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    for i in range(6):
        cv2.imwrite(str(d / f"{i:05d}.png"), np.full((48, 64, 3), 30 * i, np.uint8))
    return d


def _doc(**over):
    doc = {"format": "keypose-annotations", "version": 1, "image_size": [64, 48],
           "joint_names": list(JOINT_NAMES), "limb_lengths": None,
           "setup": {"frame": 0, "head": [30, 5], "l_foot": [25, 45], "r_foot": [35, 45]}, "keyframes": []}
    doc.update(over)
    return doc


def _run(capsys, *argv):
    code = batch.main([str(a) for a in argv])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("doc, words", [
    (_doc(keyframes=[{"frame": 500, "joints": {"head": [1, 2]}}]), "keyframe 500 is outside the video (frames 0..5"),
    (_doc(setup={"frame": 9, "head": [30, 5], "l_foot": [25, 45], "r_foot": [35, 45]}),
     "set-up frame 9 is outside the video"),
    (_doc(keyframes=[{"frame": 2, "joints": {"head": [1000, 2]}}]), "is outside x -64..128"),
    (_doc(image_size=[64.5, 48]), "image_size must be [width, height]"),
    (_doc(version=True), "version True is not supported"),
    (_doc(keyframes=[{"frame": 2, "parts": []}]), "keyframe 2: parts must be"),
    (_doc(keyframes=[{"frame": 2, "depth": {"neck-head": ["away"]}}]), "keyframe 2, link neck-head: depth must be"),
    (_doc(joint_names=None), "joint_names must be the list"),
])
def test_annotations_that_do_not_fit_the_video_exit_2_before_any_work(tmp_path, capsys, frames_dir, doc, words):
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    out = tmp_path / "out"
    code, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", out)
    assert code == 2, err
    assert words in err and str(ann) in err and "Traceback" not in err
    assert not out.exists()                       # refused before anything was written


def test_a_folder_with_a_gap_exits_2_naming_it(tmp_path, capsys, frames_dir):
    (frames_dir / "00003.png").unlink()
    code, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out")
    assert code == 2 and "skip from 00002.png to 00004.png (number 3 missing" in err
