"""Benchmark: build and render the 300-frame 640x360 scene of cmu_002_07 and print figures.

    .venv/bin/python -m bench.scenes [--out out/scenes/bench_cmu_002_07_300] [--frames 0:300]
                                     [--size 640x360] [--engine workbench]

Prints wall time of the truth-only build (``--no-render``), wall time of the full build,
and the render rate in frames per second counting both views of a frame as one frame.
Run by hand (not a test); it uses the machine's cores, so run it with ``nice`` on a shared
machine and compare figures only between runs on the same machine.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from scenes import build as scene_build  # noqa: E402


class _Clock:
    """Progress callback that remembers when each stage started and finished."""

    def __init__(self):
        self.first, self.last, self.count = {}, {}, {}

    def __call__(self, done, total, label):
        now = time.perf_counter()
        self.first.setdefault(label, now)
        self.last[label], self.count[label] = now, done


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run(out=None, frames="0:300", size="640x360", engine="workbench") -> dict:
    """Build the scene twice (truth only, then rendered) and return the figures."""
    out = out or str(ROOT / "out" / "scenes" / "bench_cmu_002_07_300")
    common = ["--bvh", str(ROOT / "scenes" / "motion" / "cmu_002_07.bvh"), "--out", out,
              "--frames", frames, "--size", size, "--engine", engine]
    opts, out_dir, _ = scene_build.resolve_options(common + ["--no-render"])
    t0 = time.perf_counter()
    scene_build.build(opts, out_dir, render=False)
    truth_wall = time.perf_counter() - t0

    opts, out_dir, _ = scene_build.resolve_options(common)
    clock = _Clock()
    t0 = time.perf_counter()
    scene_build.build(opts, out_dir, render=True, progress=clock)
    wall = time.perf_counter() - t0
    label = "scene: rendering"
    n = clock.count[label]
    # rate between the first and the last frame's report: n - 1 frames in that span
    span = clock.last[label] - clock.first[label]
    return {"scene": f"cmu_002_07 frames {frames} ({n} frames) at {size}, {engine}, "
                     "broadcast camera, both views",
            "truth_only_wall_s": round(truth_wall, 1), "full_build_wall_s": round(wall, 1),
            "render_fps_both_views": round((n - 1) / span, 2) if span > 0 else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.scenes")
    ap.add_argument("--out", default=None)
    ap.add_argument("--frames", default="0:300")
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--engine", default="workbench", choices=("workbench", "cycles"))
    args = ap.parse_args(argv)
    fig = run(args.out, args.frames, args.size, args.engine)
    print(f"scene benchmark  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"machine          {_cpu()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    print(f"scene            {fig['scene']}")
    print(f"truth only       {fig['truth_only_wall_s']:7.1f} s wall")
    print(f"full build       {fig['full_build_wall_s']:7.1f} s wall")
    print(f"render rate      {fig['render_fps_both_views']:7.2f} frames/s (main + reference per frame)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
