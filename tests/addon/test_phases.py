"""The batch's phases run apart in one output folder, skip when unchanged, and restart after a kill.

Phases run apart give the whole run's ``result.npz``, bit for bit.
"""
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parents[2]
FRAMES = "0:80"


def _batch(*argv, timeout=1200):
    return subprocess.run([sys.executable, "-m", "addon.batch", *[str(a) for a in argv]], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _args(scene, out, *more):
    return ["--video", scene / "main", "--out", out, "--simulate-annotator", scene / "truth.npz",
            "--frames", FRAMES, *more]


def _same_result(a: Path, b: Path):
    x, y = np.load(a), np.load(b)
    assert sorted(x.files) == sorted(y.files)
    for k in x.files:
        assert x[k].dtype == y[k].dtype and x[k].tobytes() == y[k].tobytes(), k   # bit for bit


def _share_analysis(src: Path, out: Path):
    """The analysis cache (and the run file naming the same run) of ``src`` in ``out``."""
    shutil.copytree(src / "cache", out / "cache")
    shutil.copy2(src / "run.json", out / "run.json")


@pytest.fixture(scope="module")
def analysed(small_scene, tmp_path_factory):
    """A folder after ``--phase analyse``."""
    out = tmp_path_factory.mktemp("phases") / "apart"
    res = _batch(*_args(small_scene, out, "--phase", "analyse"))
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


@pytest.fixture(scope="module")
def whole(small_scene, analysed, tmp_path_factory):
    """The reference: every phase in one run (no renders) on the same analysis."""
    out = tmp_path_factory.mktemp("phases") / "all"
    out.mkdir()
    _share_analysis(analysed[0], out)
    res = _batch(*_args(small_scene, out, "--no-render"))
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_phases_apart_give_the_whole_run_and_skip_when_unchanged(small_scene, analysed, whole):
    out, res = analysed
    assert (out / "keyframes.png").exists() and (out / "cache").is_dir() and "keyframes" in res.stdout
    assert not (out / "result.npz").exists() and not (out / "report.html").exists()
    res = _batch(*_args(small_scene, out, "--phase", "reconstruct"))
    assert res.returncode == 0, res.stderr[-3000:]
    assert (out / "report.html").exists() and not (out / "scene.blend").exists()
    _same_result(out / "result.npz", whole / "result.npz")
    stamp = (out / "result.npz").stat().st_mtime_ns
    res = _batch(*_args(small_scene, out, "--phase", "reconstruct"))
    assert res.returncode == 0 and "up to date" in res.stderr, res.stderr[-3000:]
    assert (out / "result.npz").stat().st_mtime_ns == stamp          # not rewritten
    res = _batch(*_args(small_scene, out, "--phase", "render", "--reference-camera", small_scene / "truth.npz",
                        "--verify-every", "40"))
    assert res.returncode == 0, res.stderr[-3000:]
    assert (out / "scene.blend").exists() and (out / "motion.bvh").exists()
    assert (out / "verify" / "contact_sheet.png").exists()
    assert (out / "result.npz").stat().st_mtime_ns == stamp


def test_render_before_reconstruct_exits_2_naming_the_missing_result(small_scene, tmp_path):
    res = _batch(*_args(small_scene, tmp_path / "none", "--phase", "render"))
    assert res.returncode == 2 and "result.npz does not exist" in res.stderr and "--phase" in res.stderr


@pytest.mark.slow
def test_a_killed_reconstruct_restarts_to_the_same_result(small_scene, analysed, whole, tmp_path):
    out = tmp_path / "killed"
    out.mkdir()
    _share_analysis(analysed[0], out)
    proc = subprocess.Popen([sys.executable, "-m", "addon.batch", *map(str, _args(small_scene, out, "--no-render"))],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = ""
    while "transfer " not in seen and proc.poll() is None:   # killed inside phase two
        seen += proc.stderr.read(64)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert not (out / "result.npz").exists()
    res = _batch(*_args(small_scene, out, "--no-render"))
    assert res.returncode == 0, res.stderr[-3000:]
    _same_result(out / "result.npz", whole / "result.npz")
