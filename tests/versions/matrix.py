"""The Blender version matrix: ``python -m tests.versions.matrix`` (``make test-blender-versions``).

For every ``# test-blender: bpy==V numpy==N`` line of requirements.txt:

1. a venv ``~/.cache/keypose/blender-V-<hash>`` with the bpy V wheel (downloaded once into
   ``~/.cache/keypose/bpy-wheels``), numpy N (what that Blender bundles, or the oldest one we
   accept) and the scipy / OpenCV that the extension zip of V's range carries (built under
   ``nice``, reused by later runs);
2. the extension zip of V's range built by that venv's own bundled builder (bl_pkg), then
   installed from disk into a fresh user folder and enabled (``install_extension.py``);
3. the add-on workflow test and the export round-trip test run on that venv's bpy, with the
   repository as the add-on.

Prints (and writes to ``out/versions/matrix.md`` and ``.json``) one row per version:
install / workflow / export round-trip.  Exit code 0 only if every cell passed.
Standard library only: it drives other Pythons.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from addon import build_extension  # noqa: E402  (bpy-free)

CACHE = Path.home() / ".cache" / "keypose"
WHEELS = CACHE / "bpy-wheels"
OUT = ROOT / "out" / "versions"
WORKFLOW_TESTS = ("tests/addon/test_workflow.py", "tests/addon/test_scene_untouched.py", "tests/addon/test_verify.py",
                  "tests/addon/test_chunked_keying.py", "tests/addon/test_world_scene.py",
                  "tests/addon/test_check_views_blender.py", "tests/addon/test_depth_proposals.py")
ROUNDTRIP_TESTS = ("tests/addon/test_roundtrip.py",)
NICE = ["nice", "-n", "10"]
QUIET_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def tested_versions(requirements: Path = ROOT / "requirements.txt") -> list:
    """``[{"bpy": V, "numpy": N}]`` from the ``# test-blender:`` lines."""
    rows = []
    for line in requirements.read_text().splitlines():
        m = re.match(r"^#\s*test-blender:\s*(.*)$", line)
        if m:
            pins = dict(re.findall(r"([A-Za-z0-9_.\-]+)==([^\s]+)", m.group(1)))
            rows.append({"bpy": pins["bpy"], "numpy": pins["numpy"]})
    return rows


def venv_pins(version: dict) -> dict:
    """Everything installed in the venv of one tested version."""
    rng = build_extension.range_for(version["bpy"])
    main = build_extension.pinned_versions(packages=("opencv-python-headless", "pytest"))
    return {"bpy": version["bpy"], "numpy": version["numpy"], **rng.packages,
            "opencv-python-headless": main["opencv-python-headless"], "pytest": main["pytest"]}


def _run(cmd, log, **kw):
    with open(log, "a") as fh:
        fh.write(f"\n$ {' '.join(map(str, cmd))}\n")
        fh.flush()
        return subprocess.run([str(c) for c in cmd], stdout=fh, stderr=subprocess.STDOUT, **kw).returncode


def ensure_venv(version: dict, log: Path) -> Path:
    """The venv's python for one tested version, built on first use."""
    pins = venv_pins(version)
    have = installed(Path(sys.executable))
    if all(have.get(k) == v for k, v in pins.items() if k != "pytest"):
        return Path(sys.executable)          # the project's own venv is this version (bpy 5.0.1)
    key = hashlib.sha1(json.dumps(pins, sort_keys=True).encode()).hexdigest()[:10]
    venv = CACHE / f"blender-{version['bpy']}-{key}"
    py = venv / "bin" / "python"
    if (venv / ".installed").exists():
        return py
    WHEELS.mkdir(parents=True, exist_ok=True)
    if not list(WHEELS.glob(f"bpy-{version['bpy']}-cp311-*.whl")):
        if _run(NICE + [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary", ":all:",
                        f"bpy=={version['bpy']}", "-d", WHEELS], log):
            raise RuntimeError(f"pip download bpy=={version['bpy']} failed (see {log})")
    shutil.rmtree(venv, ignore_errors=True)
    if _run(["python3.11", "-m", "venv", venv], log):
        raise RuntimeError(f"python3.11 -m venv {venv} failed (see {log})")
    reqs = [f"{k}=={v}" for k, v in pins.items()]
    if _run(NICE + [py, "-m", "pip", "install", "-q", "--find-links", WHEELS, *reqs], log):
        raise RuntimeError(f"pip install {reqs} failed (see {log})")
    (venv / ".installed").write_text(json.dumps(pins, indent=1))
    return py


def installed(py: Path) -> dict:
    code = ("import importlib.metadata as m, json; print(json.dumps({p: m.version(p) for p in "
            "('bpy', 'numpy', 'scipy', 'opencv-python-headless', 'pytest')}))")
    proc = subprocess.run([str(py), "-c", code], capture_output=True, text=True)
    return json.loads(proc.stdout) if proc.returncode == 0 else {}


def _pytest_cell(py: Path, tests, log: Path, env: dict) -> str:
    """"passed N" or "FAILED a/b" from one pytest run."""
    with open(log, "a") as fh:
        fh.write(f"\n$ pytest {' '.join(tests)}\n")
    proc = subprocess.run(NICE + [str(py), "-m", "pytest", "-q", "-p", "no:randomly", *tests], cwd=ROOT,
                          capture_output=True, text=True, env=env)
    with open(log, "a") as fh:
        fh.write(proc.stdout + proc.stderr)
    summary = (proc.stdout.strip().splitlines() or ["no output"])[-1]
    counts = dict((k, int(n)) for n, k in re.findall(r"(\d+) (passed|failed|error|errors|skipped)", summary))
    bad = counts.get("failed", 0) + counts.get("error", 0) + counts.get("errors", 0)
    if proc.returncode == 0 and counts.get("passed", 0) and not bad:
        return f"pass ({counts['passed']})"
    return f"FAIL ({bad} of {bad + counts.get('passed', 0)}: {summary.strip('= ')})"


def run_version(version: dict) -> dict:
    """Build, install and test one version; the row of the table."""
    OUT.mkdir(parents=True, exist_ok=True)
    log = OUT / f"{version['bpy']}.log"
    log.write_text("")
    row = {"bpy": version["bpy"], "log": str(log.relative_to(ROOT))}
    t0 = time.time()
    try:
        py = ensure_venv(version, log)
    except RuntimeError as exc:
        return {**row, "install": f"FAIL (venv: {exc})", "workflow": "-", "roundtrip": "-"}
    row["packages"] = installed(py)
    env = dict(os.environ, **QUIET_ENV)
    rng = build_extension.range_for(version["bpy"])
    work = OUT / version["bpy"]
    shutil.rmtree(work, ignore_errors=True)
    home, repo = work / "home", work / "repo"
    home.mkdir(parents=True)
    repo.mkdir()
    code = _run(NICE + [py, "-m", "addon.build_extension", "--platforms", "linux-x64", "--dist", work / "dist",
                        "--staging", work / "stage", "--ranges", rng.label], log, cwd=ROOT, env=env)
    zips = sorted((work / "dist").glob("*.zip"))
    if code or len(zips) != 1:
        row["install"] = "FAIL (build)"
    else:
        row["zip"] = zips[0].name
        # a separate user folder: the real Blender configuration is never touched
        ienv = dict(env, HOME=str(home), BLENDER_USER_RESOURCES=str(home / "resources"))
        code = _run(NICE + [py, ROOT / "tests" / "addon" / "install_extension.py", "--", zips[0], repo], log,
                    env=ienv)
        row["install"] = "pass" if code == 0 else f"FAIL (exit {code})"
    row["workflow"] = _pytest_cell(py, WORKFLOW_TESTS, log, env)
    row["roundtrip"] = _pytest_cell(py, ROUNDTRIP_TESTS, log, env)
    row["minutes"] = round((time.time() - t0) / 60, 1)
    return row


def table(rows) -> str:
    lines = ["| Blender (bpy wheel) | numpy / scipy | zip | install + enable | workflow test | export round-trip | min |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r.get("packages", {})
        lines.append(f"| {r['bpy']} | {p.get('numpy', '?')} / {p.get('scipy', '?')} | {r.get('zip', '-')} | "
                     f"{r['install']} | {r['workflow']} | {r['roundtrip']} | {r.get('minutes', '-')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.versions.matrix", description=__doc__.split("\n")[0])
    parser.add_argument("--versions", help="comma-separated bpy versions (default: every test-blender line)")
    parser.add_argument("--venvs-only", action="store_true", help="only build the venvs")
    args = parser.parse_args(argv)
    versions = tested_versions()
    if args.versions:
        wanted = {v.strip() for v in args.versions.split(",")}
        versions = [v for v in versions if v["bpy"] in wanted]
    if args.venvs_only:
        OUT.mkdir(parents=True, exist_ok=True)
        for v in versions:
            print(v["bpy"], ensure_venv(v, OUT / f"{v['bpy']}.venv.log"), flush=True)
        return 0
    rows = []
    for v in versions:
        print(f"Blender {v['bpy']} ...", flush=True)
        rows.append(run_version(v))
        print(table(rows[-1:]).splitlines()[-1], flush=True)
    text = table(rows)
    stamp = f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.node()}, {platform.platform()}"
    (OUT / "matrix.md").write_text(f"{stamp}\n\n{text}\n")
    (OUT / "matrix.json").write_text(json.dumps({"when": stamp, "rows": rows}, indent=1))
    print(text)
    ok = all(r["install"] == "pass" and r["workflow"].startswith("pass") and r["roundtrip"].startswith("pass")
             for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
