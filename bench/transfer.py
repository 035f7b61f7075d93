"""Benchmark of stage 6 (joint transfer) on a ground-truth scene; run by hand, prints figures.

    .venv/bin/python -m bench.transfer --scene out/scenes/cmu_002_07_300 [--loops 6]

Keyframes: from the keyframe stage (``engine.analyse``) when ``--keyframes analysis`` and it is
available, else ``engine.keyframes.select_keyframes`` on a truth-pose distance matrix (mean
joint distance of the part after head/feet alignment, over the head-feet height).  Head and
feet: ``engine.localise`` (``--loc localise``, default) or the truth (``--loc truth``).
Annotations: the simulated annotator on the keyframes.  Edge elements: ``engine.edgels`` with
regions learnt from the set-up frame, computed once per frame and held (they are small).

Figures: median px error, PCK at 5% and 10% of the truth's person height over all frames
(a missing joint counts as a miss), split into well-represented / other frames and joints
occluded in the truth, for plain copy / transfer / transfer + refinement; the proposal score
(leave-one-keyframe-out); and the time of 1800 frames (the scene looped).

Layout: bench() is the benchmark's protocol, read top to bottom beside BENCHMARKS.md; not library code.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import annotate_sim, transfer as T
from keypose.engine.edgels import body_transform, extract_edgels
from bench.common import LoopedFrames
from keypose.engine.frames import open_frames
from keypose.engine.keyframes import select_keyframes
from keypose.engine.regions import learn_regions
from keypose.engine.skeleton import JOINT_INDEX, LOWER_BODY, UPPER_BODY, J


def truth_distance(joints_2d, head, feet, ids) -> np.ndarray:
    """(N, N) float32 mean distance of joints ``ids`` in the body-normalised frame."""
    body = np.stack([joints_2d[i] @ body_transform(head[i], feet[i])[:, :2].T + body_transform(head[i], feet[i])[:, 2]
                     for i in range(len(head))])[:, ids]                       # (N, n, 2)
    D = np.zeros((len(body), len(body)), np.float32)
    for a in range(len(body)):  # rows one at a time: O(N^2) memory only for D itself
        D[a] = np.linalg.norm(body[a][None] - body, axis=2).mean(axis=1)
    return D


def tile(kset, loops, n):
    from keypose.engine.keyframes import KeyframeSet
    return KeyframeSet(frames=kset.frames, assign=np.tile(kset.assign, loops), well=np.tile(kset.well, loops),
                       interp=np.tile(kset.interp, loops), beta=kset.beta, cost=kset.cost)


def scores(joints, truth2d, height, mask):
    """median px, PCK@5%, PCK@10%, coverage over entries of ``mask (N, J)``."""
    err = np.linalg.norm(joints - truth2d, axis=2)
    e = err[mask]
    h = np.broadcast_to(height[:, None], err.shape)[mask]
    present = np.isfinite(e)
    if e.size == 0:
        return (np.nan,) * 4
    miss = np.where(present, e, np.inf)
    return (float(np.median(e[present])) if present.any() else np.nan,
            float((miss <= 0.05 * h).mean()), float((miss <= 0.10 * h).mean()), float(present.mean()))


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="out/scenes/cmu_002_07_300")
    ap.add_argument("--loops", type=int, default=6, help="repeat the scene for the timing run")
    ap.add_argument("--loc", choices=("localise", "truth"), default="localise")
    ap.add_argument("--keyframes", choices=("analysis", "truth"), default="analysis",
                    help="keyframes (and head/feet, edge elements) from engine.analyse, or from a truth-pose D")
    ap.add_argument("--cache", default="out/h5-bench-cache", help="analysis cache folder")
    ap.add_argument("--sigma", type=float, default=2.0, help="simulated click noise at 640x360, px")
    ap.add_argument("--alpha", type=float, default=0.95)
    ap.add_argument("--kpf", type=int, default=T.KEYFRAMES_PER_FRAME, help="keyframes combined per frame")
    ap.add_argument("--no-timing", action="store_true")
    return ap


def main(argv=None) -> int:
    bench(parser().parse_args(argv))
    return 0


def run(scene=None, log=print) -> dict:
    """Figures of one scene (for ``bench/run.py``); the timing loops it to at least 1800 frames."""
    args = parser().parse_args([] if scene is None else ["--scene", str(scene)])
    n = len(open_frames(Path(args.scene) / "main"))
    args.loops = max(1, int(np.ceil(1800 / n)))
    return bench(args, log)


def bench(args, log=print) -> dict:
    """Run the benchmark of ``args`` (see :func:`parser`), print through ``log``, return figures."""
    figures = {}

    scene = Path(args.scene)
    truth = dict(np.load(scene / "truth.npz"))
    src = open_frames(scene / "main")
    n = len(src)
    t2d = truth["joints_2d"].astype(float)
    height = truth["height_px"].astype(float)
    visible = truth["visible"].astype(bool)
    setup = annotate_sim.setup_marks(truth, 0)

    if args.keyframes == "analysis":
        from keypose.engine.analyse import analyse, localisation_from_points
        given = None
        if args.loc == "truth":
            given = localisation_from_points(t2d[:, JOINT_INDEX["head"]], truth["feet_2d"], src.size)
        an = analyse(src, setup, cache_dir=Path(args.cache) / scene.name, localisation=given, pictures=False)
        head, feet = an.localisation.head.astype(float), an.localisation.feet.astype(float)
        lost = an.flags != 0
        edgels_of = lambda i, image: an.frame_edgels(i % n)  # noqa: E731
        ks = {"upper": an.upper, "lower": an.lower}
        D = {p: np.asarray(an.matrices[p]["D"]) for p in ("upper", "lower")}
    else:
        if args.loc == "localise":
            from keypose.engine.localise import localise
            loc = localise(src, setup)
            head, feet = loc.head.astype(float), loc.feet.astype(float)
        else:
            head, feet = t2d[:, JOINT_INDEX["head"]], truth["feet_2d"].astype(float)
        lost = ~(np.isfinite(head).all(1) & np.isfinite(feet).all((1, 2)))
        regions = learn_regions(src.read(setup["frame"]), setup)
        cache = {i: extract_edgels(img, regions, head[i], feet[i]) for i, img in src}
        edgels_of = lambda i, image: cache[i % n]  # noqa: E731
        th, tf = t2d[:, JOINT_INDEX["head"]], truth["feet_2d"].astype(float)
        D = {"upper": truth_distance(t2d, th, tf, UPPER_BODY), "lower": truth_distance(t2d, th, tf, LOWER_BODY)}
        ks = {p: select_keyframes(D[p], alpha=args.alpha, fps=src.fps) for p in D}
    frames = np.union1d(ks["upper"].frames, ks["lower"].frames)
    parts = [[p for p in ("upper", "lower") if f in ks[p].frames] for f in frames]
    ann = annotate_sim.simulate(truth, frames, parts=parts, sigma_px=args.sigma)
    log(f"scene {scene} ({n} frames {src.size[0]}x{src.size[1]}), person height "
          f"{np.median(height):.0f} px median; localisation {args.loc}; keyframes ({args.keyframes}) upper {len(ks['upper'].frames)}, "
          f"lower {len(ks['lower'].frames)}")

    well = np.zeros((n, J), bool)
    well[:, UPPER_BODY] = ks["upper"].well[:, None]
    well[:, LOWER_BODY] = ks["lower"].well[:, None]
    keyed = np.zeros((n, J), bool)
    keyed[np.isin(np.arange(n), frames)] = True
    groups = {"all": np.ones((n, J), bool), "well-represented": well, "other": ~well,
              "occluded (truth)": ~visible, "non-keyframes": ~keyed}
    log(f"{'method/keyframes':<12} {'frames':<18} {'median px':>9} {'PCK@5%':>7} {'PCK@10%':>8} {'present':>8}")
    results = {}
    kpf = args.kpf
    runs = [(m, kpf) for m in T.METHODS] + ([("full", 1)] if kpf != 1 else [])
    for method, k in runs:
        label = f"{method}/{k}kf"
        t0, c0 = time.perf_counter(), time.process_time()
        joints, conf = T.transfer_arrays(src, head, feet, lost, ks["upper"], ks["lower"], ann, edgels_of,
                                         method=method, distances=D, keyframes_per_frame=k)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        results[label] = (joints, conf)
        for name, mask in groups.items():
            med, p5, p10, cov = scores(joints, t2d, height, mask)
            log(f"{label:<12} {name:<18} {med:9.2f} {100 * p5:6.1f}% {100 * p10:7.1f}% {100 * cov:7.1f}%")
            if name in ("all", "well-represented", "other", "occluded (truth)"):
                figures[f"{label} {name}: median px / PCK@5% / PCK@10%"] = f"{med:.2f} / {100 * p5:.1f} / {100 * p10:.1f}"
        log(f"{'':<12} ({dt:.1f} s wall, {dc:.1f} s CPU for {n} frames)")

    # Confidence as a predictor of error (full method).
    joints, conf = results[f"full/{kpf}kf"]
    err = np.linalg.norm(joints - t2d, axis=2) / height[:, None]
    have = np.isfinite(err)
    for lo, hi in ((0, 0.3), (0.3, 0.6), (0.6, 0.8), (0.8, 1.01)):
        m = have & (conf >= lo) & (conf < hi)
        if m.any():
            log(f"confidence [{lo:.1f},{hi:.1f}): {m.sum():6d} joints, PCK@5% {100 * (err[m] <= 0.05).mean():5.1f}%, "
                  f"median {np.median(err[m]) * 100:.2f}% of height")

    # Proposals: each keyframe left out in turn, proposed from the others.
    hits, total = 0, 0
    for f in frames:
        rest = annotate_sim.simulate(truth, [g for g in frames if g != f], sigma_px=args.sigma)
        pj, pc = T.propose_arrays(int(f), src, head, feet, D["upper"], D["lower"], rest, edgels_of)
        e = np.linalg.norm(pj - t2d[f], axis=1)
        hits += int((np.where(np.isfinite(e), e, np.inf) <= 0.05 * height[f]).sum())
        total += J
    log(f"proposals (leave-one-keyframe-out, {len(frames)} keyframes): {100 * hits / total:.1f}% of joints "
          f"within 5% of height")
    figures["proposals within 5% of height (%)"] = 100 * hits / total

    if not args.no_timing:
        loops = args.loops
        big = LoopedFrames(src, loops)
        Dbig = {p: np.tile(D[p], (loops, loops)) for p in D}
        t0, c0 = time.perf_counter(), time.process_time()
        T.transfer_arrays(big, np.tile(head, (loops, 1)), np.tile(feet, (loops, 1, 1)), np.tile(lost, loops),
                          tile(ks["upper"], loops, n), tile(ks["lower"], loops, n), ann, edgels_of,
                          distances=Dbig, keyframes_per_frame=kpf)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        log(f"timing: {len(big)} frames {src.size[0]}x{src.size[1]}, transfer (full, {kpf} keyframes; edge elements "
              f"from the analysis, frames decoded here) {dt:.1f} s wall, {dc:.1f} s CPU "
              f"= {1e3 * dc / len(big):.1f} ms/frame CPU")
        figures[f"time for {len(big)} frames, wall / CPU (s)"] = f"{dt:.1f} / {dc:.1f}"
    return figures


if __name__ == "__main__":
    sys.exit(main())
