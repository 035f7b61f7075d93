"""Benchmark: the whole method on the hard preset (issue 14 item 5) beside the same frames of
the easy scene.

``python -m bench.hard [--clips cmu_006_02,cmu_002_07] [--ablation]``

For each clip of :data:`bench.hard_scenes.CLIPS`: the hard scene (``scenes.build --preset
hard``, cached in ``out/bench/scenes/<clip>_hard``) and the easy bench scene of the clip cut
to the same frames (``--frames``) each go through the batch with the simulated annotator,
without the Blender steps.  Figures against the issue's targets:

- localisation: the share of frames whose head and both feet (left/right ignored, as the
  distance matrices use their midpoint) lie within 5% of the person's height of the truth
  (target >= 0.90 on the hard scene);
- PCK@10% of the transferred 2D joints (target >= 0.90);
- PA-MPJPE, and its ratio to the easy scene's (target <= 1.20).

``--ablation`` also runs both scenes without the intensity edges
(``engine.edgels.INTENSITY_EDGES`` off, in its own output folder so no cache is shared).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import hard_scenes  # noqa: E402

RUNS = ROOT / "out" / "bench" / "runs" / "hard"


def localisation_share(loc_path: Path, truth: dict, first: int, n: int) -> dict:
    """Shares of frames localised within 5% of the height (truth rows ``first:first + n``)."""
    loc = np.load(loc_path)
    rows = slice(first, first + n)
    H = np.asarray(truth["height_px"])[rows]
    names = list(truth["joint_names"])
    head_t = np.asarray(truth["joints_2d"])[rows, names.index("head")]
    feet_t = np.asarray(truth["feet_2d"])[rows]
    e_head = np.linalg.norm(loc["head"] - head_t, axis=1) / H
    e_feet = np.linalg.norm(loc["feet"] - feet_t, axis=2).max(axis=1) / H
    e_swap = np.linalg.norm(loc["feet"][:, ::-1] - feet_t, axis=2).max(axis=1) / H
    feet_ok = np.minimum(e_feet, e_swap) < 0.05
    return {"head_5": float(np.mean(e_head < 0.05)), "feet_5": float(np.mean(feet_ok)),
            "loc_5": float(np.mean((e_head < 0.05) & feet_ok)), "lost": int(np.sum(loc["lost"]))}


def run_scene(scene: Path, out: Path, frames=None, intensity: bool = True, truth_loc: bool = False,
              log=print) -> dict:
    """The batch (simulated annotator, no Blender steps) on one scene; its figures.

    ``truth_loc``: the head and feet tracks are the truth's instead of the localiser's (a
    diagnosis of which stage loses accuracy, never a figure of the method)."""
    from addon import package
    package.load()
    from keypose import runner
    from keypose.engine import edgels, localise
    from keypose.engine.analyse.result import localisation_from_points
    from keypose.runner.phases import run as run_batch
    truth = dict(np.load(scene / "truth.npz"))
    first, stop = frames if frames is not None else (0, len(truth["frames"]))
    names = list(truth["joint_names"])
    saved = edgels.INTENSITY_EDGES, localise.localise
    edgels.INTENSITY_EDGES = intensity
    if truth_loc:
        localise.localise = lambda source, setup, progress=None, cache=None: localisation_from_points(
            truth["joints_2d"][first:stop, names.index("head")], truth["feet_2d"][first:stop], source.size)
    try:
        settings = runner.Settings(video=scene / "main", out=out, truth=scene / "truth.npz",
                                   overwrite=True, fps=float(truth["fps"]), render=False,
                                   frames=frames)
        t0 = time.monotonic()
        outcome = run_batch(settings, progress=None, log=lambda *_: None, blender_steps=None)
        wall = time.monotonic() - t0
    finally:
        edgels.INTENSITY_EDGES, localise.localise = saved
    if outcome.code != runner.EXIT_OK:
        raise RuntimeError(f"{scene}: batch stopped with code {outcome.code}: {outcome.message}")
    m, h = outcome.metrics, outcome.headline
    fig = localisation_share(out / "cache" / "localisation.npz", truth, first, stop - first) \
        if not truth_loc else {"head_5": 1.0, "feet_5": 1.0, "loc_5": 1.0, "lost": 0}
    fig.update({"pck_10": m.get("pck_10"), "pck_5": m.get("pck_5"), "pa_mpjpe_mm": m.get("pa_mpjpe_mm"),
                "keyframes": h.get("keyframes"), "frames": m.get("frames"), "wall_s": round(wall, 1)})
    log(f"{scene.name} frames {first}:{stop} intensity={intensity} truth_loc={truth_loc}: {fig}")
    return fig


def run(clips=None, ablation: bool = False, log=print) -> dict:
    """Flat figures for BENCHMARKS.md (``make bench`` calls this once)."""
    out = {}
    for clip in clips or list(hard_scenes.CLIPS):
        hard = hard_scenes.ensure(clip, log=log)
        opts = hard_scenes.CLIPS[clip]
        a, b = (int(v) for v in opts[opts.index("--frames") + 1].split(":"))
        easy = hard_scenes.SCENES / clip
        if not (easy / "COMPLETE").exists():
            raise RuntimeError(f"{easy}: the easy bench scene is not built (python -m bench.run --clips {clip})")
        for intensity in (True, False) if ablation else (True,):
            tag = "" if intensity else " (no intensity edges)"
            suffix = "" if intensity else "_colour_only"
            fh = run_scene(hard, RUNS / f"{clip}_hard{suffix}", None, intensity, log)
            fe = run_scene(easy, RUNS / f"{clip}_easy{suffix}", (a, b), intensity, log)
            key = f"{clip} {a}:{b}{tag}"
            out[f"{key}: hard localisation within 5% H (head and feet)"] = fh["loc_5"]
            out[f"{key}: hard head / feet within 5% H"] = f"{fh['head_5']:.3f} / {fh['feet_5']:.3f}"
            out[f"{key}: easy localisation within 5% H"] = fe["loc_5"]
            out[f"{key}: hard / easy PCK@10%"] = f"{fh['pck_10']:.3f} / {fe['pck_10']:.3f}"
            out[f"{key}: hard / easy PCK@5%"] = f"{fh['pck_5']:.3f} / {fe['pck_5']:.3f}"
            out[f"{key}: hard / easy PA-MPJPE (mm)"] = f"{fh['pa_mpjpe_mm']:.1f} / {fe['pa_mpjpe_mm']:.1f}"
            out[f"{key}: PA-MPJPE hard / easy"] = fh["pa_mpjpe_mm"] / fe["pa_mpjpe_mm"]
            out[f"{key}: hard / easy keyframes"] = f"{fh['keyframes']} / {fe['keyframes']}"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.hard")
    ap.add_argument("--clips", default=",".join(hard_scenes.CLIPS))
    ap.add_argument("--ablation", action="store_true", help="also without the intensity edges")
    args = ap.parse_args(argv)
    figs = run(args.clips.split(","), args.ablation)
    for k, v in figs.items():
        print(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
