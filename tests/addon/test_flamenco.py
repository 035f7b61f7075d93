"""The Flamenco job type compiles one batch task per manifest line and phase (run with node, fake ``author``)."""
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from keypose.runner import manifest

ROOT = Path(__file__).resolve().parents[2]
HARNESS = Path(__file__).with_name("flamenco_harness.js")
MANIFEST = ('# two videos\n'
            '--video clips/a.mp4 --out runs/a --fps 25\n'
            '--video "clips/b c.mp4" --out /abs/runs/b --frames 0:10   # a comment\n'
            '--video clips/no-out.mp4\n')


def _compile(settings: dict) -> dict:
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.skip("node is not installed")
    r = subprocess.run([node, str(HARNESS), str(ROOT / "flamenco" / "keypose-batch.js"), json.dumps(settings)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_one_task_per_line_and_phase_in_order(tmp_path):
    out = _compile({"manifest": MANIFEST, "base_dir": "/data/set", "repo": "/opt/keypose",
                    "phases": "analyse,reconstruct,render"})
    assert out["job_type"]["label"] == "Keypose Batch"
    tasks = out["tasks"]
    assert [t["name"] for t in tasks] == [f"line {n} {v}: {p}" for n, v in ((2, "a"), (3, "b"))
                                          for p in ("analyse", "reconstruct", "render")]
    assert [t["deps"] for t in tasks[:3]] == [[], ["line 2 a: analyse"], ["line 2 a: reconstruct"]]
    assert tasks[3]["deps"] == []                                     # lines are independent
    cmd = tasks[1]["commands"][0]
    assert cmd["type"] == "blender-render" and cmd["params"]["exe"] == "{blender}"
    args = cmd["params"]["args"]
    assert args[:4] == ["--factory-startup", "-P", "/opt/keypose/addon/batch.py", "--"]
    assert args[-2:] == ["--phase", "reconstruct"]
    # The same arguments as the Python manifest reader gives for the same lines.
    (tmp_path / "set").mkdir()
    (tmp_path / "set" / "m.txt").write_text(MANIFEST)
    py = [e for e in manifest.load(tmp_path / "set" / "m.txt") if e.error is None]
    js = [t["commands"][0]["params"]["args"][4:-2] for t in tasks[::3]]
    assert js == [[a.replace(str(tmp_path / "set"), "/data/set") for a in e.argv] for e in py]
    assert any("line 4: needs --out" in p for p in out["printed"])     # the bad line alone is skipped


def test_all_phase_and_a_bad_phase():
    out = _compile({"manifest": MANIFEST, "base_dir": "/d", "repo": "/r", "phases": "all"})
    assert [t["commands"][0]["params"]["args"][-1] for t in out["tasks"]] == ["all", "all"]
    node = shutil.which("node") or shutil.which("nodejs")
    r = subprocess.run([node, str(HARNESS), str(ROOT / "flamenco" / "keypose-batch.js"),
                        json.dumps({"manifest": MANIFEST, "base_dir": "/d", "repo": "/r", "phases": "paint"})],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "unknown phase paint" in r.stderr
