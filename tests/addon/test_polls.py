"""Polls never import the engine's heavy stages (the panel draws them on the UI thread)."""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.bpy
ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import sys
sys.path.insert(0, {root!r})
from addon import package
keypose = package.load()
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
keypose.register()
s = bpy.context.scene.keypose
bpy.ops.keypose.load_clip(filepath={first!r})
bpy.ops.keypose.add_setup_tracks()
it = s.keyframes.add(); it.frame = 0
bpy.context.scene.frame_current = s.clip.frame_start
ok = {{name: getattr(bpy.ops.keypose, name).poll() for name in dir(bpy.ops.keypose)}}
print("OK", sorted(n for n, v in ok.items() if v))
heavy = sorted(m for m in sys.modules if m in ("cv2",) or m.startswith("keypose.engine.")
               and m.split(".")[-1] in ("analyse", "transfer", "reconstruct", "localise", "refine", "lift", "distance"))
print("HEAVY", heavy)
"""


def test_polls_import_no_engine_stage(tmp_path):
    import numpy as np
    import cv2
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i:05d}.png"), np.full((90, 160, 3), 40 * i, np.uint8))
    code = CHILD.format(root=str(ROOT), first=str(tmp_path / "00000.png"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("HEAVY")]
    assert line, proc.stderr[-2000:]
    assert line[0] == "HEAVY []", line[0]
    ok = [ln for ln in proc.stdout.splitlines() if ln.startswith("OK")][0]
    for name in ("learn_subject", "find_keyframes", "propose_joints", "reconstruct"):   # their stage checks ran
        assert f"'{name}'" in ok, ok
