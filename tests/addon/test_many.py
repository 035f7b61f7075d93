"""Many videos from a manifest: parsing, and a Dask LocalCluster run against sequential runs."""
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from keypose.runner import manifest, many

ROOT = Path(__file__).resolve().parents[2]


def test_manifest_lines_paths_comments_and_bad_lines(tmp_path):
    (tmp_path / "m.txt").write_text(
        "# two clips\n"
        "--video clips/a.mp4 --out runs/a --fps 25   # trailing comment\n"
        "\n"
        '--video "clips/b c.mp4" --out /abs/b --frames 0:10\n'
        "--video clips/c.mp4\n"
        "--video clips/d.mp4 --out runs/d --phase render\n"
        '--video "unclosed --out x\n')
    entries = manifest.load(tmp_path / "m.txt")
    assert [e.line for e in entries] == [2, 4, 5, 6, 7]
    a, b, c, d, e = entries
    assert a.error is None and a.argv == ["--video", str(tmp_path / "clips/a.mp4"), "--out", str(tmp_path / "runs/a"),
                                          "--fps", "25"]
    assert b.argv[1] == str(tmp_path / "clips/b c.mp4") and b.argv[3] == "/abs/b" and b.name == "b"
    assert c.error == "line 5: needs --out"
    assert "--phase" in d.error and "line 6" in d.error
    assert e.error.startswith("line 7: cannot split")
    with pytest.raises(Exception, match="cannot read the manifest"):
        manifest.load(tmp_path / "nope.txt")


def _same_result(a: Path, b: Path):
    """Equal bit for bit: a run inside a Dask worker gives the sequential run's result.npz."""
    x, y = np.load(a), np.load(b)
    assert sorted(x.files) == sorted(y.files)
    for k in x.files:
        assert x[k].dtype == y[k].dtype and x[k].tobytes() == y[k].tobytes(), k   # bit for bit


@pytest.mark.slow
def test_dask_runs_two_scenes_like_sequential_runs_and_a_missing_video_fails_alone(small_scene, tmp_path):
    if importlib.util.find_spec("dask") is None or importlib.util.find_spec("distributed") is None:
        pytest.skip("dask.distributed is not installed (make dask)")
    pytest.importorskip("bpy")
    lines = [f'--video "{small_scene / "main"}" --out runs/{name} --frames {frames} --no-render '
             f'--simulate-annotator "{small_scene / "truth.npz"}"'
             for name, frames in (("first", "0:60"), ("second", "60:120"))]
    lines.append(f"--video {tmp_path / 'no-such-video.mp4'} --out runs/missing")
    (tmp_path / "videos.txt").write_text("\n".join(lines) + "\n")
    r = subprocess.run([sys.executable, "-m", "runner.many", str(tmp_path / "videos.txt"), "--workers", "2",
                        "--summary", str(tmp_path / "dask.json")], cwd=ROOT, capture_output=True, text=True,
                       timeout=1800)
    assert r.returncode == 2, r.stdout + r.stderr[-3000:]            # the missing video's code
    outcomes = {o["name"]: o for o in json.loads((tmp_path / "dask.json").read_text())["outcomes"]}
    assert outcomes["first"]["code"] == 0 and outcomes["second"]["code"] == 0, outcomes
    assert outcomes["missing"]["code"] == 2 and "no-such-video.mp4" in outcomes["missing"]["message"]
    print(r.stdout)                                                    # the wall time of the Dask run
    runs = tmp_path / "runs"
    shutil.move(runs, tmp_path / "dask-runs")
    # The same lines one after another, in the same folders (the same command lines).
    sequential = many.run_sequential(manifest.load(tmp_path / "videos.txt"))
    assert [o["code"] for o in sequential] == [0, 0, 2]
    for name in ("first", "second"):
        _same_result(tmp_path / "dask-runs" / name / "result.npz", runs / name / "result.npz")
