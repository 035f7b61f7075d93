"""Helpers the benchmark scripts share: load a scene, time a block, peak memory, tables.

Benchmarks are run by hand (``python -m bench.<name>``) and print figures; nothing here
asserts a time.  Usage::

    from bench.common import Timer, load_scene, markdown_table, peak_rss_mb, machine

    scene = load_scene("out/scenes/small")
    with Timer() as t:
        run(scene.main)
    print(markdown_table([{"stage": "run", "s": t.seconds, "peak MB": peak_rss_mb()}]))
"""
from __future__ import annotations

import json
import os
import platform
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import EngineError
from keypose.engine.evaluate import load_truth

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Scene:
    """A built ground-truth scene (``scenes/build.py``): paths and truth arrays."""
    root: Path
    truth: dict
    config: dict = field(default_factory=dict)

    @property
    def main(self) -> Path:
        """The main view: ``main.mp4`` if it was encoded, else the PNG folder."""
        return self.root / "main.mp4" if (self.root / "main.mp4").exists() else self.root / "main"

    @property
    def frames_dir(self) -> Path:
        return self.root / "main"

    @property
    def reference_dir(self) -> Path:
        return self.root / "reference"

    @property
    def n(self) -> int:
        return int(np.asarray(self.truth["joints_cam"]).shape[0])

    @property
    def size(self) -> tuple:
        return int(self.truth["width"]), int(self.truth["height"])

    @property
    def fps(self) -> float:
        return float(self.truth["fps"])


def load_scene(path, require_complete: bool = True) -> Scene:
    """Load a scene folder (``truth.npz``, ``scene.json``, ``main/``, ``reference/``).

    Parameters
    ----------
    path : str or Path
        The scene folder, relative to the repository or absolute.
    require_complete : bool
        Refuse a folder without the ``COMPLETE`` marker (a build still running or broken).
    """
    root = Path(path)
    if not root.is_absolute() and not root.exists():
        root = REPO / root
    if not (root / "truth.npz").exists():
        raise EngineError(f"{root}: no truth.npz (build it with python -m scenes.build)")
    if require_complete and not (root / "COMPLETE").exists():
        raise EngineError(f"{root}: scene is not COMPLETE (still building, or the build failed)")
    config = {}
    if (root / "scene.json").exists():
        config = json.loads((root / "scene.json").read_text())
    return Scene(root=root, truth=load_truth(root / "truth.npz"), config=config)


class Timer:
    """Wall time of a ``with`` block (``time.perf_counter``) and CPU time of this process."""

    def __enter__(self) -> "Timer":
        self._t0 = time.perf_counter()
        self._c0 = time.process_time()
        self.seconds = float("nan")
        self.cpu_seconds = float("nan")
        return self

    def __exit__(self, *exc) -> bool:
        self.seconds = time.perf_counter() - self._t0
        self.cpu_seconds = time.process_time() - self._c0
        return False


def timed(fn, *args, repeat: int = 1, **kwargs):
    """Call ``fn`` ``repeat`` times; return ``(last result, best wall seconds)``."""
    best = float("inf")
    result = None
    for _ in range(max(1, repeat)):
        with Timer() as t:
            result = fn(*args, **kwargs)
        best = min(best, t.seconds)
    return result, best


def peak_rss_mb(children: bool = False) -> float:
    """Peak resident memory so far, MiB (``ru_maxrss``: KiB on Linux, bytes on macOS).

    ``children=True`` gives the largest of the waited-for child processes instead (e.g. a
    Blender render run as a subprocess).
    """
    who = resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF
    peak = resource.getrusage(who).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


def machine() -> str:
    """One line naming the machine, for BENCHMARKS.md: CPU model, cores, Python, date (UTC)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return f"{cpu}, {cores} cores, Python {platform.python_version()}, {platform.system()}, {date}"


def _cell(value, digits: int) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            return "n/a"
        if value != 0 and not 1e-3 <= abs(value) < 1e6:
            return f"{value:.{digits}g}"
        return f"{value:.{digits}f}".rstrip("0").rstrip(".")
    return str(value)


def markdown_table(rows, columns=None, digits: int = 3) -> str:
    """A GitHub markdown table of a list of dicts (columns: the first row's keys by default).

    Floats are shown with ``digits`` decimals (trailing zeros dropped); None and NaN as n/a.
    """
    rows = list(rows)
    if not rows:
        return ""
    columns = list(columns or rows[0].keys())
    text = [[_cell(r.get(c), digits) for c in columns] for r in rows]
    width = [max(len(str(c)), *(len(t[i]) for t in text)) for i, c in enumerate(columns)]
    line = lambda cells: "| " + " | ".join(s.ljust(w) for s, w in zip(cells, width)) + " |"
    out = [line([str(c) for c in columns]), "|" + "|".join("-" * (w + 2) for w in width) + "|"]
    out += [line(t) for t in text]
    return "\n".join(out)


class LoopedFrames:
    """A frame source repeating another ``times`` times (timing runs only: 1800 frames out of a
    300-frame clip).  Its ``path`` is the source's plus ``#loopK``, so no cache takes it for
    the clip itself."""

    def __init__(self, source, times: int):
        self.source, self.times = source, int(times)
        self.path = Path(str(source.path) + f"#loop{times}")
        self.size, self.fps, self.start = source.size, source.fps, 0

    def __len__(self):
        return len(self.source) * self.times

    def read(self, i):
        return self.source.read(int(i) % len(self.source))

    def __iter__(self):
        for i in range(len(self)):
            yield i, self.read(i)
