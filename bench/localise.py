"""Benchmark of subject localisation: speed per frame and accuracy against scene truth.

Usage::

    python -m bench.localise [SCENE_DIR ...] [--loop 6] [--setup-frame 0]

For each scene (default ``out/scenes/cmu_002_07_300``): the share of frames whose head and
each foot are within 5% of the person's height (``height_px``) of the truth, median
errors, lost frames, and the time per frame split into decoding, candidate detection and
the trellis.  ``--loop K`` also times the clip played K times over (1800 frames from a
300-frame clip) for the whole-stage figure; only speed is reported for that run.
Set-up marks come from the simulated annotator (``engine.annotate_sim.setup_marks``).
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

import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import localise as L  # noqa: E402
from keypose.engine.annotate_sim import setup_marks  # noqa: E402
from bench.common import LoopedFrames  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402

DEFAULT_SCENE = ROOT / "out" / "scenes" / "cmu_002_07_300"


def accuracy(loc, truth, n):
    H = truth["height_px"][:n]
    e_head = np.linalg.norm(loc.head - truth["joints_2d"][:n, 0], axis=1) / H
    e_feet = np.linalg.norm(loc.feet - truth["feet_2d"][:n], axis=2) / H[:, None]
    return e_head, e_feet


def run(scene=None, setup_frame: int = 0, loop: int = 1, log=print) -> dict:
    """Figures of one scene (default ``out/scenes/cmu_002_07_300``); printed through ``log``."""
    scene = Path(scene) if scene is not None else DEFAULT_SCENE
    truth = dict(np.load(scene / "truth.npz"))
    src = open_frames(scene / "main", fps=float(truth["fps"]))
    n = len(src)
    setup = setup_marks(truth, setup_frame)
    log(f"\n== {scene}  ({n} frames, {src.size[0]}x{src.size[1]}, person ~{np.median(truth['height_px']):.0f} px)")

    t0, c0 = time.perf_counter(), time.process_time()
    images = [img for _, img in src]  # decoding apart, so detection is timed on its own
    t_decode, c_decode = time.perf_counter() - t0, time.process_time() - c0
    model = L.learn_head_feet(images[setup_frame], setup)
    follow = L._Follower(model, src.fps, src.size)
    cands, windowed = [], 0
    t0, c0 = time.perf_counter(), time.process_time()
    for img in images:
        hw, fw = follow.windows()
        windowed += hw is not None
        c = L.detect_candidates(img, model, follow.scale, head_window=hw, feet_window=fw)
        follow.update(c)
        cands.append(c)
    t_detect, c_detect = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    loc = L.track(cands, setup, src.fps, src.size)
    t_track, c_track = time.perf_counter() - t0, time.process_time() - c0
    del images

    e_head, e_feet = accuracy(loc, truth, n)
    ok = (e_head < 0.05) & (e_feet.max(axis=1) < 0.05)
    # Left/right ignored (the distance matrices align on the feet's midpoint), and the feet
    # scored only where the truth sees the ankle (a hidden foot is filled in, not found).
    _, e_swap = accuracy(type(loc)(**{**loc.arrays(), "feet": loc.feet[:, ::-1]}), truth, n)
    unordered = np.minimum(e_feet.max(axis=1), e_swap.max(axis=1)) < 0.05
    names = list(truth["joint_names"])
    seen = truth["visible"][:n][:, [names.index("l_ankle"), names.index("r_ankle")]].astype(bool)
    fig = {"frames": n, "size": f"{src.size[0]}x{src.size[1]}",
           "head within 5% H": float(np.mean(e_head < 0.05)),
           "left foot within 5% H": float(np.mean(e_feet[:, 0] < 0.05)),
           "right foot within 5% H": float(np.mean(e_feet[:, 1] < 0.05)),
           "all three within 5% H": float(ok.mean()),
           "feet within 5% H, left/right ignored": float(unordered.mean()),
           "same, frames with both ankles visible": float(unordered[seen.all(axis=1)].mean()),
           "visible feet within 5% H": float((e_feet[seen] < 0.05).mean()),
           "median head error / H": float(np.median(e_head)),
           "median foot error / H": float(np.median(e_feet)),
           "lost frames": int(loc.lost.sum()),
           "hidden-foot frames": int(loc.feet_lost.any(axis=1).sum()),
           "ms/frame decode (cpu)": 1000 * c_decode / n,
           "ms/frame detect (cpu)": 1000 * c_detect / n,
           "ms/frame detect (wall)": 1000 * t_detect / n,
           "ms/frame track (cpu)": 1000 * c_track / n,
           "windowed share": windowed / n}
    log(f"within 5% of height: head {fig['head within 5% H']:.3f}  left foot {fig['left foot within 5% H']:.3f}"
        f"  right foot {fig['right foot within 5% H']:.3f}  all three {ok.mean():.3f};  feet with"
        f" left/right ignored {unordered.mean():.3f};  visible feet {fig['visible feet within 5% H']:.3f}")
    log(f"median error / height: head {np.median(e_head):.4f}  feet {np.median(e_feet):.4f};"
        f"  95th pct head {np.percentile(e_head, 95):.4f}  feet {np.percentile(e_feet, 95):.4f}")
    log(f"lost frames {fig['lost frames']}, hidden-foot frames {fig['hidden-foot frames']},"
        f" median confidence {np.median(loc.confidence):.2f}; scale / truth height "
        f"{np.percentile(loc.scale / truth['height_px'][:n], [5, 50, 95]).round(2)}")
    log(f"ms per frame (cpu): decode {fig['ms/frame decode (cpu)']:.2f}  detect {fig['ms/frame detect (cpu)']:.2f}"
        f" (wall {fig['ms/frame detect (wall)']:.2f}; {windowed}/{n} windowed)  track {fig['ms/frame track (cpu)']:.2f}")

    if loop > 1:
        long = LoopedFrames(src, loop)
        t0, c0 = time.perf_counter(), time.process_time()
        L.localise(long, setup)
        t, c = time.perf_counter() - t0, time.process_time() - c0
        fig.update({"long frames": len(long), "long wall s": t, "long cpu s": c})
        log(f"whole stage on {len(long)} frames (clip x{loop}, PNG decoding included): wall {t:.1f} s,"
            f" cpu {c:.1f} s = {1000 * c / len(long):.2f} ms per frame")
    return fig


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="*", type=Path, default=[DEFAULT_SCENE])
    ap.add_argument("--setup-frame", type=int, default=0)
    ap.add_argument("--loop", type=int, default=1)
    args = ap.parse_args(argv)
    for scene in args.scenes:
        run(scene, args.setup_frame, args.loop)


if __name__ == "__main__":
    main()
