"""A long scene made by looping a built one: ``long_18000`` = ``long_1800`` ten times.

``python -m bench.loop_scene [--source out/bench/scenes/long_1800] [--times 10] [--out DIR]``

The frames of ``main/`` and ``reference/`` are relative symbolic links to the source scene's
PNGs (frame ``i`` -> source frame ``i mod n``), so the loop costs no rendering and almost no
disk.  ``truth.npz`` repeats every per-frame array of the source's truth (the camera too) and
numbers ``frames`` 0..N-1; scalars are kept.  ``scene.json`` records the source and the loop.
The motion jumps back to its start every ``n`` frames (a cut, as in edited footage); nothing
else differs from the source, so the run's accuracy should stay that of the source scene
while its cost grows with N.

The scene is built in a temporary folder and renamed, ``COMPLETE`` written last, so a killed
build leaves no half scene under the final name.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SOURCE = ROOT / "out" / "bench" / "scenes" / "long_1800"


def loop_truth(truth: dict, times: int) -> dict:
    """Every per-frame array of a truth repeated ``times`` times along frames; ``frames`` renumbered.

    Examples
    --------
    >>> t = loop_truth({"joints_2d": np.zeros((3, 15, 2)), "fps": np.float64(30), "frames": np.arange(3)}, 2)
    >>> t["joints_2d"].shape, t["frames"].tolist(), float(t["fps"])
    ((6, 15, 2), [0, 1, 2, 3, 4, 5], 30.0)
    """
    n = int(np.asarray(truth["joints_2d"]).shape[0])
    out = {}
    for k, v in truth.items():
        v = np.asarray(v)
        if k == "frames":
            out[k] = np.arange(n * times, dtype=v.dtype)
        elif v.ndim >= 1 and v.shape[0] == n and k != "joint_names":
            out[k] = np.concatenate([v] * times, axis=0)
        else:
            out[k] = v
    return out


def build(source: Path, times: int, out: Path) -> Path:
    source, out = Path(source).resolve(), Path(out)
    if not (source / "truth.npz").exists():
        raise SystemExit(f"{source}: no truth.npz (scene not complete)")
    with np.load(source / "truth.npz") as z:
        truth = {k: z[k] for k in z.files}
    n = int(truth["joints_2d"].shape[0])
    tmp = out.with_name(out.name + ".building")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for view in ("main", "reference"):
        src = sorted((source / view).glob("*.png"))
        if len(src) != n:
            raise SystemExit(f"{source / view}: {len(src)} frames, the truth has {n}")
        (tmp / view).mkdir()
        rel = os.path.relpath(source / view, out / view)
        for i in range(n * times):
            os.symlink(f"{rel}/{src[i % n].name}", tmp / view / f"{i:05d}.png")
    np.savez(tmp / "truth.npz", **loop_truth(truth, times))
    scene = {"format": "keypose-scene", "version": 1, "looped": {"source": str(source), "times": times,
                                                                  "frames_per_loop": n},
             "frames": {"first": 0, "stop": n * times, "count": n * times}}
    try:
        scene["source_scene"] = json.loads((source / "scene.json").read_text())
    except (OSError, ValueError):
        pass
    (tmp / "scene.json").write_text(json.dumps(scene, indent=1))
    (tmp / "COMPLETE").write_text("")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def cli(argv=None) -> None:
    """The command line (not main: `make bench` is no place for building scenes)."""
    p = argparse.ArgumentParser(prog="bench.loop_scene", description=__doc__.split("\n")[0])
    p.add_argument("--source", default=str(DEFAULT_SOURCE))
    p.add_argument("--times", type=int, default=10)
    p.add_argument("--out", default=None, help="default: beside the source, long_<frames>")
    a = p.parse_args(argv)
    source = Path(a.source)
    with np.load(source / "truth.npz") as z:
        n = int(z["joints_2d"].shape[0])
    out = Path(a.out) if a.out else source.resolve().parent / f"long_{n * a.times}"
    print(build(source, a.times, out))


if __name__ == "__main__":
    cli()
