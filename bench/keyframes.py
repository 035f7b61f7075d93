"""Benchmark of the keyframe stage (issue 3): quality against scene truth, and speed.

Run by hand, prints figures (no assertions)::

    nice .venv/bin/python -m bench.keyframes --scene out/scenes/cmu_002_07_300
    nice .venv/bin/python -m bench.keyframes --scene out/scenes/cmu_002_07_300 --localise truth --loop 6

Quality (on the scene as it is):
  (a) pose-representative keyframes: for each frame, is the truth 2D pose of its assigned
      keyframe (upper joints from the upper set, lower from the lower; both poses aligned by
      head and feet) closer than that of a random frame?  Share of frames, one seeded draw,
      and the exact expectation over all frames; median joint distance frame vs keyframe, px.
  (b) share of frames to annotate: |upper u lower keyframes| / N.
  Both with each part's own selection pooled (the default) and, as ``shared_*``, with one
  selection for both parts (``analyse(..., shared=True)``).
Speed (``--loop k``: the scene's frames looped k times, for timing only): per-frame feature
ms, the two N x N matrices in seconds (and at N/4, N/2 for the growth), keyframe selection,
end-to-end analyse, peak memory (max RSS).
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import LoopedFrames  # noqa: E402
import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import skeleton  # noqa: E402


def aligned_truth(joints_2d: np.ndarray, feet_2d: np.ndarray):
    """Truth joints in each frame's head/feet frame (head (0, 0), feet midpoint (0, 1)).

    Returns
    -------
    X : ndarray of shape (N, J, 2)
        Body units.
    d : ndarray of shape (N,)
        Head-to-feet distance, px (to turn body units back into pixels).
    """
    head = joints_2d[:, skeleton.JOINT_INDEX["head"]]
    u = feet_2d.mean(axis=1) - head
    d = np.linalg.norm(u, axis=1)
    c, s = u[:, 1] / d, u[:, 0] / d     # rotation taking u to +y
    rel = joints_2d - head[:, None]
    x = (c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1]) / d[:, None]
    y = (s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]) / d[:, None]
    return np.stack([x, y], axis=-1), d


def representativeness(joints_2d, feet_2d, keysets: dict, seed: int = 0) -> dict:
    """Figure (a): how well each frame's keyframe stands for its truth pose.

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
    feet_2d : ndarray of shape (N, 2, 2)
    keysets : dict
        ``{"upper": KeyframeSet, "lower": KeyframeSet}`` (``frames``, ``assign``).
    seed : int
        For the one random frame drawn per frame.

    Returns
    -------
    dict
        Per part and ``"both"``: ``beats_random`` (share of frames whose keyframe is closer
        than one random frame), ``beats_random_expected`` (probability over all frames),
        ``median_px`` (median mean-joint distance frame vs keyframe, px).
    """
    X, d = aligned_truth(np.asarray(joints_2d, float), np.asarray(feet_2d, float))
    N = len(X)
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, N - 1, N)
    rand = rand + (rand >= np.arange(N))  # a frame other than itself
    out = {}
    total = np.zeros((N, N))
    key_total = np.zeros(N)
    for part, joints in skeleton.BODY_PARTS.items():
        ks = keysets[part]
        P = X[:, joints]
        dist = np.linalg.norm(P[:, None] - P[None, :], axis=-1).mean(axis=-1)  # (N, N) body units
        key = np.asarray(ks.frames)[np.asarray(ks.assign)]
        dk = dist[np.arange(N), key]
        others = ~np.eye(N, dtype=bool)
        out[part] = {
            "beats_random": float(np.mean(dk < dist[np.arange(N), rand])),
            "beats_random_expected": float(((dist > dk[:, None]) & others).sum() / others.sum()),
            "median_px": float(np.median(dk * d)),
        }
        total += dist * len(joints)
        key_total += dk * len(joints)
    total /= skeleton.J
    key_total /= skeleton.J
    others = ~np.eye(N, dtype=bool)
    out["both"] = {"beats_random": float(np.mean(key_total < total[np.arange(N), rand])),
                   "beats_random_expected": float(((total > key_total[:, None]) & others).sum() / others.sum()),
                   "median_px": float(np.median(key_total * d))}
    return out


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _load(scene: Path):
    from keypose.engine.analyse import localisation_from_points
    from keypose.engine.annotate_sim import setup_marks
    from keypose.engine.frames import open_frames

    truth = dict(np.load(scene / "truth.npz"))
    src = open_frames(scene / "main", fps=float(truth["fps"]))
    truth_loc = localisation_from_points(truth["joints_2d"][:, 0], truth["feet_2d"], src.size)
    return truth, src, setup_marks(truth, 0), truth_loc


def quality(scene, localise: str = "engine", alpha: float = 0.95, log=print) -> dict:
    """Figures (a) and (b) on one scene; flat dict."""
    from keypose.engine.analyse import analyse

    scene = Path(scene)
    truth, src, setup, truth_loc = _load(scene)
    N = len(src)
    log(f"scene {scene}: {N} frames {src.size[0]}x{src.size[1]} at {src.fps:g} fps, localisation: {localise}")
    given = truth_loc if localise == "truth" else None
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        a = analyse(src, setup, cache_dir=tmp, alpha=alpha, localisation=given)
        t_run = time.perf_counter() - t0
        t0 = time.perf_counter()
        analyse(src, setup, cache_dir=tmp, alpha=alpha, localisation=given)
        t_again = time.perf_counter() - t0
        # The other selection mode, on the same cached features: one keyframe set for both parts.
        s = analyse(src, setup, cache_dir=tmp, alpha=alpha, shared=True, localisation=given, pictures=False)
    rep = representativeness(truth["joints_2d"], truth["feet_2d"], {"upper": a.upper, "lower": a.lower})
    log(f"analyse: {t_run:.1f} s, unchanged second run {t_again * 1e3:.0f} ms; T = {a.upper.T}, "
        f"beta upper {a.beta['upper']:.4f} lower {a.beta['lower']:.4f}")
    log(f"warnings: {a.warnings}")
    fig = {"frames": N, "localisation": localise, "analyse_s": t_run, "cached_rerun_ms": 1e3 * t_again}
    for part in ("upper", "lower"):
        ks = a.keyframes(part)
        r = rep[part]
        log(f"  {part}: own K = {len(ks.own_frames)} {list(ks.own_frames)} of {len(ks.frames)}; "
            f"W {ks.well.mean():.1%} J {ks.interp.mean():.1%}; "
            f"(a) beats random {r['beats_random']:.1%} (expected {r['beats_random_expected']:.1%}), "
            f"median {r['median_px']:.1f} px")
        fig.update({f"K_{part}": len(ks.own_frames), f"beats_random_{part}": r["beats_random"],
                    f"median_px_{part}": r["median_px"]})
    r = rep["both"]
    log(f"  all joints: beats random {r['beats_random']:.1%} (expected {r['beats_random_expected']:.1%}), "
        f"median frame-keyframe distance {r['median_px']:.1f} px "
        f"(person ~{np.median(truth['height_px']):.0f} px tall)")
    log(f"(b) frames to annotate: {len(a.keyframe_frames())} of {N} = {a.annotation_share():.2%}")
    fig.update({"beats_random": r["beats_random"], "beats_random_expected": r["beats_random_expected"],
                "median_px": r["median_px"], "annotated_share": a.annotation_share(),
                "flagged": len(a.flagged())})
    r = representativeness(truth["joints_2d"], truth["feet_2d"], {"upper": s.upper, "lower": s.lower})["both"]
    log(f"shared keyframes: {len(s.keyframe_frames())} frames = {s.annotation_share():.2%}, "
        f"beats random {r['beats_random']:.1%} (expected {r['beats_random_expected']:.1%})")
    fig.update({"shared_K": len(s.keyframe_frames()), "shared_annotated_share": s.annotation_share(),
                "shared_beats_random": r["beats_random"], "shared_beats_random_expected": r["beats_random_expected"]})
    return fig


def speed(scene, loop: int = 1, alpha: float = 0.95, log=print) -> dict:
    """Per-frame feature ms, matrix seconds (and growth), selection, end-to-end, memory."""
    from keypose.engine.analyse import analyse, localisation_from_points
    from keypose.engine.distance import combine, directed_sums, smooth
    from keypose.engine.edgels import EdgelSet, extract_edgels
    from keypose.engine.keyframes import choose_beta, select_keyframes
    from keypose.engine.regions import learn_regions

    truth, src, setup, _ = _load(Path(scene))
    N = len(src)
    source = LoopedFrames(src, loop) if loop > 1 else src
    n = len(source)
    log(f"speed on {n} frames ({N} looped {loop}x), truth localisation:")
    loc = localisation_from_points(np.tile(truth["joints_2d"][:, 0], (loop, 1)),
                                   np.tile(truth["feet_2d"], (loop, 1, 1)), src.size)
    regions = learn_regions(src.read(setup["frame"]), setup)
    t_dec = t_feat = 0.0
    frames = []
    for i in range(n):
        t0 = time.perf_counter()
        img = source.read(i)
        t1 = time.perf_counter()
        frames.append(extract_edgels(img, regions, loc.head[i], loc.feet[i]))
        t_feat += time.perf_counter() - t1
        t_dec += t1 - t0
    es = EdgelSet.pack(frames)
    fig = {"speed_frames": n, "feature_ms_per_frame": 1e3 * t_feat / n, "decode_ms_per_frame": 1e3 * t_dec / n,
           "edgels_per_frame": float(es.counts().mean())}
    log(f"  features: {fig['feature_ms_per_frame']:.2f} ms/frame (+ PNG decode {fig['decode_ms_per_frame']:.2f} "
        f"ms/frame), {fig['edgels_per_frame']:.0f} edge elements/frame")
    for m in sorted({max(2, n // 4), max(2, n // 2), n}):
        sub = EdgelSet.pack([es[i] for i in range(m)])
        t0 = time.perf_counter()
        count, total, cnt = directed_sums(sub, regions.n_regions)
        mats = [combine(count[p], total[p], cnt[p]) for p in range(2)]
        del count, total
        t1 = time.perf_counter()
        Ds = [smooth(C, choose_beta(C, fps=src.fps)) for _, _, C in mats]
        t2 = time.perf_counter()
        log(f"  N = {m}: A, B, C both parts {t1 - t0:.2f} s; D both parts {t2 - t1:.2f} s")
        fig[f"matrices_s_N{m}"] = t2 - t0
    t0 = time.perf_counter()
    for D in Ds:
        select_keyframes(D, alpha=alpha, fps=src.fps)
    fig["selection_s"] = time.perf_counter() - t0
    log(f"  keyframe selection, both parts, N = {n}: {fig['selection_s']:.2f} s")
    del mats, Ds
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        a = analyse(source, setup, cache_dir=tmp, alpha=alpha, localisation=loc)
        fig["analyse_truth_loc_s"] = time.perf_counter() - t0
    log(f"  analyse end-to-end (truth localisation; decode, features, matrices, keyframes, pictures): "
        f"{fig['analyse_truth_loc_s']:.1f} s, {len(a.keyframe_frames())} keyframes")
    fig["peak_rss_mb"] = _maxrss_mb()
    log(f"  peak memory (max RSS of this process): {fig['peak_rss_mb']:.0f} MB")
    per = 4 * 18000 ** 2 / 2 ** 30
    log(f"  at N = 18000 one N x N float32 matrix is {per:.2f} GiB: A, B, C, D x 2 parts = {8 * per:.1f} GiB "
        f"on disk (memory-mapped on load), plus {4 * per:.1f} GiB of directed sums while computing")
    return fig


def run(scene=None) -> dict:
    """Figures for ``bench.run``: quality with the engine's localisation and speed, on one scene."""
    scene = Path(scene) if scene is not None else ROOT / "out" / "scenes" / "cmu_002_07_300"
    quiet = lambda *a, **k: None  # noqa: E731
    return {**quality(scene, "engine", log=quiet), **speed(scene, 1, log=quiet)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="out/scenes/cmu_002_07_300")
    ap.add_argument("--localise", choices=("engine", "truth"), default="engine",
                    help="head/feet from engine.localise (default) or from the truth")
    ap.add_argument("--loop", type=int, default=0, help="also time on the frames looped this many times")
    ap.add_argument("--alpha", type=float, default=0.95)
    args = ap.parse_args(argv)
    quality(args.scene, args.localise, args.alpha)
    if args.loop:
        speed(args.scene, args.loop, args.alpha)
    return 0


if __name__ == "__main__":
    sys.exit(main())
