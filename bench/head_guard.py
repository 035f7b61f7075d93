"""The head tracker against hand-clicked heads on real footage: clean_and_jerk's 24 clicked frames.

    .venv/bin/python -m bench.head_guard [--guard] [--video ../shared/data/real/clean_and_jerk.mp4] [--save FILE]

Localises the clip with the set-up marks of ``tests/data/clean_and_jerk.keyframes.json``
(:func:`engine.localise.localise`, the person gate included) and scores the head against the
head joint clicked by hand on the 15 keyframes of that file and the 9 frames of
``tests/data/clean_and_jerk.heldout.json``: the error in px and as a share of the clicked
height, the frames within 10% of the height, the lost frames, and the largest frame-to-frame
head jumps (a jump onto a limb or a plate shows as a step of many sigma).  ``--guard`` turns
the torso guard on (:data:`engine.localise.support.ENABLED`, off by default).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench  # noqa: E402,F401
from bench import real  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402
from keypose.engine.localise import localise  # noqa: E402
from keypose.engine.skeleton import JOINT_NAMES  # noqa: E402


def clicked_heads():
    """(frames (F,), heads (F, 2), heights (F,)) of every hand-clicked frame."""
    k = json.loads(real.KEYFRAMES.read_text())
    h = json.loads(real.HELDOUT.read_text())
    frames, joints = [], []
    for kf in k["keyframes"]:
        frames.append(int(kf["frame"]))
        joints.append([kf["joints"][n] for n in JOINT_NAMES])
    for f, j in h["frames"].items():
        frames.append(int(f))
        joints.append(j)
    frames, joints = np.array(frames), np.array(joints, float)
    order = np.argsort(frames)
    return frames[order], joints[order, JOINT_NAMES.index("head")], real.height(joints[order])


def run(video=None, log=print) -> dict:
    """The head's figures on clean_and_jerk's clicked frames (what ``make bench`` tabulates)."""
    return measure(video, log)[0]


def measure(video=None, log=print) -> tuple:
    """``(figures, localisation)`` of the head on the clicked frames."""
    video = Path(video) if video is not None else real.VIDEO
    setup = json.loads(real.KEYFRAMES.read_text())["setup"]
    loc = localise(open_frames(video), setup)
    frames, heads, H = clicked_heads()
    err = np.linalg.norm(loc.head[frames] - heads, axis=1)
    step = np.linalg.norm(np.diff(loc.head, axis=0), axis=1)
    worst = np.argsort(-step)[:5]
    fig = {"frames": len(loc.head), "clicked frames": len(frames),
           "head within 10% H": float(np.mean(err < 0.1 * H)),
           "head within 5% H": float(np.mean(err < 0.05 * H)),
           "median head error (px)": float(np.median(err)),
           "head frames lost": int(loc.head_lost.sum()), "lost frames": int(loc.lost.sum()),
           "largest head steps (px)": ", ".join(f"{step[i]:.0f} at {i + 1}" for i in worst)}
    for f, e, h in zip(frames, err, H):
        log(f"  frame {f:3d}: head error {e:5.1f} px ({e / h:.2f} H)")
    for k, v in fig.items():
        log(f"{k}: {v}")
    return fig, loc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.head_guard", description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", default=None)
    ap.add_argument("--save", default=None, help="write the localisation's head track (.npy)")
    ap.add_argument("--guard", action="store_true", help="the head guard on (engine/localise/support.py)")
    ap.add_argument("--no-template", action="store_true", help="the head template off (engine/localise/head_template.py)")
    args = ap.parse_args(argv)
    if args.guard:
        from keypose.engine.localise import support
        support.ENABLED = True
    if args.no_template:
        from keypose.engine.localise import head_template
        head_template.ENABLED = False
    _, loc = measure(args.video)
    if args.save:
        np.save(args.save, loc.head)
    return 0


if __name__ == "__main__":
    sys.exit(main())
