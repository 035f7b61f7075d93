"""Time of each Keypose operator's poll, the first call in a fresh Blender (bpy) process.

``python bench/polls.py --scene DIR [--repo ROOT]`` starts one process per operator: the
first poll is what a person waits for when the panel first draws (a poll that imports the
engine costs seconds).  Prints one line per operator, in milliseconds.
"""
import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

CHILD = r"""
import sys, time, json
sys.path.insert(0, {repo!r})
from addon import package
keypose = package.load()
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
keypose.register()
first = sorted(__import__("pathlib").Path({scene!r}, "main").glob("*.png"))[0]
bpy.ops.keypose.load_clip(filepath=str(first))
s = bpy.context.scene.keypose
bpy.ops.keypose.add_setup_tracks()
it = s.keyframes.add(); it.frame = 0
s.keyframe_index = 0
op = getattr(bpy.ops.keypose, {name!r})
t = time.perf_counter()
op.poll()
print(json.dumps({{"ms": 1000 * (time.perf_counter() - t)}}))
"""


def measure(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", required=True)
    ap.add_argument("--repo", default=str(Path(__file__).resolve().parents[1]))
    args = ap.parse_args(argv)
    sys.path.insert(0, args.repo)
    names = [n for n in ("load_clip", "add_setup_tracks", "learn_subject", "find_keyframes", "add_joint_markers",
                         "propose_joints", "toggle_depth", "preview_lift", "reset_lengths", "export_annotations",
                         "import_annotations", "load_result", "reconstruct", "camera_from_truth",
                         "render_verification", "export_bvh", "export_fbx", "export_result", "retarget")]
    for name in names:
        code = CHILD.format(repo=args.repo, scene=args.scene, name=name)
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
        ms = json.loads(line[-1])["ms"] if line else float("nan")
        print(f"{name:22s} {ms:9.1f} ms" + ("" if line else "  (not available)"), flush=True)


if __name__ == "__main__":
    measure()
