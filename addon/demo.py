"""``make demo``: the default synthetic scene, reconstructed end to end, no person needed.

``python -m addon.demo --out out/demo`` (cwd = the repository root):

1. builds the default scene from the motion clip that ships in the repository
   (``scenes/motion/cmu_002_07.bvh``, CMU subject 02 trial 07) with ``scenes.build`` in a
   subprocess, into ``out/demo-scene`` (the Makefile's ``make scene`` folder); a scene built
   with the same clip, options and scene code is reused;
2. runs the batch (:mod:`addon.batch`) on its main view with the simulated annotator,
   the truth's reference camera and the reference render;
3. prints where the report and the verification images are, and the headline figures:
   frames, keyframes annotated and their share, PA-MPJPE, reference-view error, wall time.

It never reads ``../shared``: everything comes from the repository.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BVH = ROOT / "scenes" / "motion" / "cmu_002_07.bvh"
DEFAULT_SCENE = ROOT / "out" / "demo-scene"
# 300 frames of swordplay at 30 fps (10 s) at 640x360: long enough for repeated actions
# and a handful of keyframes, short enough to render and reconstruct on 2 cores in minutes.
DEFAULT_FRAMES = "0:300"
DEFAULT_SIZE = "640x360"
REQUEST_FILE = "demo-request.json"


def _sha1_files(paths) -> str:
    h = hashlib.sha1()
    for p in sorted(paths):
        h.update(str(Path(p).relative_to(ROOT) if Path(p).is_relative_to(ROOT) else p).encode())
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def scene_request(bvh: Path, build_args: list) -> dict:
    """What a scene is built from: the clip's bytes, the options, the scene code."""
    code = sorted((ROOT / "scenes").glob("*.py"))
    return {"bvh": str(bvh), "bvh_sha1": _sha1_files([bvh]), "args": list(build_args),
            "scenes_code_sha1": _sha1_files(code)}


def ensure_scene(bvh: Path, out: Path, build_args: list, log=print, nice: bool = False) -> tuple:
    """Build the scene into ``out`` unless an identical build is there.

    Parameters
    ----------
    bvh : the motion clip
    out : scene folder
    build_args : extra ``scenes.build`` options, e.g. ``["--frames", "1:300", "--size", "640x360"]``
    nice : run the build at low priority (benchmarks on a shared machine)

    Returns
    -------
    (out, seconds spent building, built: bool)

    Raises
    ------
    RuntimeError
        When the build fails (its exit code and the tail of its output).
    """
    out = Path(out)
    request = scene_request(bvh, build_args)
    stamp = out / REQUEST_FILE
    if (out / "COMPLETE").exists() and (out / "truth.npz").exists() and stamp.exists():
        try:
            if json.loads(stamp.read_text()) == request:
                return out, 0.0, False
        except ValueError:
            pass
    # scenes.build clears a folder's old frames itself before rendering.
    cmd = [sys.executable, "-m", "scenes.build", "--bvh", str(bvh), "--out", str(out), *build_args]
    if nice:
        cmd = ["nice", "-n", "10"] + cmd
    log(f"building the scene: {' '.join(cmd[cmd.index(sys.executable):])}")
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=None, text=True)
    if proc.returncode != 0 or not (out / "truth.npz").exists():
        raise RuntimeError(f"scenes.build failed with exit code {proc.returncode}:\n{proc.stdout[-3000:]}")
    from ..engine.fileio import atomic_write_json
    atomic_write_json(stamp, request)
    return out, time.monotonic() - t0, True


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="addon.demo", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="out/demo", help="batch output folder (default out/demo)")
    p.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene folder (default out/demo-scene)")
    p.add_argument("--frames", default=DEFAULT_FRAMES, help=f"output frames A:B of the scene (scenes.build --frames) (default {DEFAULT_FRAMES})")
    p.add_argument("--size", default=DEFAULT_SIZE, help=f"render size (default {DEFAULT_SIZE})")
    args = p.parse_args(argv)
    from .. import runner
    from . import batch

    t0 = time.monotonic()
    try:
        scene, build_s, built = ensure_scene(DEFAULT_BVH, Path(args.scene),
                                             ["--frames", args.frames, "--size", args.size])
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return runner.EXIT_INTERNAL
    print(f"scene: {scene} ({'built in %.0f s' % build_s if built else 'cached'})")
    out = Path(args.out)
    argv = ["--video", str(scene / "main"), "--out", str(out),
            "--simulate-annotator", str(scene / "truth.npz"),
            "--reference-camera", str(scene / "truth.npz"),
            "--reference-video", str(scene / "reference"),
            "--fps", f"{float(np.load(scene / 'truth.npz')['fps']):g}"]   # a folder has no frame rate
    code = batch.main(argv)
    wall = time.monotonic() - t0
    if code != runner.EXIT_OK:
        print(f"demo: the batch stopped with exit code {code}", file=sys.stderr)
        return code
    print(f"\nopen the report: {(out / 'report.html').resolve()}")
    if (out / "verify").is_dir():
        print(f"verification images: {(out / 'verify').resolve()}/")
    print(f"demo wall time: {wall:.0f} s (scene {'built' if built else 'cached'})")
    return 0


if __name__ == "__main__":
    from . import package   # run with -m from the repository root: `addon` is the package here
    sys.exit(package.load("addon.demo").main())
