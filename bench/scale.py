"""How the whole method grows with N: wall and CPU time per stage, peak memory, disk (issue 17 item 7).

``python -m bench.scale [--frames 300,1800,5400] [--phase all|analyse] [--out out/bench/scale]``
(``make bench-scale``; not part of ``make bench``: at 5400 frames and more it runs for many
minutes).  ``python -m bench.scale --parse DIR`` prints the table of a run made before.

For each N the scene is the bench's long sequence (``out/bench/scenes/long_1800``): its first
N frames, or for N > 1800 that sequence looped (:mod:`bench.loop_scene`, built once beside it
as ``long_<frames>``).  The batch runs as its own process (``python -m addon.batch``, simulated
annotator, ``--no-render``) under ``/usr/bin/time -v`` (peak RSS, CPU), while
``bench/sample_run.sh`` samples every few seconds its CPU seconds, resident memory, the bytes
under its output folder (the cache with its matrices and scratch) and its progress label.
Per-stage CPU is the CPU spent while each progress label was showing, wall per stage the
batch's own ``run.json`` timings (or the samples' when the run did not finish).

On a shared machine wall time depends on the others' load: CPU seconds are the figure that
does not; both are printed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "out" / "bench" / "scenes"
SOURCE = SCENES / "long_1800"
SAMPLER = ROOT / "bench" / "sample_run.sh"
FPS = 96.0835
"""long_1800's frame rate (the longest clip rendered to 1800 frames)."""

STAGES = (  # progress label prefix -> stage row
    ("checking the set-up", "set-up check"),
    ("localising", "localise"),
    ("edge elements", "edge elements"),
    ("distance matrices", "directed sums"),
    ("C from the sums", "C"),
    ("D (smoothing", "D"),
    ("keyframes", "keyframe selection"),
    ("pictures", "pictures"),
    ("transfer", "transfer"),
    ("3D key poses", "reconstruct"),
    ("interpolating", "reconstruct"),
    ("refin", "reconstruct"),
    ("link rotations", "reconstruct"),
    ("camera", "world"),
    ("background", "world"),
    ("world", "world"),
    ("ground", "world"),
)


def scene_for(n: int) -> tuple:
    """(scene folder, --frames argument) with at least ``n`` frames of the long sequence."""
    import numpy as np
    with np.load(SOURCE / "truth.npz") as z:
        per = int(z["joints_2d"].shape[0])
    if n <= per:
        return SOURCE, f"0:{n}"
    times = math.ceil(n / per)
    scene = SCENES / f"long_{per * times}"
    if not (scene / "COMPLETE").exists():
        from bench.loop_scene import build
        build(SOURCE, times, scene)
    return scene, f"0:{n}"


def run_batch(n: int, out: Path, phase: str = "all", every: float = 5.0) -> Path:
    """One batch run of ``n`` frames into ``out/N<n>``; returns that folder (samples, time, run.json)."""
    scene, frames = scene_for(n)
    folder = out / f"N{n}"
    run_dir = folder / "run"
    folder.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "addon.batch", "--video", scene / "main", "--out", run_dir,
            "--simulate-annotator", scene / "truth.npz", "--reference-camera", scene / "truth.npz",
            "--reference-video", scene / "reference", "--fps", str(FPS), "--frames", frames, "--no-render",
            "--overwrite", "--phase", phase]
    with open(folder / "log.txt", "w") as log:
        proc = subprocess.Popen(["/usr/bin/time", "-v", "-o", str(folder / "time.txt"), *map(str, argv)],
                                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        time.sleep(1.0)
        child = _child(proc.pid) or proc.pid
        with open(folder / "samples.txt", "w") as samples:
            sampler = subprocess.Popen(["sh", str(SAMPLER), str(child), str(run_dir), str(folder / "log.txt"),
                                        str(every)], stdout=samples)
            proc.wait()
            sampler.wait()
    (folder / "meta.json").write_text(json.dumps({"frames": n, "phase": phase, "exit": proc.returncode,
                                                  "scene": str(scene)}))
    return folder


def _child(pid: int):
    try:
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
        return int(out[0]) if out else None
    except (OSError, ValueError):
        return None


def _stage(label: str) -> str:
    for prefix, name in STAGES:
        if label.startswith(prefix):
            return name
    return "other" if label else "start-up"


def parse(folder: Path) -> dict:
    """Figures of one run folder: per stage CPU and wall, peak RSS, peak and final disk."""
    folder = Path(folder)
    rows = []
    for line in (folder / "samples.txt").read_text().splitlines():
        parts = line.split(maxsplit=4)
        if len(parts) >= 4:
            rows.append((float(parts[0]), float(parts[1]), int(parts[2]), int(parts[3]),
                         parts[4].strip() if len(parts) > 4 else ""))
    stages = {}
    for (t0, c0, *_), (t1, c1, _, _, label) in zip(rows, rows[1:]):
        s = stages.setdefault(_stage(label), {"cpu_s": 0.0, "wall_s": 0.0})
        s["cpu_s"] += c1 - c0
        s["wall_s"] += t1 - t0
    fig = {"stages": stages, "sampled_wall_s": rows[-1][0] - rows[0][0] if rows else 0.0,
           "peak_disk_gb": max((r[3] for r in rows), default=0) / 1e9,
           "peak_rss_sampled_gb": max((r[2] for r in rows), default=0) / 1e6}
    timef = folder / "time.txt"
    if timef.exists():
        text = timef.read_text()
        grab = lambda key: re.search(rf"{re.escape(key)}: ([\d.:]+)", text)  # noqa: E731
        if grab("Maximum resident set size (kbytes)"):
            fig["peak_rss_gb"] = int(grab("Maximum resident set size (kbytes)").group(1)) / 1e6
            fig["cpu_s"] = float(grab("User time (seconds)").group(1)) + float(grab("System time (seconds)").group(1))
            wall = grab("Elapsed (wall clock) time (h:mm:ss or m:ss)").group(1).split(":")
            fig["wall_s"] = sum(float(v) * 60 ** i for i, v in enumerate(reversed(wall)))
    runj = folder / "run" / "run.json"
    if runj.exists():
        info = json.loads(runj.read_text())
        fig["timings"] = info.get("timings") or info.get("outcome", {}).get("timings", {})
    cache = folder / "run" / "cache"
    if cache.is_dir():
        fig["final_cache_gb"] = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file()) / 1e9
    meta = folder / "meta.json"
    if meta.exists():
        fig.update(json.loads(meta.read_text()))
    return fig


def table(figs: list) -> str:
    """Markdown: one column per run, rows per stage (CPU s / wall s), then memory and disk."""
    names = sorted({s for f in figs for s in f["stages"]}, key=lambda s: [n for _, n in STAGES].index(s)
                   if s in [n for _, n in STAGES] else -1)
    head = "| stage: CPU s / wall s | " + " | ".join(f"N = {f.get('frames', '?')}" for f in figs) + " |"
    lines = [head, "|---" * (len(figs) + 1) + "|"]
    for s in names:
        cells = [f"{f['stages'][s]['cpu_s']:.0f} / {f['stages'][s]['wall_s']:.0f}" if s in f["stages"] else ""
                 for f in figs]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    def cell(f, key, fmt):
        return fmt.format(f[key]) if key in f else "n/a"
    lines.append("| whole run: CPU s / wall s | " + " | ".join(
        f"{cell(f, 'cpu_s', '{:.0f}')} / {cell(f, 'wall_s', '{:.0f}')}" for f in figs) + " |")
    lines.append("| peak memory (max RSS, GB) | " + " | ".join(
        cell(f, "peak_rss_gb", "{:.2f}") if "peak_rss_gb" in f else cell(f, "peak_rss_sampled_gb", "~{:.2f}")
        for f in figs) + " |")
    lines.append("| peak disk of the output folder (GB, sampled) | " + " | ".join(
        cell(f, "peak_disk_gb", "{:.2f}") for f in figs) + " |")
    lines.append("| cache at the end (GB) | " + " | ".join(cell(f, "final_cache_gb", "{:.2f}") for f in figs) + " |")
    return "\n".join(lines)


def matrix_seconds(cache: Path, repeat: int = 3) -> dict:
    """CPU and wall seconds of both parts' matrices from an analysis cache's edge elements.

    The directed sums, A/B/C, beta and D of both parts, as the analysis computes them (best of
    ``repeat``); the figures of the issue's "1800 frames in 5 s" target.  Run it with this
    checkout and with an older one (``PYTHONPATH``) to compare.
    """
    import numpy as np
    import bench  # noqa: F401  (loads the checkout as keypose)
    from keypose.engine import distance as dm
    from keypose.engine.edgels import EdgelSet
    from keypose.engine.keyframes import choose_beta
    meta = sorted(Path(cache).glob("analysis-*.json"))[0]
    info = json.loads(meta.read_text())
    with np.load(Path(cache) / f"features-{info['features']}.npz") as z:
        es = EdgelSet.from_arrays({k: z[k] for k in z.files})
    best = {}
    for _ in range(repeat):
        got = {}
        c0, w0 = time.process_time(), time.perf_counter()
        count, total, n = dm.directed_sums(es)
        got["directed sums"] = (time.process_time() - c0, time.perf_counter() - w0)
        c0, w0 = time.process_time(), time.perf_counter()
        Cs = [dm.combine(count[p], total[p], n[p])[2] for p in range(2)]
        got["A, B, C"] = (time.process_time() - c0, time.perf_counter() - w0)
        c0, w0 = time.process_time(), time.perf_counter()
        for C in Cs:
            dm.smooth(C, choose_beta(C, fps=float(info["fps"])))
        got["beta, D"] = (time.process_time() - c0, time.perf_counter() - w0)
        got["both parts"] = tuple(sum(v[i] for v in got.values()) for i in range(2))
        best = {k: min(best.get(k, v), v) for k, v in got.items()}
    return {"frames": len(es), **{k: {"cpu_s": round(v[0], 2), "wall_s": round(v[1], 2)} for k, v in best.items()}}


def cli(argv=None) -> int:
    """The command line (named cli, not main or run: `make bench` runs only the quick benchmarks)."""
    ap = argparse.ArgumentParser(prog="bench.scale", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="300,1800,5400", help="comma-separated N (default 300,1800,5400)")
    ap.add_argument("--phase", default="all", choices=("all", "analyse"))
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench" / "scale")
    ap.add_argument("--every", type=float, default=5.0, help="seconds between samples")
    ap.add_argument("--parse", type=Path, nargs="*", help="print the table of earlier run folders instead")
    ap.add_argument("--matrices", type=Path, help="an analysis cache: time both parts' matrices from its edge elements")
    args = ap.parse_args(argv)
    if args.matrices:
        print(json.dumps(matrix_seconds(args.matrices), indent=1))
        return 0
    if args.parse:
        folders = args.parse
    else:
        os.environ.setdefault("PYTHONUNBUFFERED", "1")
        folders = []
        for n in (int(v) for v in args.frames.split(",")):
            folders.append(run_batch(n, args.out, args.phase, args.every))
            print(table([parse(f) for f in folders]), flush=True)
    figs = [parse(f) for f in folders]
    print(table(figs))
    print(json.dumps(figs, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(cli())
