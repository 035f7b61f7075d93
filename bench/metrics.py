"""Time the scoring command's work: ``python -m bench.metrics [--scene out/scenes/cmu_002_07_300]``.

Prints a markdown table: evaluate() on the scene with a result made from its truth (should
score 0), and on the same truth tiled to a long sequence, with peak memory.
"""
from __future__ import annotations

import argparse

import numpy as np

from bench.common import load_scene, machine, markdown_table, peak_rss_mb, timed
import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import skeleton
from keypose.engine.evaluate import evaluate


def tiled(truth: dict, times: int) -> dict:
    """The scene's truth repeated ``times`` over along the frame axis (per-frame arrays only)."""
    n = truth["joints_cam"].shape[0]
    return {k: (np.concatenate([v] * times) if np.ndim(v) and np.shape(v)[0] == n and k != "joint_names" else v)
            for k, v in truth.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="out/scenes/cmu_002_07_300")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    scene = load_scene(args.scene)
    rows = []
    for times in (1, 30):
        truth = tiled(scene.truth, times)
        result = {"joint_names": np.array(skeleton.JOINT_NAMES), "joints_3d": truth["joints_cam"],
                  "joints_2d": truth["joints_2d"], "annotated_frames": np.array([0])}
        out, seconds = timed(evaluate, truth, result, repeat=args.repeat)
        rows.append({"frames": out["frames"], "evaluate s": seconds, "frames/s": out["frames"] / seconds,
                     "mpjpe mm": out["mpjpe_mm"], "peak RSS MB": peak_rss_mb()})
    print(f"machine: {machine()}; scene {scene.root}")
    print(markdown_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
