"""The scene builder as a program: rebuilds, resampling, skeleton tables, error cases.

Every build runs ``python -m scenes.build`` in a subprocess; truth-only builds
(``--no-render``) keep these fast.
"""
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenes import bvh_map

pytestmark = [pytest.mark.bpy, pytest.mark.slow,
              pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy")]

ROOT = Path(__file__).resolve().parents[2]
BVH = ROOT / "scenes" / "motion" / "cmu_002_07.bvh"


def run(*args):
    return subprocess.run([sys.executable, "-m", "scenes.build", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True)


def load(folder):
    with np.load(Path(folder) / "truth.npz") as d:
        return {k: d[k] for k in d.files}


def assert_same_truth(a, b, rows=slice(None)):
    assert set(a) == set(b)
    for key in a:
        if a[key].ndim and len(a[key]) == len(b[key][rows]) and key not in ("frames",):
            np.testing.assert_allclose(a[key], b[key][rows], atol=1e-9, err_msg=key) \
                if a[key].dtype.kind == "f" else np.testing.assert_array_equal(a[key], b[key][rows])


def test_rebuild_from_scene_json_gives_same_truth(small_scene, tmp_path):
    proc = run("--from-json", small_scene / "scene.json", "--out", tmp_path, "--no-render")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "COMPLETE").exists()
    assert_same_truth(load(tmp_path), load(small_scene))


def test_frame_range_and_fps_resampling(small_scene, tmp_path):
    """Output frame i is BVH time i/fps: 60 fps row 2k is 30 fps row k; A:B are rows A..B-1."""
    small = load(small_scene)
    proc = run("--bvh", BVH, "--out", tmp_path / "a", "--frames", "30:40", "--no-render")
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(load(tmp_path / "a")["joints_world"], small["joints_world"][30:40],
                               atol=1e-9)
    proc = run("--bvh", BVH, "--out", tmp_path / "b", "--frames", "0:20", "--fps", "60", "--no-render")
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(load(tmp_path / "b")["joints_world"][::2], small["joints_world"][:10],
                               atol=1e-9)


def test_cmu_bone_names_give_the_same_joints(small_scene, tmp_path):
    """The same clip with its bones renamed to the original CMU names maps onto the same
    canonical joints through the CMU table."""
    rename = {"CC_Base_Pelvis": "Hips", "CC_Base_Hip": "Root", "CC_Base_Spine01": "Spine",
              "CC_Base_Spine02": "Spine1", "CC_Base_NeckTwist01": "Neck", "CC_Base_Head": "Head"}
    for cc, cmu in (("L", "Left"), ("R", "Right")):
        rename.update({f"CC_Base_{cc}_Upperarm": f"{cmu}Arm", f"CC_Base_{cc}_Forearm": f"{cmu}ForeArm",
                       f"CC_Base_{cc}_Hand": f"{cmu}Hand", f"CC_Base_{cc}_Thigh": f"{cmu}UpLeg",
                       f"CC_Base_{cc}_Calf": f"{cmu}Leg", f"CC_Base_{cc}_Foot": f"{cmu}Foot",
                       f"CC_Base_{cc}_ToeBase": f"{cmu}ToeBase"})
    text = BVH.read_text()
    for old, new in rename.items():
        text = re.sub(rf"\b{old}\b", new, text)
    renamed = tmp_path / "cmu_names.bvh"
    renamed.write_text(text)
    assert bvh_map.choose_table(bvh_map.read_bvh_info(renamed).bones)[0] == "cmu"
    proc = run("--bvh", renamed, "--out", tmp_path / "s", "--frames", "0:120", "--size", "320x180",
               "--no-render")
    assert proc.returncode == 0, proc.stderr
    got, want = load(tmp_path / "s"), load(small_scene)
    for key in ("joints_world", "joints_2d", "joints_2d_ref", "K", "R", "t", "visible", "feet_2d"):
        np.testing.assert_allclose(got[key], want[key], atol=1e-9, err_msg=key)


def _broken_copies(tmp_path):
    text = BVH.read_text()
    truncated = tmp_path / "truncated.bvh"
    truncated.write_text(text[: len(text) // 2])
    not_bvh = tmp_path / "not.bvh"
    not_bvh.write_text("hello\n")
    unknown = tmp_path / "unknown.bvh"
    unknown.write_text(re.sub(r"\bCC_Base_R_Forearm\b", "Bone_042", text))
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    return truncated, not_bvh, unknown, blocker


def test_error_cases_exit_nonzero_with_one_clear_message(tmp_path):
    truncated, not_bvh, unknown, blocker = _broken_copies(tmp_path)
    out = tmp_path / "out"
    cases = [
        (("--bvh", tmp_path / "missing.bvh", "--out", out), "BVH file not found"),
        (("--bvh", truncated, "--out", out), "malformed BVH"),
        (("--bvh", not_bvh, "--out", out), "line 1 is not 'HIERARCHY'"),
        (("--bvh", unknown, "--out", out), "no bone for r_elbow (CC_Base_R_Forearm)"),
        (("--bvh", BVH, "--out", blocker / "sub"), "not writable"),
        (("--bvh", BVH, "--out", out, "--frames", "10:5"), "bad --frames"),
        (("--bvh", BVH, "--out", out, "--frames", "0:100000"), "has 563 output frames"),
        (("--bvh", BVH, "--out", out, "--frames", "x"), "bad --frames"),
        (("--bvh", BVH, "--out", out, "--size", "640by360"), "bad --size"),
        (("--bvh", BVH, "--out", out, "--size", "641x360", "--mp4"), "even width and height"),
        (("--bvh", BVH, "--out", out, "--motion-blur"), "needs --engine cycles"),
    ]
    for args, message in cases:
        proc = run(*args, "--no-render")
        assert proc.returncode == 2, (args, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr, proc.stderr
        assert not (out / "COMPLETE").exists()


def test_failed_rebuild_leaves_no_complete_marker(tmp_path):
    """A folder that held a finished scene stops looking complete when a rebuild fails
    part-way (here Blender's importer rejects a value the header check lets through)."""
    out = tmp_path / "scene"
    assert run("--bvh", BVH, "--out", out, "--frames", "0:5", "--no-render").returncode == 0
    assert (out / "COMPLETE").exists()
    lines = BVH.read_text().splitlines()
    motion = lines.index("MOTION")
    values = lines[motion + 5].split()
    values[3] = "abc"
    lines[motion + 5] = " ".join(values)
    bad = tmp_path / "bad_value.bvh"
    bad.write_text("\n".join(lines) + "\n")
    proc = run("--bvh", bad, "--out", out, "--frames", "0:5", "--no-render")
    assert proc.returncode == 2, proc.stderr
    assert "importer failed" in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "COMPLETE").exists()
