"""The batch: exit codes for every kind of bad input, the two phases, and a whole run on a scene."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from keypose import runner
from keypose.addon import batch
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
    assert code == runner.EXIT_BAD_INPUT == 2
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


# The annotation file is checked against the video before any work (issue 17).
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
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", out)
    assert code == 2, err
    assert words in err and str(ann) in err and "Traceback" not in err
    assert not out.exists()                       # refused before anything was written


def test_a_folder_with_a_gap_exits_2_naming_it(tmp_path, capsys, frames_dir):
    (frames_dir / "00003.png").unlink()
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out")
    assert code == 2 and "skip from 00002.png to 00004.png (number 3 missing" in err


def test_annotations_that_are_not_json_exit_2(tmp_path, capsys, frames_dir):
    ann = tmp_path / "ann.json"
    ann.write_text("{not json")
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", tmp_path / "out")
    assert code == 2 and "cannot read annotations" in err


@pytest.mark.parametrize("option, value, words", [
    ("--frames", "9:3", "--frames"), ("--frames", "x", "--frames"), ("--alpha", "1.5", "--alpha"),
    ("--T", "0", "--T"), ("--beta", "-1", "--beta"), ("--fps", "0", "--fps"), ("--fps", "nan", "--fps"),
    ("--person-height", "175", "--person-height"), ("--focal-px", "-3", "--focal-px"),
])
def test_bad_options_exit_2(tmp_path, capsys, frames_dir, option, value, words):
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out", option, value)
    assert code == 2 and words in err


def test_bad_truth_or_camera_exit_2(tmp_path, capsys, frames_dir):
    short = tmp_path / "truth.npz"
    np.savez(short, joints_cam=np.zeros((3, 15, 3)), joints_2d=np.zeros((3, 15, 2)))
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "o1", "--simulate-annotator", short)
    assert code == 2 and "the truth has 3 frames" in err
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "o2", "--simulate-annotator",
                        tmp_path / "none.npz")
    assert code == 2 and "truth file not found" in err
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"K": np.eye(3).tolist(), "R": np.eye(2).tolist(), "t": [0, 0, 0]}))
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "o3", "--reference-camera", cam)
    assert code == 2 and "--reference-camera" in err and "3x3" in err
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "o4", "--reference-camera",
                        tmp_path / "none.json")
    assert code == 2 and "not found" in err
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 5))


def test_frames_past_the_end_exit_2(tmp_path, capsys, frames_dir):
    code, _, err = _run(capsys, "--video", frames_dir, "--out", tmp_path / "out", "--frames", "10:20")
    assert code == 2 and "frame range" in err


def test_without_annotations_phase_one_writes_the_set_up_template_and_exits_3(tmp_path, capsys, frames_dir):
    out, ann = tmp_path / "out", tmp_path / "ann.json"
    code, _, err = _run(capsys, "--video", frames_dir, "--annotations", ann, "--out", out, "--frames", "2:6")
    assert code == runner.EXIT_ANNOTATE == 3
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
    assert code == runner.EXIT_OUTPUT_BUSY == 4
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
    r = _run(capsys, "--video", frames_dir, "--out", out, "--frames", "0:3")
    assert r[0] == 3, r[2]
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


def test_blender_dash_p_entry_runs_from_any_folder(small_scene, tmp_path):
    """`blender -b -P addon/batch.py -- ...` as Blender runs it: bpy already imported, the
    script executed as __main__ by path, Blender's own arguments before `--`, another cwd.
    (No Blender binary here: the pinned bpy wheel stands in for it.)"""
    script = ROOT / "addon" / "batch.py"
    out = tmp_path / "out"
    argv = ["blender", "-b", "-P", str(script), "--", "--video", str(small_scene / "main"), "--out", str(out),
            "--simulate-annotator", str(small_scene / "truth.npz"), "--no-render"]
    code = ("import runpy, sys, bpy\n"
            f"sys.argv = {argv!r}\n"
            f"runpy.run_path({str(script)!r}, run_name='__main__')\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert (out / "result.npz").exists() and (out / "metrics.json").exists()
    assert "PA-MPJPE" in res.stdout


# ------------------------------------------------------------------------------ on a real scene
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


def _batch(*argv, timeout=1200):
    """The batch as a person runs it: `python -m addon.batch` from the repo root."""
    return subprocess.run([sys.executable, "-m", "addon.batch", *[str(a) for a in argv]], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def e2e(small_scene, tmp_path_factory):
    """One whole run on the small scene with the simulated annotator (analysis cached in out/cache)."""
    out = tmp_path_factory.mktemp("batch") / "run"
    res = _batch("--video", small_scene / "main", "--out", out, "--simulate-annotator", small_scene / "truth.npz",
                 "--reference-camera", small_scene / "truth.npz", "--reference-video", small_scene / "reference")
    return small_scene, out, res


def test_batch_end_to_end_writes_every_output(e2e):
    from keypose.engine import results
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    truth = np.load(scene / "truth.npz")
    n = truth["joints_cam"].shape[0]
    result = results.load(out / "result.npz")
    assert result["joints_3d"].shape == (n, 15, 3)
    annotated = set(int(f) for f in result["annotated_frames"])
    assert annotated == set(int(f) for f in np.r_[result["keyframes_upper"], result["keyframes_lower"]])
    bvh = (out / "motion.bvh").read_text()
    assert bvh.startswith("HIERARCHY") and f"Frames: {n}" in bvh
    assert (out / "scene.blend").stat().st_size > 10_000
    tiles = sorted((out / "verify").glob("frame_*.png"))
    sheet = cv2.imread(str(out / "verify" / "contact_sheet.png"))
    assert len(tiles) >= 10 and sheet is not None and sheet.shape[1] > 600
    # Side and top views of the 3D beside the input frame, with no second camera needed.
    checks = sorted((out / "verify").glob("check_*.png"))
    assert len(checks) >= 10 and cv2.imread(str(out / "verify" / "check_sheet.png")) is not None
    assert "The 3D from the side and from above" in (out / "report.html").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == n and metrics["annotated_frames"] == len(annotated)
    # Progress went to stderr with a rate and time left; the summary to stdout.
    assert "/s" in res.stderr and "left" in res.stderr
    assert "PA-MPJPE" in res.stdout and "report:" in res.stdout


def test_batch_writes_world_arrays_that_follow_the_scene_camera(e2e):
    from scipy.spatial.transform import Rotation
    from keypose.engine import results
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    truth = np.load(scene / "truth.npz")
    r = results.load(out / "result.npz")
    n = len(r["joints_3d"])
    assert r["joints_world"].shape == (n, 15, 3) and r["contact"].shape == (n, 2)
    assert r["contact"].dtype == bool and r["contact"].any()
    assert np.isfinite(r["joints_world"]).all() and "camera: world placement" in res.stderr
    # the camera's turn relative to frame 0 is the scene's (its own world differs by a rotation)
    rel = r["camera_R"] @ np.transpose(r["camera_R"][0])
    rel_true = truth["R"] @ truth["R"][0].T
    err = np.degrees(Rotation.from_matrix(np.transpose(rel, (0, 2, 1)) @ rel_true).magnitude())
    assert np.median(err) < 0.5
    zoom, zoom_true = r["focal_px"] / r["focal_px"][0], truth["K"][:, 0, 0] / truth["K"][0, 0, 0]
    assert np.median(np.abs(zoom / zoom_true - 1)) < 0.02
    # z up and the ground at 0: the head is above the ankles, the lowest ankle near ankle height
    assert (r["joints_world"][:, 0, 2] > r["joints_world"][:, [11, 14], 2].max(axis=1)).all()
    assert abs(np.percentile(r["joints_world"][:, [11, 14], 2], 5) - 0.039 * 1.75) < 0.05


def test_batch_report_loads_its_images_in_chromium(e2e, tmp_path):
    import shutil
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    exe = shutil.which("chromium")
    assert exe, "chromium is not installed: run `make browser` (apt-get install -y chromium)"
    page = out / "report.html"
    dom = subprocess.run([exe, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'p'}", "--virtual-time-budget=10000",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    body = dom.stdout[dom.stdout.find("<body"):][:300]
    assert 'data-images="loaded"' in body, body
    total = int(body.split('data-images-total="')[1].split('"')[0])
    # Two matrices, two occurrence graphs, the keyframe sheet, the error plots (refined and
    # interpolation, each the MAP lift beside Taylor's), two confidence pictures, the
    # verification sheet, the side/top check views and the path on the ground.
    assert total == 12, body


def _pa(e2e):
    from keypose.engine import metrics, results
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    truth = np.load(scene / "truth.npz")
    result = results.load(out / "result.npz")
    refined = np.nanmean(metrics.pa_mpjpe(result["joints_3d"], truth["joints_cam"]))
    interpolated = np.nanmean(metrics.pa_mpjpe(result["initial_joints_3d"], truth["joints_cam"]))
    return refined, interpolated, json.loads((out / "metrics.json").read_text())


def test_batch_headline_figures(e2e):
    """The figures the batch reports are the truth's, and within the bands `make bench` measured.

    `make bench` (BENCHMARKS.md, 2026-12-12 15:54 UTC; whole clips at 640x360 and the
    1800-frame sequence): PA-MPJPE 55-83 mm, reference-view error 0.035-0.057 of the height,
    PCK@10% 0.95-1.0, 1.2-13% of frames annotated.  This scene (120 frames, 320x180) measured
    63-71 mm and 0.043-0.05; before the Bayesian lift it measured 110-123 mm and 0.076-0.108,
    which these bounds would catch.
    """
    refined, interpolated, reported = _pa(e2e)
    assert reported["pa_mpjpe_mm"] == pytest.approx(refined, rel=1e-6)
    assert reported["annotated_share"] < 0.25
    assert refined < 100.0, refined
    assert reported["ref_error_height"] < 0.075, reported["ref_error_height"]
    assert reported["pck_10"] > 0.9


def test_refinement_improves_on_the_keyframe_interpolation(e2e, tmp_path):
    """Refinement helps: PA-MPJPE under that of the smooth key-pose interpolation alone
    (`initial_joints_3d`, the result's own).  With Taylor's lift (the paper's) this scene
    measured 0.92 of it; `make bench` 0.86-0.90 on the bench clips (BENCHMARKS.md, "What
    limits the refinement").  With the MAP lift (the batch's default since issue 12) the key
    poses are better, so the refinement has less to add: it must still not make the
    interpolation worse, and the end result must beat Taylor's."""
    import shutil
    from keypose.engine import metrics, results
    scene, out, res = e2e
    refined, interpolated, _ = _pa(e2e)
    assert refined < interpolated, (refined, interpolated)
    taylor = tmp_path / "taylor"      # the same analysis and clicks, Taylor's key poses
    shutil.copytree(out, taylor, ignore=shutil.ignore_patterns("verify", "scene.blend*", "motion.bvh"))
    r = _batch("--video", scene / "main", "--out", taylor, "--simulate-annotator", scene / "truth.npz",
               "--phase", "reconstruct", "--lift", "taylor", "--no-render")
    assert r.returncode == 0, r.stderr[-3000:]
    truth = np.load(scene / "truth.npz")
    result = results.load(taylor / "result.npz")
    t_refined = np.nanmean(metrics.pa_mpjpe(result["joints_3d"], truth["joints_cam"]))
    t_interpolated = np.nanmean(metrics.pa_mpjpe(result["initial_joints_3d"], truth["joints_cam"]))
    assert t_refined < 0.97 * t_interpolated, (t_refined, t_interpolated)
    assert refined < t_refined, (refined, t_refined)
    # The MAP run's report draws Taylor's lift beside its own: the very run just made.
    shown = json.loads((out / "run.json").read_text())["headline"]
    assert shown["pa_mpjpe_taylor_lift_mm"] == pytest.approx(t_refined, rel=1e-3)
    assert shown["pa_mpjpe_map_lift_mm"] == pytest.approx(refined, rel=1e-3)
    assert "Taylor lift (old)" in (out / "report.html").read_text()
    assert "pa_mpjpe_taylor_lift_mm" not in json.loads((taylor / "run.json").read_text())["headline"]
    assert (out / "cache" / "lift_compare.npz").exists()         # an unchanged re-run reuses it


@pytest.mark.xfail(strict=True, reason="issue 7's target, measured out of reach of this method: the 2D "
                                       "joints of every frame are transferred from clicked keyframes and "
                                       "carry their click errors, and even a perfect transfer carrying them "
                                       "refines to only 0.88-0.95 of the interpolation (bench/reconstruct.py "
                                       "--run, perfect-transfer; 0.66-0.74 with independent 2D noise). "
                                       "Strict: remove this mark once it is met")
def test_refinement_beats_the_keyframe_interpolation(e2e):
    """Refinement is shown to help: PA-MPJPE well under that of the smooth key-pose
    interpolation alone (`initial_joints_3d`, the result's own)."""
    refined, interpolated, _ = _pa(e2e)
    assert refined < 0.85 * interpolated, (refined, interpolated)


def test_missing_keyframes_stop_before_reconstructing_and_are_named(e2e, tmp_path):
    """Exit 5: the annotations lack one keyframe of the run; the run says which and writes nothing new."""
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "annotations.json").read_text())
    dropped = doc["keyframes"].pop(len(doc["keyframes"]) // 2)["frame"]
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    before = (out / "result.npz").stat().st_mtime_ns
    r = _batch("--video", scene / "main", "--out", out, "--annotations", ann)  # same run: folder reused
    assert r.returncode == runner.EXIT_KEYFRAMES_MISSING == 5, r.stderr[-2000:]
    assert "Nothing was reconstructed" in r.stderr
    assert (out / "result.npz").stat().st_mtime_ns == before
    # The annotated frames stay keyframes; what the dropped one covered is asked for again
    # (that frame, or whichever the selection now needs there), never an annotated frame.
    asked = {int(f) for f in r.stderr.split("this run chose: frames ")[1].split(".")[0].split(", ")}
    annotated = {k["frame"] for k in doc["keyframes"]}
    assert asked and not asked & annotated
    assert min(abs(f - dropped) for f in asked) <= 10, (asked, dropped)
    todo = annotations_io.load(out / "annotations.todo.json")
    assert asked | annotated == set(int(f) for f in todo.frames)
    assert json.loads(ann.read_text()) == doc  # the person's file is not touched


def test_phase_one_lists_the_keyframes_to_annotate(e2e, tmp_path):
    """Exit 3: set-up marks only; the template gets one empty entry per keyframe of the run."""
    from keypose.engine import results
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "annotations.json").read_text())
    doc["keyframes"] = []
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    r = _batch("--video", scene / "main", "--out", out, "--annotations", ann)
    assert r.returncode == runner.EXIT_ANNOTATE == 3, r.stderr[-2000:]
    assert "Phase one done" in r.stderr and str(ann) in r.stderr
    result = results.load(out / "result.npz")
    chosen = set(int(f) for f in np.r_[result["keyframes_upper"], result["keyframes_lower"]])
    template = json.loads(ann.read_text())
    assert set(k["frame"] for k in template["keyframes"]) == chosen
    assert all(all(v is None for v in k["joints"].values()) for k in template["keyframes"])
    assert template["setup"] == doc["setup"]
    assert list(ann.parent.glob("ann.json.*.bak"))  # the file it replaced was backed up


def test_shared_keyframes_ask_for_no_more_frames(e2e, tmp_path):
    """--shared-keyframes: one selection for both parts, never more frames than per part."""
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "annotations.json").read_text())
    per_part = {k["frame"] for k in doc["keyframes"]}
    doc["keyframes"] = []
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    r = _batch("--video", scene / "main", "--out", tmp_path / "run", "--annotations", ann, "--shared-keyframes")
    assert r.returncode == runner.EXIT_ANNOTATE == 3, r.stderr[-2000:]
    template = json.loads(ann.read_text())["keyframes"]
    assert 0 < len(template) <= len(per_part)
    assert all(sorted(k["parts"]) == ["lower", "upper"] for k in template)


def test_a_new_selection_keeps_the_annotated_keyframes(e2e, tmp_path):
    """Another alpha asks only for the frames the annotated ones leave; ``--keyframes annotated``
    reconstructs from exactly the annotated frames."""
    from keypose.engine import results
    scene, out, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "annotations.json").read_text())
    annotated = sorted(k["frame"] for k in doc["keyframes"])
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps(doc))
    r = _batch("--video", scene / "main", "--out", tmp_path / "a", "--annotations", ann, "--alpha", "0.995",
               "--no-render")
    assert r.returncode == runner.EXIT_KEYFRAMES_MISSING, r.stderr[-2000:]
    todo = annotations_io.load(tmp_path / "a" / "annotations.todo.json")
    new = set(int(f) for f in todo.frames) - set(annotated)
    assert new and set(annotated) <= set(int(f) for f in todo.frames)
    # Only the new frames are asked for: the message names none of the annotated ones.
    asked = r.stderr.split("this run chose: frames ")[1].split(".")[0]
    assert {int(f) for f in asked.replace(" ...", "").split(", ")} <= new
    # Exactly the annotated frames, a subset of them here.
    doc["keyframes"] = doc["keyframes"][::2]
    ann.write_text(json.dumps(doc))
    r = _batch("--video", scene / "main", "--out", tmp_path / "b", "--annotations", ann, "--keyframes", "annotated",
               "--no-render")
    assert r.returncode == 0, r.stderr[-2000:]
    result = results.load(tmp_path / "b" / "result.npz")
    for part in ("upper", "lower"):
        assert sorted(int(f) for f in result[f"keyframes_{part}"]) == sorted(k["frame"] for k in doc["keyframes"])


def test_a_frame_range_keeps_video_numbering_and_a_blend_camera_works(e2e, tmp_path):
    """--frames 20:70 on the same scene, the reference camera taken from the first run's scene.blend."""
    from keypose.engine import results
    scene, first, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    out = tmp_path / "range"
    r = _batch("--video", scene / "main", "--out", out, "--frames", "20:70", "--simulate-annotator",
               scene / "truth.npz", "--reference-camera", first / "scene.blend", "--reference-video",
               scene / "reference", "--verify-every", "10")
    assert r.returncode == 0, r.stderr[-3000:]
    result = results.load(out / "result.npz")
    assert result["joints_3d"].shape[0] == 50 and int(result["first_frame"]) == 20
    ann = annotations_io.load(out / "annotations.json")
    # The file speaks the video's frame numbers, the result its own rows.
    assert set(int(f) for f in ann.frames) == set(int(f) + 20 for f in result["annotated_frames"])
    assert json.loads((out / "metrics.json").read_text())["frames"] == 50
    assert len(list((out / "verify").glob("frame_*.png"))) == 5
    assert (out / "verify" / "contact_sheet.png").exists()


def test_a_frame_range_of_a_video_file_shows_its_input_frames(e2e, tmp_path):
    """--frames on a video file: the clip starts at the range, so the verification tiles show
    the input frames (the same three panels as a whole-folder run) of the right video frames."""
    scene, first, res = e2e
    assert res.returncode == 0, res.stderr[-3000:]
    pngs = sorted((scene / "main").glob("*.png"))[:70]
    h, w = cv2.imread(str(pngs[0])).shape[:2]
    video = tmp_path / "main.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (w, h))
    for p in pngs:
        writer.write(cv2.imread(str(p)))
    writer.release()
    out = tmp_path / "range"
    r = _batch("--video", video, "--out", out, "--frames", "20:70", "--simulate-annotator", scene / "truth.npz",
               "--reference-camera", scene / "truth.npz", "--reference-video", scene / "reference",
               "--verify-every", "10", "--fps", "50")
    assert r.returncode == 0, r.stderr[-3000:]
    from keypose.engine import results
    assert float(results.load(out / "result.npz")["fps"]) == 50.0   # --fps overrides the file's 25
    clip = sorted((out / "cache" / "clip_main").glob("*.jpg"))
    assert len(clip) == 50
    for row in (0, 49):   # the clip's frames are the range's, lossy codec aside
        got = cv2.imread(str(clip[row])).astype(float)
        assert np.abs(got - cv2.imread(str(pngs[20 + row]))).mean() < 4.0
        assert np.abs(got - cv2.imread(str(pngs[row]))).mean() > np.abs(got - cv2.imread(str(pngs[20 + row]))).mean()
    tile = cv2.imread(str(sorted((out / "verify").glob("frame_*.png"))[0]))
    whole = cv2.imread(str(sorted((first / "verify").glob("frame_*.png"))[0]))
    assert tile.shape == whole.shape


def test_ctrl_c_exits_130(small_scene, tmp_path):
    import signal
    import time
    proc = subprocess.Popen([sys.executable, "-m", "addon.batch", "--video", str(small_scene / "main"),
                             "--out", str(tmp_path / "out"), "--simulate-annotator", str(small_scene / "truth.npz"),
                             "--no-render"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.read(1)  # the first progress output: the run is inside a stage
    assert first, "the batch printed no progress"
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == runner.EXIT_CANCELLED == 130, err[-2000:]
    assert "cancelled" in err


# ------------------------------------------------------------------------------ make bench
def test_bench_runner_keeps_text_outside_its_block(tmp_path):
    from bench import run as bench_run
    md = tmp_path / "BENCHMARKS.md"
    md.write_text("# Benchmarks\n\nRender speed: by hand.\n")
    bench_run.write_benchmarks("table one", md)
    bench_run.write_benchmarks("table two", md)
    text = md.read_text()
    assert text.count(bench_run.BEGIN) == 1 and "table two" in text and "table one" not in text
    assert text.startswith("# Benchmarks\n\nRender speed: by hand.\n")


def test_bench_runner_calls_each_stage_interface(monkeypatch):
    import types
    from bench import run as bench_run
    calls = []
    per_scene = types.ModuleType("bench.fake_scene")
    per_scene.run = lambda scene=None: calls.append(scene) or {"frames per s": 2.0}
    plain = types.ModuleType("bench.fake_main")
    plain.main = lambda argv=None: print(f"argv={argv}") or 0
    monkeypatch.setitem(sys.modules, "bench.fake_scene", per_scene)
    monkeypatch.setitem(sys.modules, "bench.fake_main", plain)
    figs = bench_run.run_stage("fake_scene", {"a": Path("/s/a"), "b": Path("/s/b")})
    assert figs == {"a": {"frames per s": 2.0}, "b": {"frames per s": 2.0}} and calls == [Path("/s/a"), Path("/s/b")]
    out = bench_run.run_stage("fake_main", {})
    assert out == {"all": {"output": "argv=[]"}}  # never the runner's own command line
    table = bench_run.stage_table("fake_scene", figs)
    assert "| frames per s | 2 |" in table and "*a*" in table
