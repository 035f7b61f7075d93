"""What storing the features matrices in float16 would change: keyframes and assignments.

``python -m bench.cache_precision --cache OUT/cache [--alpha 0.95]`` takes every features set of
an analysis cache (C of both parts, float32 as stored today), rounds C to float16 (half the
disk: 2 bytes per pair instead of 4), and runs the same selection on both (beta from C, D from
C and beta, per-part greedy selection, pooled, frames assigned by C), printing how many
keyframes differ and how many frames change their keyframe.  A prototype for issue 17 item 7;
it reads the cache and writes nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from keypose.engine.distance import PARTS, smooth
from keypose.engine.keyframes import choose_beta, pool_keyframes, scaled_T, select_keyframes


def selection(C: dict, valid, fps: float, alpha: float) -> dict:
    T = scaled_T(fps, None)
    betas = {p: choose_beta(C[p], fps=fps) for p in PARTS}
    D = {p: smooth(C[p], betas[p]) for p in PARTS}
    sets = {p: select_keyframes(D[p], alpha=alpha, T=T, beta=betas[p], valid=valid) for p in PARTS}
    return pool_keyframes(sets, D, assign_by=C, valid=valid)


def compare(cache: Path, fkey: str, fps: float, alpha: float) -> dict:
    with np.load(cache / f"features-{fkey}.npz") as z:
        valid = z["flags"] == 0
    C = {p: np.asarray(np.load(cache / f"matrix-{fkey}-{p}-C.npy"), np.float32) for p in PARTS}
    half = {p: C[p].astype(np.float16).astype(np.float32) for p in PARTS}
    a, b = selection(C, valid, fps, alpha), selection(half, valid, fps, alpha)
    out = {"frames": int(len(valid)), "max_rel_error_C": float(max(
        np.nanmax(np.abs(half[p] - C[p]) / np.maximum(np.abs(C[p]), 1e-12)) for p in PARTS))}
    for p in PARTS:
        fa, fb = a[p].frames, b[p].frames
        out[p] = {"keyframes": int(len(fa)), "keyframes_float16": int(len(fb)),
                  "keyframes_differing": int(len(set(fa.tolist()) ^ set(fb.tolist()))),
                  "frames_reassigned": int((fa[a[p].assign] != fb[b[p].assign]).sum())}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, help="an analysis cache (default: the bench's long_1800 run)")
    ap.add_argument("--alpha", type=float, default=0.95)
    args = ap.parse_args(argv)
    if args.cache is None:       # as a stage of make bench: the long sequence's analysis
        args.cache = Path(__file__).resolve().parents[1] / "out" / "bench" / "runs" / "long_1800" / "cache"
        if not args.cache.is_dir():
            print(f"no analysis cache at {args.cache} (run the whole-method bench first, or pass --cache)")
            return 0
    for meta in sorted(args.cache.glob("analysis-*.json")):
        info = json.loads(meta.read_text())
        print(json.dumps(compare(args.cache, info["features"], float(info["fps"]), args.alpha), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
