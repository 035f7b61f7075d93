"""The hard-preset scenes of the benchmark (``scenes.build --preset hard``), built once and
cached in ``out/bench/scenes/<clip>_hard`` beside the easy ones.

``python -m bench.hard_scenes [--clips cmu_006_02,cmu_002_07]`` builds (or finds) them; a
build renders for tens of minutes on a laptop CPU, so it runs under ``nice``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# ../shared beside the repository (a git worktree sits one level deeper: ../../shared)
SHARED_MOCAP = next((p / "shared" / "data" / "mocap" for p in ROOT.parents[:2]
                     if (p / "shared" / "data" / "mocap").is_dir()), ROOT.parent / "shared" / "data" / "mocap")
SCENES = ROOT / "out" / "bench" / "scenes"
CLIPS = {"cmu_006_02": ["--fps", "30", "--frames", "0:120"], "cmu_002_07": ["--fps", "30", "--frames", "0:120"]}
"""Clip -> scenes.build options of its hard scene (and of the easy scene it is compared with)."""
SIZE = "640x360"


def hard_dir(clip: str) -> Path:
    return SCENES / f"{clip}_hard"


def ensure(clip: str, size: str = SIZE, log=print) -> Path:
    """Build (or reuse) the hard scene of ``clip``; returns its folder."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from addon import package
    package.load()
    from keypose.addon import demo
    args = CLIPS[clip] + ["--size", size, "--preset", "hard"]
    scene, _, _ = demo.ensure_scene(SHARED_MOCAP / f"{clip}.bvh", hard_dir(clip), args, log=log, nice=True)
    return scene


def cli(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.hard_scenes")
    ap.add_argument("--clips", default=",".join(CLIPS))
    args = ap.parse_args(argv)
    for clip in args.clips.split(","):
        print(ensure(clip), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
