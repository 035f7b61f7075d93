"""The batch: exit codes for every kind of bad input, the two phases, and a whole run on a scene."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from keypose.addon import batch, pipeline
from keypose.engine import annotations as annotations_io
from keypose.engine.skeleton import JOINT_NAMES

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def frames_dir(tmp_path):
    """Six numbered 64x48 PNG frames: a video as far as the batch's input checks go."""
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
    out, err = capsys.readouterr()
    return code, out, err


def test_missing_video_exits_2_naming_it(tmp_path, capsys):
    code, _, err = _run(capsys, "--video", tmp_path / "nope.mp4", "--out", tmp_path / "out")
    assert code == pipeline.EXIT_BAD_INPUT == 2
    assert "nope.mp4" in err and "no such video" in err
    assert not (tmp_path / "out").exists()  # nothing written for a run that cannot start


@pytest.mark.parametrize("doc, words", [
    (_doc(version=2), "version 2"),
    (_doc(format="something-else"), "not a keypose-annotations file"),
    (_doc(joint_names=list(JOINT_NAMES[:-1]) + ["l_toe"]), "unknown joint name"),
    (_doc(keyframes=[{"frame": 2, "joints": {"left_knee": [1, 2]}}]), "unknown joint 'left_knee'"),
    (_doc(image_size=[640, 360]), "does not match the video"),
])
def test_unreadable_annotations_exit_2(tmp_path, capsys, frames_dir, doc, words):
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", tmp_path / "out")
    assert code == 2, err
    assert words in err and str(ann) in err


def test_annotations_that_are_not_json_exit_2(tmp_path, capsys, frames_dir):
    ann = tmp_path / "ann.json"
    ann.write_text("{not json")
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", tmp_path / "out")
    assert code == 2 and "cannot read annotations" in err


@pytest.mark.parametrize("option, value, words", [
    ("--frames", "9:3", "--frames"), ("--frames", "x", "--frames"), ("--alpha", "1.5", "--alpha"),
    ("--T", "0", "--T"), ("--beta", "-1", "--beta"),
])
def test_bad_options_exit_2(tmp_path, capsys, frames_dir, option, value, words):
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out", option, value)
    assert code == 2 and words in err


def test_frames_past_the_end_exit_2(tmp_path, capsys, frames_dir):
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out", "--frames", "10:20")
    assert code == 2 and "frame range" in err


def test_without_annotations_phase_one_writes_the_set_up_template_and_exits_3(tmp_path, capsys, frames_dir):
    out, ann = tmp_path / "out", tmp_path / "ann.json"
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", out, "--frames", "2:6")
    assert code == pipeline.EXIT_ANNOTATE == 3
    assert str(ann) in err and "frame 2" in err
    doc = json.loads(ann.read_text())
    assert doc["format"] == "keypose-annotations" and doc["image_size"] == [64, 48]
    assert doc["setup"] == {"frame": 2, "head": None, "l_foot": None, "r_foot": None}
    # Run again without filling it in: the file is the person's, it is read and refused.
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", out, "--frames", "2:6")
    assert code == 2 and "every setup mark" in err
    assert json.loads(ann.read_text()) == doc


def test_output_folder_of_another_run_exits_4_and_overwrite_keeps_annotations(tmp_path, capsys, frames_dir):
    out = tmp_path / "out"
    # A first run (phase one: set-up needed) on frames 0..3 claims the folder.
    assert _run(capsys, "--video", frames_dir, "--out", out, "--frames", "0:3")[0] == 3
    run = json.loads((out / "run.json").read_text())
    assert run["identity"]["frames"] == [0, 3]
    (out / "result.npz").write_bytes(b"a previous result")
    ann = out / "annotations.json"
    assert ann.exists()  # the template, now the person's file
    ann_text = ann.read_text()

    code, _, err = _run(capsys, "--video", frames_dir, "--out", out, "--frames", "1:4")
    assert code == pipeline.EXIT_OUTPUT_BUSY == 4
    assert "--overwrite" in err and "frames [0, 3]" in err
    assert (out / "result.npz").exists()

    # The same run again is not "another run": it gets past the folder check to the
    # unfilled template (exit 2, the set-up marks are missing), not 4.
    code, _, err = _run(capsys, "--video", frames_dir, "--out", out, "--frames", "0:3")
    assert code == 2 and "every setup mark" in err

    other_ann = tmp_path / "other.json"
    code, _, _ = _run(capsys, "--video", frames_dir, "--out", out, "--frames", "1:4", "--overwrite",
                      "--annotations", other_ann)
    assert code == 3 and other_ann.exists()
    assert not (out / "result.npz").exists()
    assert ann.read_text() == ann_text  # the earlier annotation file survives --overwrite
    assert json.loads((out / "run.json").read_text())["identity"]["frames"] == [1, 4]


def test_overwrite_checks_inputs_before_deleting(tmp_path, capsys, frames_dir):
    out = tmp_path / "out"
    assert _run(capsys, "--video", frames_dir, "--out", out, "--frames", "0:3")[0] == 3
    (out / "result.npz").write_bytes(b"a previous result")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_doc(version=7)))
    code, _, _ = _run(capsys, "--video", frames_dir, "--out", out, "--overwrite", "--annotations", bad)
    assert code == 2
    assert (out / "result.npz").read_bytes() == b"a previous result"


def test_results_without_a_run_file_count_as_another_run(tmp_path, capsys, frames_dir):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.html").write_text("<html></html>")
    code, _, err = _run(capsys, "--video", frames_dir, "--out", out)
    assert code == 4 and "report.html" in err


def test_out_that_is_a_file_exits_2(tmp_path, capsys, frames_dir):
    (tmp_path / "out").write_text("x")
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out")
    assert code == 2 and "is a file" in err


def test_python_dash_m_entry_bootstraps_the_package(tmp_path):
    """`python -m addon.batch` from the repo root: addon is then a top-level package."""
    res = subprocess.run([sys.executable, "-m", "addon.batch", "--", "--video", str(tmp_path / "none"),
                          "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    assert "no such video" in res.stderr
    res = subprocess.run([sys.executable, "-m", "addon.batch", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0 and "Exit codes" in res.stdout
