"""Benchmark of the 3D stage (issue 4): lifting, slerp interpolation, refinement.

Runs by hand, prints figures (no assertions)::

    nice .venv/bin/python bench/reconstruct.py [--truth out/scenes/cmu_002_07_300/truth.npz]
    nice .venv/bin/python bench/reconstruct.py --run OUT --truth out/scenes/small/truth.npz

The 2D joints of every frame come from the scene's truth (plus noise), standing in for the 2D
transfer stage; keyframes are chosen by :func:`engine.keyframes.select_keyframes` on a distance
matrix of truth 2D poses aligned by head and feet (standing in for the edge-element distances);
annotations come from the simulated annotator on those keyframes.

Cases:
  oracle     truth 2D on every frame, every frame a keyframe with correct flags, truth limb
             lengths: only orthographic-vs-perspective error is left.
  noisy      truth 2D + 2 px noise on every frame, simulated annotator (2 px, flags) on the
             keyframes only; limb lengths (--lengths) estimated from the 2D ("footage"), the
             anthropometric "table", or the scene's "truth".
  outliers   as noisy, with 10% of frames' 2D joints replaced by random image positions.
  speed      the 300 frames looped 6x (1800 frames): lift + interpolation + refinement.

Layout: main() is the benchmark's protocol, read top to bottom beside BENCHMARKS.md; not library code.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT_DIR))

import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import annotate_sim, keyframes as kf, metrics  # noqa: E402
from keypose.engine.annotations import Annotations  # noqa: E402
from keypose.engine.limb_lengths import estimate_from_2d  # noqa: E402
from keypose.engine.reconstruct import reconstruct  # noqa: E402
from keypose.engine.skeleton import (J, JOINT_INDEX, LINK_NAMES, LOWER_BODY, ROOT, UPPER_BODY,  # noqa: E402
                             bone_lengths, default_limb_lengths)


def pose_distance(x2, joints):
    """(N, N) float32 mean joint distance of 2D poses aligned by head and feet."""
    head = x2[:, JOINT_INDEX["head"]]
    feet = 0.5 * (x2[:, JOINT_INDEX["l_ankle"]] + x2[:, JOINT_INDEX["r_ankle"]])
    size = np.linalg.norm(head - feet, axis=-1)[:, None, None]
    p = ((x2 - feet[:, None]) / size)[:, joints].astype(np.float32)
    d = np.zeros((len(p), len(p)), np.float32)
    for j in range(p.shape[1]):
        diff = p[:, None, j] - p[None, :, j]
        d += np.sqrt((diff ** 2).sum(-1))
    return d / p.shape[1]


def keyframe_sets(x2, fps):
    up = np.union1d(UPPER_BODY, [ROOT])
    return {"upper": kf.select_keyframes(pose_distance(x2, up), fps=fps),
            "lower": kf.select_keyframes(pose_distance(x2, LOWER_BODY), fps=fps)}


def evaluate(res, truth_cam, key="joints_3d"):
    pred = res[key]
    pa = np.nanmean(metrics.pa_mpjpe(pred, truth_cam))
    g = metrics.global_scale(pred, truth_cam)
    seq = np.nanmean(metrics.mpjpe_scaled(pred, truth_cam, g))
    acc = np.nanmean(metrics.acceleration_error(g * metrics.root_relative(pred),
                                                metrics.root_relative(truth_cam))) * 1000.0
    cv = metrics.bone_length_cv(pred).max() * 100.0
    return pa, seq, acc, cv


def line(name, res, truth_cam, seconds=None):
    pa, seq, acc, cv = evaluate(res, truth_cam)
    pa0, seq0, acc0, _ = evaluate(res, truth_cam, "initial_joints_3d")
    st = np.bincount(res["status"], minlength=5)
    t = f" {seconds:6.2f} s" if seconds is not None else ""
    print(f"{name:<22s} PA-MPJPE {pa:6.1f} mm  seq-MPJPE {seq:6.1f} mm  accel {acc:5.1f} mm/f^2  "
          f"bone CV max {cv:.4f}%{t}   [initial: PA {pa0:6.1f} seq {seq0:6.1f} accel {acc0:5.1f}]  "
          f"status {st.tolist()}")
    return pa


def propagated_clicks(truth_2d, ann, keysets):
    """(N, J, 2) a perfect transfer: every frame's true 2D plus the click errors of the keyframe
    it is assigned to (per body part), which any transfer of clicked joints carries along."""
    frames = np.asarray(ann.frames)
    row = {int(f): i for i, f in enumerate(frames)}
    clicks = np.asarray(ann.joints) - truth_2d[frames]
    x = truth_2d.copy()
    for part, ids in (("upper", UPPER_BODY), ("lower", LOWER_BODY)):
        ks = keysets[part]
        rows = np.array([row[int(f)] for f in np.asarray(ks.frames)[np.asarray(ks.assign)]])
        x[:, ids] += clicks[rows][:, ids]
    return x


def from_run(run_dir, truth_path, lengths_list, seed=0, lift="taylor"):
    """Re-run the 3D stage on a batch run's own inputs (its transfer 2D, keyframes, annotations)
    and on controlled substitutes, to see which input limits the refinement: the truth's 2D
    with independent noise, and a perfect transfer that carries the keyframes' click errors."""
    from keypose.engine import annotations as annotations_io
    run = Path(run_dir)
    res0 = dict(np.load(run / "result.npz"))
    truth = dict(np.load(truth_path))
    cam, fps = truth["joints_cam"], float(truth["fps"])
    ann = annotations_io.load(run / "annotations.json")
    up, lo = res0["keyframes_upper"], res0["keyframes_lower"]
    ks = None
    for f in sorted((run / "cache").glob("keyframes-*.npz")):
        z = np.load(f)
        if np.array_equal(z["upper_frames"], up) and np.array_equal(z["lower_frames"], lo):
            ks = {p: kf.from_arrays(z, p + "_") for p in ("upper", "lower")}
    if ks is None:
        raise SystemExit(f"{run}: no cached keyframe sets matching the result")
    x2, conf = res0["joints_2d"], res0["confidence"]
    err2d = np.linalg.norm(x2 - truth["joints_2d"], axis=-1)
    print(f"run {run}: {len(x2)} frames, transfer 2D error mean {np.nanmean(err2d):.2f} px "
          f"(median {np.nanmedian(err2d):.2f}, 95% {np.nanpercentile(err2d, 95):.2f}), "
          f"person ~{np.median(truth['height_px']):.0f} px")
    flags = annotate_sim.depth_flags(cam)
    frames = np.asarray(ann.frames)
    wrong = (np.asarray(ann.depth) != flags[frames]).mean() * 100
    print(f"annotated frames {len(frames)}; their depth flags differ from the truth's on {wrong:.1f}% of links")
    rng = np.random.default_rng(seed)
    sigma = annotate_sim.noise_scale(truth["width"], truth["height"], 2.0)
    truth_lengths = bone_lengths(cam).mean(0)
    inputs = {"transfer2D": (x2, conf),
              "truth2D+2px": (truth["joints_2d"] + rng.normal(scale=sigma, size=x2.shape), np.ones_like(conf)),
              "perfect-transfer": (propagated_clicks(truth["joints_2d"], ann, ks), np.ones_like(conf))}
    for label, (xx, cc) in inputs.items():
        for lengths in lengths_list:
            choice = truth_lengths if lengths == "truth" else lengths
            for solver in ("none", "paper", "lsq"):
                res = reconstruct(xx, cc, ks, ann, solver=solver, fps=fps, lift=lift, lengths=choice)
                pa = line(f"{label}/{lengths}/{solver}", res, cam)
                if solver != "none":
                    pa0 = evaluate(res, cam, "initial_joints_3d")[0]
                    print(f"{'':22s} refined / interpolated = {pa / pa0:.3f}")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--truth", default=str(ROOT_DIR / "out/scenes/cmu_002_07_300/truth.npz"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--lift", default="taylor", choices=["taylor", "map"],
                    help="key poses: Taylor's rule or the MAP lift under the pose prior (engine.reconstruct)")
    ap.add_argument("--lengths", nargs="+", default=["footage", "table", "truth"],
                    choices=["footage", "table", "truth"],
                    help="limb lengths of the noisy cases (engine.reconstruct lengths=; 'truth' = the "
                         "scene's mean bone lengths); the first is used for the outlier, gap and speed cases")
    ap.add_argument("--run", help="a batch run's output folder (result.npz, annotations.json, cache/): "
                                   "re-run the 3D stage on its transfer 2D (with --truth its scene's truth.npz)")
    args = ap.parse_args(argv)
    if args.run:
        return from_run(args.run, args.truth, args.lengths, args.seed, args.lift)
    truth = dict(np.load(args.truth))
    fps = float(truth["fps"])
    x2 = truth["joints_2d"]
    cam = truth["joints_cam"]
    n = len(x2)
    rng = np.random.default_rng(args.seed)
    sigma = annotate_sim.noise_scale(truth["width"], truth["height"], 2.0)
    print(f"scene {args.truth}: {n} frames at {fps:g} fps, person ~{np.median(truth['height_px']):.0f} px tall, "
          f"2D noise {sigma:.2f} px")

    # Oracle ceiling.
    every = kf.KeyframeSet(frames=np.arange(n), assign=np.arange(n), well=np.ones(n, bool),
                           interp=np.zeros(n, bool), beta=1.0, cost=0.0, T=kf.scaled_T(fps))
    ann = Annotations(image_size=(int(truth["width"]), int(truth["height"])))
    flags = annotate_sim.depth_flags(cam)
    for f in range(n):
        ann.set_keyframe(f, x2[f], flags[f])
    ann.limb_lengths = bone_lengths(cam).mean(0)
    conf = np.ones((n, J))
    for solver in ("none", "lsq"):
        res = reconstruct(x2, conf, {"upper": every, "lower": every}, ann, solver=solver, fps=fps,
                          click_noise=0.0)
        line(f"oracle/{solver}", res, cam)

    # Noisy 2D, keyframes from the greedy selection, simulated annotator.
    noisy = x2 + rng.normal(scale=sigma, size=x2.shape)
    ks = keyframe_sets(x2, fps)
    frames = np.union1d(ks["upper"].frames, ks["lower"].frames)
    ann = annotate_sim.simulate(truth, frames, sigma_px=2.0, seed=args.seed)
    print(f"keyframes: upper {len(ks['upper'].frames)}, lower {len(ks['lower'].frames)}, "
          f"annotated {len(frames)} ({100 * len(frames) / n:.1f}% of frames); T = {ks['upper'].T}")
    clean = {}
    truth_lengths = bone_lengths(cam).mean(0)
    est, info = estimate_from_2d(noisy, conf, fps)
    g = np.exp(np.median(np.log(est / truth_lengths)))
    print("footage lengths vs truth (common scale removed), per link: " + ", ".join(
        f"{n.split('-')[1]} {100 * (e / (g * t) - 1):+.0f}%" for n, e, t in zip(LINK_NAMES, est, truth_lengths)))
    print("table   lengths vs truth (common scale removed), per link: " + ", ".join(
        f"{n.split('-')[1]} {100 * (e / (gt * t) - 1):+.0f}%" for gt in
        [np.exp(np.median(np.log(default_limb_lengths() / truth_lengths)))]
        for n, e, t in zip(LINK_NAMES, default_limb_lengths(), truth_lengths)))
    for lengths in args.lengths:
        choice = truth_lengths if lengths == "truth" else lengths
        for solver in ("none", "paper", "lsq"):
            t0 = time.perf_counter()
            res = reconstruct(noisy, conf, ks, ann, solver=solver, fps=fps, lift=args.lift, lengths=choice)
            pa = line(f"noisy/{lengths}/{solver}", res, cam, time.perf_counter() - t0)
            if lengths == args.lengths[0]:
                clean[solver] = pa

    # Gross outliers on 10% of frames.
    bad = rng.choice(n, size=n // 10, replace=False)
    corrupt = noisy.copy()
    corrupt[bad] = rng.uniform([0, 0], [truth["width"], truth["height"]], size=(len(bad), J, 2))
    for solver in ("paper", "lsq"):
        t0 = time.perf_counter()
        res = reconstruct(corrupt, conf, ks, ann, solver=solver, fps=fps, lift=args.lift, lengths=args.lengths[0])
        pa = line(f"outliers10%/{args.lengths[0]}/{solver}", res, cam, time.perf_counter() - t0)
        caught = res["outlier"][bad].mean() * 100
        false = res["outlier"][np.setdiff1d(np.arange(n), bad)].mean() * 100
        print(f"{'':22s} PA rise over clean {100 * (pa / clean[solver] - 1):+.1f}%  "
              f"corrupted joints flagged {caught:.1f}%, clean joints flagged {false:.2f}%")

    # Missing 2D: a 1 s gap of no 2D at all falls back to the smooth interpolation.
    gap_conf = conf.copy()
    g0 = n // 2
    gap_conf[g0:g0 + int(fps)] = 0.0
    res = reconstruct(noisy, gap_conf, ks, ann, solver="lsq", fps=fps, lift=args.lift, lengths=args.lengths[0])
    line("gap1s/lsq", res, cam)
    sl = slice(g0, g0 + int(fps))
    print(f"{'':22s} in the gap: PA {np.nanmean(metrics.pa_mpjpe(res['joints_3d'][sl], cam[sl])):.1f} mm, "
          f"smooth estimate there {np.nanmean(metrics.pa_mpjpe(res['initial_joints_3d'][sl], cam[sl])):.1f} mm")

    if args.skip_speed:
        return 0
    # Speed: 1800 frames (the clip looped 6x, mirrored so the loop is continuous).
    loop = np.concatenate([noisy, noisy[::-1]] * 3)
    reps = len(loop) // n
    def tile(ks1):
        frames_ = np.concatenate([ks1.frames, (2 * n - 1 - ks1.frames)[::-1]])
        assign_ = np.concatenate([ks1.assign, len(ks1.frames) * 2 - 1 - ks1.assign[::-1]])
        frames_ = np.concatenate([frames_ + 2 * n * i for i in range(reps // 2)])
        assign_ = np.concatenate([assign_ + 2 * len(ks1.frames) * i for i in range(reps // 2)])
        well = np.concatenate([ks1.well, ks1.well[::-1]] * (reps // 2))
        interp = np.concatenate([ks1.interp, ks1.interp[::-1]] * (reps // 2))
        return kf.KeyframeSet(frames=frames_, assign=assign_, well=well, interp=interp,
                              beta=ks1.beta, cost=0.0, T=ks1.T)
    ks6 = {p: tile(ks[p]) for p in ks}
    ann6 = Annotations(image_size=ann.image_size)
    for f in np.union1d(ks6["upper"].frames, ks6["lower"].frames):
        src = f % (2 * n)
        src = src if src < n else 2 * n - 1 - src
        k = ann.index_of(int(src))
        ann6.set_keyframe(int(f), ann.joints[k], ann.depth[k])
    import os
    for solver in ("paper", "lsq"):
        t0, c0 = time.perf_counter(), time.process_time()
        reconstruct(loop, np.ones((len(loop), J)), ks6, ann6, solver=solver, fps=fps, lift=args.lift, lengths=args.lengths[0])
        print(f"speed/{solver}: {len(loop)} frames in {time.perf_counter() - t0:.2f} s wall, "
              f"{time.process_time() - c0:.2f} s CPU (lift + interpolation + refinement + link rotations; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
