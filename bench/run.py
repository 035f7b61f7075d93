"""``make bench``: every stage's benchmark and the whole method on every clip -> BENCHMARKS.md.

``python -m bench.run [--clips NAME,...] [--max-frames N] [--size WxH] [--no-stages]``

1. **Whole method per clip.**  For the long sequence (the paper's 1800 frames) and each
   clip of ``../shared/data/mocap``, a scene is built with ``scenes.build`` (cached in
   ``out/bench/scenes/<clip>`` while clip, options and scene code are unchanged), the batch
   runs on it with the simulated annotator, and ``engine.evaluate`` scores it: frames,
   keyframes, annotated share, PCK, PA-MPJPE, sequence MPJPE, reference-view error,
   bone-length variation, acceleration error, and the seconds of each stage.
2. **Stage benchmarks.**  Every other ``bench/<stage>.py`` is imported; its ``run()``
   returns a flat dict of figures (name -> number or text).  A ``run`` that takes a
   ``scene`` argument is called once per clip with the clip's scene folder; one that takes
   none, once.  A module without ``run`` has its ``main()`` output captured instead.
3. **BENCHMARKS.md.**  The part between ``<!-- bench/run.py: begin -->`` and ``<!-- bench/run.py:
   end -->`` is rewritten with the tables, the machine (CPU model, cores, RAM) and the date;
   text outside the markers (hand-written notes of other benchmarks) is kept.

Heavy: run it by hand (``nice`` is applied to the scene builds).  Figures are printed as
they come, so a partial run is still informative.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import inspect
import io
import os
import platform
import re
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_MOCAP = ROOT.parent / "shared" / "data" / "mocap"
OUT = ROOT / "out" / "bench"
BENCHMARKS = ROOT / "BENCHMARKS.md"
BEGIN, END = "<!-- bench/run.py: begin -->", "<!-- bench/run.py: end -->"
LONG_NAME = "long_1800"
LONG_FRAMES = 1800
"""The paper's sequence length (36 s of tennis): the long sequence every stage is timed on."""

# (label, key in engine.evaluate's figures, format)
FIGURES = (
    ("frames", "frames", "{:d}"),
    ("keyframes (upper / lower / union)", None, "{}"),
    ("annotated share", "annotated_share", "{:.2%}"),
    ("PCK@5% height", "pck_5", "{:.3f}"),
    ("PCK@10% height", "pck_10", "{:.3f}"),
    ("2D error (px)", "error_2d_px", "{:.2f}"),
    ("PA-MPJPE (mm)", "pa_mpjpe_mm", "{:.1f}"),
    ("PA-MPJPE of keyframe interpolation alone (mm)", None, "{:.1f}"),
    ("sequence MPJPE, global scale (mm)", "mpjpe_mm", "{:.1f}"),
    ("reference-view error (share of height)", "ref_error_height", "{:.4f}"),
    ("bone-length CV (mean / max)", None, "{}"),
    ("acceleration error (mm/frame^2)", "accel_error_mm_per_frame2", "{:.2f}"),
    ("depth-order accuracy", "depth_order_accuracy", "{:.3f}"),
)


def _load_package():
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from addon import package
    package.load()


# ------------------------------------------------------------------------------ machine
def machine() -> dict:
    """CPU model, cores, RAM, OS and date of this run."""
    model = platform.processor() or "unknown"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        m = re.search(r"Model name:\s*(.+)", out)
        model = m.group(1).strip() if m else model
    except (OSError, subprocess.SubprocessError):
        pass
    ram = "unknown"
    with contextlib.suppress(OSError):
        kb = int(re.search(r"MemTotal:\s*(\d+)", Path("/proc/meminfo").read_text()).group(1))
        ram = f"{kb / 1024 ** 2:.1f} GiB"
    return {"cpu": model, "cores": os.cpu_count(), "ram": ram, "os": platform.platform(),
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d %H:%M %Z")}


# ------------------------------------------------------------------------------ clips
def bvh_duration(path: Path) -> float:
    """Seconds of motion in a BVH after its prepended T-pose (frame 1), from the header."""
    frames = frame_time = None
    with open(path) as fh:
        for line in fh:
            if line.startswith("Frames:"):
                frames = int(line.split()[1])
            elif line.startswith("Frame Time:"):
                frame_time = float(line.split()[2])
                break
    if not frames or not frame_time:
        raise RuntimeError(f"{path}: no 'Frames:' / 'Frame Time:' in the BVH header")
    return (frames - 2) * frame_time


def clips(names=None, max_frames=None) -> list:
    """(name, bvh, scenes.build options) for the long sequence and each shared clip.

    The long sequence is the longest clip rendered at the frame rate that gives it
    :data:`LONG_FRAMES` frames (real motion, sampled more finely: scenes.build resamples);
    the others are rendered at 30 fps.
    """
    found = sorted(SHARED_MOCAP.glob("*.bvh"))
    out = []
    if found:
        longest = max(found, key=bvh_duration)
        fps = LONG_FRAMES / bvh_duration(longest)
        out.append((LONG_NAME, longest, ["--fps", f"{max(fps, 30.0):.4f}", "--frames", f"0:{LONG_FRAMES}"]))
    out += [(p.stem, p, ["--fps", "30"]) for p in found]
    if names:
        want = set(names)
        unknown = want - {c[0] for c in out}
        if unknown:
            raise SystemExit(f"bench.run: unknown clip(s) {sorted(unknown)}; have {[c[0] for c in out]}")
        by_name = {c[0]: c for c in out}
        out = [by_name[n] for n in names]  # in the order asked
    if max_frames:
        out = [(n, b, opts[:2] + ["--frames", f"0:{max_frames}"]) for n, b, opts in out]
    return out


# ------------------------------------------------------------------------------ whole method
def run_clip(name: str, bvh: Path, options: list, size: str, log=print) -> dict:
    """Build (or reuse) the clip's scene, run the batch on it, score it. Returns figures."""
    import numpy as np
    from keypose.addon import batch, demo
    from keypose import runner
    from keypose.runner.phases import run as run_batch
    scene_dir = OUT / "scenes" / name
    scene, build_s, built = demo.ensure_scene(bvh, scene_dir, list(options) + ["--size", size], log=log, nice=True)
    settings = runner.Settings(video=scene / "main", out=OUT / "runs" / name, truth=scene / "truth.npz",
                                 reference_camera=scene / "truth.npz", reference_video=scene / "reference",
                                 overwrite=True, fps=float(np.load(scene / "truth.npz")["fps"]))
    outcome = run_batch(settings, progress=batch.StageProgress(), log=log, blender_steps=batch.blender_steps)
    if outcome.code != runner.EXIT_OK:
        raise RuntimeError(f"{name}: batch stopped with code {outcome.code}: {outcome.message}")
    return {"scene": str(scene), "scene_build_s": build_s if built else None, "metrics": outcome.metrics,
            "headline": outcome.headline, "timings": outcome.timings}


def clip_table(name: str, fig: dict) -> str:
    m, h, t = fig["metrics"], fig["headline"], fig["timings"]
    rows = []
    for label, key, fmt in FIGURES:
        if key is not None:
            v = m.get(key)
            text = "n/a" if v is None else (fmt.format(int(v)) if fmt == "{:d}" else fmt.format(v))
        elif label.startswith("keyframes"):
            text = f"{h.get('keyframes_upper')} / {h.get('keyframes_lower')} / {h.get('keyframes')}"
        elif label.startswith("PA-MPJPE of"):
            v = h.get("pa_mpjpe_interpolation_mm")
            text = "n/a" if v is None else fmt.format(v)
        else:
            text = f"{m.get('bone_cv_mean', float('nan')):.4f} / {m.get('bone_cv_max', float('nan')):.4f}"
        rows.append(f"| {label} | {text} |")
    n = max(int(m.get("frames") or h.get("frames") or 1), 1)
    for stage, sec in t.items():
        rows.append(f"| time: {stage} (s) | {sec:.1f} ({1000 * sec / n:.1f} ms/frame) |")
    if fig.get("scene_build_s"):
        rows.append(f"| time: scene build, both views (s) | {fig['scene_build_s']:.0f} |")
    return f"### {name}\n\nscene `{Path(fig['scene']).relative_to(ROOT) if Path(fig['scene']).is_relative_to(ROOT) else fig['scene']}`\n\n" \
           "| figure | value |\n|---|---|\n" + "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------ stage benches
DEFAULT_SCENE = ROOT / "out" / "scenes" / "cmu_002_07_300"
"""The 300-frame scene the stage benchmarks default to (bench/keyframes, localise, metrics, ...)."""


def default_scene(size: str, log=print) -> Path:
    """Build (or reuse) :data:`DEFAULT_SCENE`: frames 0:300 of cmu_002_07 at 30 fps."""
    from keypose.addon import demo
    bvh = SHARED_MOCAP / "cmu_002_07.bvh"
    scene, _, _ = demo.ensure_scene(bvh, DEFAULT_SCENE, ["--fps", "30", "--frames", "0:300", "--size", size],
                                    log=log, nice=True)
    return scene


def stage_modules() -> list:
    """bench/<stage>.py files that are benchmarks (define run() or main()), not helpers."""
    found = []
    for p in sorted((ROOT / "bench").glob("*.py")):
        if p.stem in ("run", "__init__"):
            continue
        text = p.read_text()
        if re.search(r"^def (run|main)\(", text, re.M):
            found.append(p.stem)
    return found


def run_stage(module_name: str, scenes: dict, log=print) -> dict:
    """Figures of one stage benchmark: ``{scope: {name: value}}`` (scope "all" or a clip)."""
    mod = importlib.import_module(f"bench.{module_name}")
    fn = getattr(mod, "run", None)
    if fn is None:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = mod.main([]) if hasattr(mod, "main") else None
        return {"all": {"output": buf.getvalue().strip(), **({"exit": rc} if rc else {})}}
    params = inspect.signature(fn).parameters
    if "scene" in params and scenes:
        return {name: fn(scene=path) for name, path in scenes.items()}
    return {"all": fn()}


def stage_table(module_name: str, figures: dict) -> str:
    lines = [f"### bench/{module_name}.py\n"]
    for scope, figs in figures.items():
        if scope != "all":
            lines.append(f"*{scope}*\n")
        if isinstance(figs, dict) and set(figs) == {"output"}:
            lines.append("```\n" + str(figs["output"]) + "\n```\n")
            continue
        lines.append("| figure | value |\n|---|---|")
        for k, v in (figs or {}).items():
            lines.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
        lines.append("")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ BENCHMARKS.md
def write_benchmarks(body: str, path: Path = BENCHMARKS) -> None:
    """Replace the generated block of BENCHMARKS.md, keeping everything outside it."""
    from keypose.engine.fileio import atomic_write_bytes
    block = f"{BEGIN}\n{body.rstrip()}\n{END}\n"
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1].lstrip("\n")
    else:
        text = text.rstrip() + "\n\n" + block
    atomic_write_bytes(path, text.encode())
    os.chmod(path, 0o644)


def run_stages(args, scenes: dict, stage_sections: list, publish) -> None:
    """Every bench/<stage>.py (or those of ``--stages``), each table appended and published as it comes."""
    default_scene(args.size)
    wanted = args.stages.split(",") if args.stages else None
    for module_name in stage_modules():
        if wanted is not None and module_name not in wanted:
            continue
        print(f"\n=== bench/{module_name}.py ===", flush=True)
        try:
            figs = run_stage(module_name, scenes)
            table = stage_table(module_name, figs)
        except (Exception, SystemExit) as exc:   # one stage's failure must not end the bench
            traceback.print_exc()
            stage_sections.append(f"### bench/{module_name}.py\n\nfailed: `{type(exc).__name__}: {str(exc)[:300]}`\n")
            continue
        print(table, flush=True)
        stage_sections.append(table)
        publish(False)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench.run", description="Run every benchmark and rewrite BENCHMARKS.md.")
    p.add_argument("--clips", help=f"comma-separated clip names (default: {LONG_NAME} and every shared clip)")
    p.add_argument("--max-frames", type=int, help="cut every clip to this many frames (quick runs)")
    p.add_argument("--size", default="640x360", help="render size of the scenes")
    p.add_argument("--no-stages", action="store_true", help="skip bench/<stage>.py")
    p.add_argument("--no-clips", action="store_true", help="skip the whole-method runs")
    p.add_argument("--stages", help="comma-separated bench/<stage>.py names to run (default: all)")
    p.add_argument("--append", action="store_true",
                   help="keep the tables already in BENCHMARKS.md's block and add these stages' after them "
                        "(with --no-clips: finish a run that stopped part-way)")
    p.add_argument("--dry-run", action="store_true", help="print BENCHMARKS.md's block instead of writing it")
    args = p.parse_args(argv)
    _load_package()
    info = machine()
    print(f"machine: {info}")
    sections, scenes = [], {}
    t_all = time.monotonic()
    stage_sections = []

    old = BENCHMARKS.read_text() if args.append and BENCHMARKS.exists() else ""
    kept = old.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n") + "\n" if BEGIN in old and END in old else ""

    def block(final: bool) -> str:
        """The block's text: the kept tables and these stages' (``--append``), or the whole run's."""
        if kept:
            return kept + "\n" + "\n".join(stage_sections)
        state = "" if final else " **Partial: still running.**"
        body = [f"## Whole method per clip (`make bench`, {info['date']})\n",
                f"Machine: {info['cpu']}, {info['cores']} cores, {info['ram']} RAM; {info['os']}; "
                f"Python {info['python']}. {time.monotonic() - t_all:.0f} s{' in all' if final else ' so far'}.{state} Command: "
                f"`python -m bench.run {' '.join(argv if argv is not None else sys.argv[1:])}` (scenes at {args.size}"
                f"{f', cut to {args.max_frames} frames' if args.max_frames else ''}).\n",
                "Simulated annotator (truth 2D + 2 px noise at 640x360, truth depth flags, no limb lengths, so "
                "the 3D stage estimates them from the footage); errors against the scene truth by "
                "`engine.evaluate`. `time: analyse` is 0 where the analysis came from its cache; the "
                "uncached time is `analyse_s` under bench/keyframes.py.\n"]
        body += sections or ["(no clip run)\n"]
        if stage_sections:
            body += ["## Stage benchmarks\n"] + stage_sections
        return "\n".join(body)

    def publish(final: bool) -> None:
        """Rewrite the block with what is measured so far (a long run shows partial tables)."""
        text = block(final)
        if args.dry_run:
            if final:
                print(text)
        else:
            write_benchmarks(text)
            if final:
                print(f"\nwrote {BENCHMARKS}")

    if not args.no_clips:
        for name, bvh, options in clips(args.clips.split(",") if args.clips else None, args.max_frames):
            print(f"\n=== {name} ({bvh.name}) ===", flush=True)
            try:
                fig = run_clip(name, bvh, options, args.size)
            except Exception as exc:  # keep going: one broken clip must not hide the others
                traceback.print_exc()
                sections.append(f"### {name}\n\nfailed: `{type(exc).__name__}: {str(exc)[:300]}`\n")
                publish(False)
                continue
            scenes[name] = Path(fig["scene"])
            table = clip_table(name, fig)
            print(table, flush=True)
            sections.append(table)
            publish(False)
    if args.no_clips:         # the stages per clip still see the clips' scenes already built
        scenes = {name: OUT / "scenes" / name for name, _bvh, _o in clips(args.clips.split(",") if args.clips else None,
                                                                          args.max_frames)
                  if (OUT / "scenes" / name / "COMPLETE").exists()}
    if not args.no_stages:
        run_stages(args, scenes, stage_sections, publish)
    publish(True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
