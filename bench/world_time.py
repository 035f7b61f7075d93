"""Time of the world stage (camera motion uncached + world placement), wall and CPU::

    OMP_NUM_THREADS=1 nice .venv/bin/python -m bench.world_time out/bench/scenes/long_1800

The reconstruction is bench/ground's (truth 2D + noise, simulated annotator, lsq); the person's
box is the truth 2D joints' box.  CPU time is printed beside wall time: the machine is shared.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT_DIR))

import bench  # noqa: E402,F401
from bench.ground import _reconstruction  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402
from keypose.engine.world import world_stage  # noqa: E402


def main(argv=None) -> int:
    for scene in map(Path, (argv or sys.argv[1:]) or [ROOT_DIR / "out/bench/scenes/long_1800"]):
        truth = dict(np.load(scene / "truth.npz"))
        x2 = truth["joints_2d"]
        n = len(x2)
        boxes = np.c_[np.nanmin(x2, axis=1), np.nanmax(x2, axis=1)]
        res = _reconstruction(truth)
        t0, c0 = time.perf_counter(), time.process_time()
        _, notes = world_stage(open_frames(scene / "main"), boxes, res, float(truth["fps"]),
                               height_m=float(truth.get("person_height", 1.75)))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"{scene.name}: {n} frames, world stage wall {wall:.1f} s ({1000 * wall / n:.1f} ms/frame), "
              f"CPU {cpu:.1f} s ({1000 * cpu / n:.1f} ms/frame)")
        for note in notes:
            print(f"  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
