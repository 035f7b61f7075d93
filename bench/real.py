"""Benchmark on real footage: clean_and_jerk end to end against a hand annotation.

    .venv/bin/python -m bench.real [--out out/bench/real] [--video ../shared/data/real/clean_and_jerk.mp4]

Runs the batch (``--no-render``) with the committed keyframe annotation
``tests/data/clean_and_jerk.keyframes.json`` (set-up marks of the data set's
``clean_and_jerk.setup.json`` plus the 15 keyframes the analysis chose, all joints clicked by
hand) and scores the transferred 2D joints on the hand-clicked non-keyframes of
``tests/data/clean_and_jerk.heldout.json``: PCK at 10% and 5% of the person's height
(head centre to mid-ankles / 0.905, the set-up's convention) per frame, a joint the transfer
left missing counting as a miss.  Beside it, the baseline: each joint linearly interpolated in
time between the nearest annotated keyframes before and after (the nearest one held at the
ends).  Prints the figures, the keyframe share and the lost frames.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script: load the repository as the package keypose (bench/__init__)
    sys.path.insert(0, str(ROOT))

from keypose.engine.metrics import pck  # noqa: E402
from keypose.engine.skeleton import JOINT_NAMES  # noqa: E402

# ../shared beside the repository (a worktree sits one level deeper)
VIDEO = next((p / "shared" / "data" / "real" / "clean_and_jerk.mp4" for p in (ROOT.parent, ROOT.parent.parent)
              if (p / "shared" / "data" / "real" / "clean_and_jerk.mp4").exists()),
             ROOT.parent / "shared" / "data" / "real" / "clean_and_jerk.mp4")
KEYFRAMES = ROOT / "tests" / "data" / "clean_and_jerk.keyframes.json"
HELDOUT = ROOT / "tests" / "data" / "clean_and_jerk.heldout.json"
HEAD_TO_FEET = 0.905


def height(joints: np.ndarray) -> np.ndarray:
    """(F,) person's height in px from (F, 15, 2) joints."""
    head = joints[:, JOINT_NAMES.index("head")]
    ankles = joints[:, [JOINT_NAMES.index("r_ankle"), JOINT_NAMES.index("l_ankle")]].mean(axis=1)
    return np.linalg.norm(head - ankles, axis=1) / HEAD_TO_FEET


def interpolate(key_frames: np.ndarray, key_joints: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(F, 15, 2): every joint linearly interpolated over time between the keyframes."""
    order = np.argsort(key_frames)
    kf, kj = key_frames[order], key_joints[order]
    out = np.empty((len(frames), kj.shape[1], 2))
    for j in range(kj.shape[1]):
        for c in range(2):
            out[:, j, c] = np.interp(frames, kf, kj[:, j, c])
    return out


def score(pred: np.ndarray, truth: np.ndarray) -> dict:
    err = np.linalg.norm(pred - truth, axis=2)
    err = np.where(np.isfinite(err), err, np.inf)          # missing = miss
    H = height(truth)
    return {"pck10": pck(err, H, 0.10), "pck5": pck(err, H, 0.05),
            "median_px": float(np.median(err)), "height_px": float(np.median(H))}


def run(out: Path = None, video: Path = VIDEO, log=print, keyframes: str = "annotated") -> dict:
    """The batch on the clip with the committed annotation; ``keyframes`` as the batch's
    ``--keyframes``: "annotated" (default) scores the transfer from exactly the clicked
    keyframes, whatever a changed localisation would select now ("select" then stops with
    exit 5 naming the frames still to click)."""
    out = Path(out) if out is not None else ROOT / "out" / "bench" / "real"
    if not Path(video).exists():
        return {"skipped": f"{video} not found"}
    out.mkdir(parents=True, exist_ok=True)
    ann = out / "annotations.json"
    ann.write_text(KEYFRAMES.read_text())
    proc = subprocess.run([sys.executable, "-m", "addon.batch", "--video", str(video), "--out", str(out / "run"),
                           "--annotations", str(ann), "--no-render", "--overwrite", "--keyframes", keyframes],
                          cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"batch exit {proc.returncode}: {proc.stderr[-2000:]}")
    with np.load(out / "run" / "result.npz") as r:
        joints_2d = np.asarray(r["joints_2d"], float)
        kf_up = np.asarray(r["keyframes_upper"])
    held = json.loads(HELDOUT.read_text())
    frames = np.array(sorted(int(f) for f in held["frames"]))
    truth = np.array([held["frames"][str(f)] for f in frames], float)
    keys = json.loads(KEYFRAMES.read_text())["keyframes"]
    key_frames = np.array([k["frame"] for k in keys])
    key_joints = np.array([[k["joints"][j] for j in JOINT_NAMES] for k in keys], float)
    assert not np.isin(frames, key_frames).any(), "held-out frames must not be keyframes"
    interp = interpolate(key_frames, key_joints, frames)
    # Frames whose pose moves (not the still front-rack stance the keyframes already show).
    moving = np.array([min(np.abs(truth[i] - key_joints).max(axis=(1, 2))) > 1.0 for i in range(len(frames))])
    res = {"transfer": score(joints_2d[frames], truth),
           "interpolation": score(interp, truth),
           "transfer_moving": score(joints_2d[frames[moving]], truth[moving]),
           "interpolation_moving": score(interp[moving], truth[moving]), "moving_frames": frames[moving].tolist(),
           "keyframes": int(len(np.union1d(kf_up, key_frames))), "frames": int(len(joints_2d)),
           "heldout_frames": frames.tolist()}
    run_info = json.loads((out / "run" / "run.json").read_text())
    res["headline"] = run_info.get("headline", {})
    log(f"clean_and_jerk: {res['keyframes']} keyframes of {res['frames']} frames "
        f"({res['keyframes'] / res['frames']:.1%}); {len(frames)} hand-clicked non-keyframes, "
        f"person ~{res['transfer']['height_px']:.0f} px")
    for name in ("transfer", "interpolation", "transfer_moving", "interpolation_moving"):
        s = res[name]
        log(f"  {name:<14s} PCK@10% {s['pck10']:.3f}  PCK@5% {s['pck5']:.3f}  median {s['median_px']:.1f} px")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "out" / "bench" / "real"))
    p.add_argument("--video", default=str(VIDEO))
    a = p.parse_args(argv)
    if not Path(a.video).exists():
        print(f"error: {a.video}: not found (the real clips are in ../shared/data/real)", file=sys.stderr)
        return 2
    run(Path(a.out), Path(a.video))
    return 0


if __name__ == "__main__":
    sys.exit(main())
