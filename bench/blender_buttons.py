"""Every panel button timed on a 150-frame clip, and the BVH / FBX round-trip errors in mm.

Run by hand: ``.venv/bin/python -m bench.blender_buttons [--frames 150]``.  Builds (or
reuses, cached like the tests' scenes) a 320x180 broadcast-camera scene of the bundled
clip, then walks the panel as a person would, with the simulated annotator placing the
marks: each operator's wall time (blocking, as from Python) is printed.  Then the result
is loaded on the standalone skeleton, exported as BVH and FBX (Y up, -Z forward), re-
imported with Blender's own importers, and every joint of every frame is compared with
result.npz through the fixed transform: max / mean / 99th percentile in mm.  With
``--modal`` the job buttons run as their modal operators do (a timer poll every 0.1 s) and
each row also gives the longest time the main thread, the UI, was held.
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from addon import package  # noqa: E402

package.load()


def scene(frames: int) -> Path:
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import build_scene_cached      # the tests' scene cache (tests/conftest.py)
    return build_scene_cached("--bvh", "scenes/motion/cmu_002_07.bvh", "--frames", f"0:{frames}",
                              "--size", "320x180", "--camera", "broadcast")


MODAL = {"learn_subject": "KEYPOSE_OT_learn_subject", "find_keyframes": "KEYPOSE_OT_find_keyframes",
         "propose_joints": "KEYPOSE_OT_propose_joints", "reconstruct": "KEYPOSE_OT_reconstruct",
         "load_result": "KEYPOSE_OT_load_result", "render_verification": "KEYPOSE_OT_render_verification"}
"""The job buttons (``jobs.JobOperator``): with ``--modal`` run as their modal operator does."""
_modal = [False]


def timed(label, rows, fn, *args, **kwargs):
    """Run a button; rows get (label, wall s, longest main-thread hold s or None)."""
    name = getattr(fn, "idname_py", lambda: "")().split(".")[-1]
    t0 = time.perf_counter()
    if _modal[0] and name in MODAL:
        hold = run_modal(MODAL[name], **kwargs)
    else:
        fn(*args, **kwargs)
        hold = None
    rows.append((label, time.perf_counter() - t0, hold))
    held = "" if hold is None else f"   longest UI hold {1000 * hold:6.1f} ms"
    print(f"{label:28s} {rows[-1][1]:7.2f} s{held}", flush=True)


def run_modal(class_name: str, timer: float = 0.1, **props) -> float:
    """A job button as its modal operator runs it: ``prepare`` on the main thread, then one
    ``Runner.poll`` per timer event until it ends; the longest time the main thread (the UI)
    was held by one of them, in seconds."""
    import types
    import bpy
    from keypose.addon import annotate_ops, jobs, operators
    cls = getattr(operators, class_name, None) or getattr(annotate_ops, class_name)
    props = {"overwrite": False, **props}
    op = types.SimpleNamespace(report=lambda level, message: None, **props)
    t0 = time.perf_counter()
    runner = jobs.Runner(cls.prepare(op, bpy.context))
    held = [time.perf_counter() - t0]
    runner.start()
    while True:
        time.sleep(timer)
        t1 = time.perf_counter()
        state = runner.poll(bpy.context)
        held.append(time.perf_counter() - t1)
        if state is not None:
            break
    if state != 'FINISHED':
        raise RuntimeError(f"{class_name}: {runner.message}")
    return max(held)


def walk_panel(scene_dir: Path, work: Path) -> list:
    import bpy
    import keypose
    from keypose.addon import tracks
    from keypose.engine import annotate_sim
    from keypose.engine.annotations import SETUP_MARKS
    from keypose.engine.skeleton import JOINT_INDEX
    with np.load(scene_dir / "truth.npz") as data:
        truth = {k: data[k] for k in data.files}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    keypose.register()
    rows = []
    ops = bpy.ops.keypose
    s = bpy.context.scene.keypose
    timed("Open Video", rows, ops.load_clip, filepath=str(sorted((scene_dir / "main").glob("*.png"))[0]))
    bpy.context.scene.render.fps = int(round(float(truth["fps"])))
    clip = s.clip
    bpy.context.scene.frame_current = tracks.engine_to_scene_frame(clip, 0)
    timed("Create Set-up Tracks", rows, ops.add_setup_tracks)
    marks = annotate_sim.setup_marks(truth, 0, seed=0)
    for m in SETUP_MARKS:
        tracks.set_marker(clip, tracks.setup_track_name(m), 0, marks[m])
    timed("Learn Subject", rows, ops.learn_subject)
    s.cache_dir = str(work / "cache")
    timed("Find Keyframes (cold cache)", rows, ops.find_keyframes)
    timed("Find Keyframes (warm)", rows, ops.find_keyframes)
    frames = [it.frame for it in s.keyframes if not it.kept]
    ann = annotate_sim.simulate(truth, frames, seed=2)
    for k, frame in enumerate(ann.frames):
        s.keyframe_index = [it.frame for it in s.keyframes].index(int(frame))
        if k == 0:
            timed("Add Joint Markers", rows, ops.add_joint_markers)
        if k == len(ann.frames) - 1:
            timed("Propose Joints", rows, ops.propose_joints)
        for j in range(len(JOINT_INDEX)):
            tracks.set_marker(clip, tracks.joint_track_name(list(JOINT_INDEX)[j]), int(frame), ann.joints[k, j])
        s.keyframes[s.keyframe_index].depth = [int(v) for v in ann.depth[k]]
    timed("Preview Key Pose", rows, ops.preview_lift)
    timed("Toggle Depth", rows, ops.toggle_depth, link="r_hip-r_knee")
    timed("Export Annotations", rows, ops.export_annotations, filepath=str(work / "ann.json"))
    s.result_path = str(work / "result.npz")
    timed("Reconstruct", rows, ops.reconstruct)
    timed("Load Result", rows, ops.load_result, filepath=str(work / "result.npz"))
    for which in ("MAIN", "REFERENCE"):
        timed(f"Camera from Parameters ({which.lower()})", rows, ops.camera_from_truth,
              filepath=str(scene_dir / "truth.npz"), which=which)
    timed("Load Result (main camera)", rows, ops.load_result, filepath=str(work / "result.npz"))
    s.output_dir = str(work / "out")
    s.verify_every = 10
    timed("Render Verification (15 fr)", rows, ops.render_verification)
    timed("Export BVH", rows, ops.export_bvh, filepath=str(work / "m.bvh"))
    timed("Export FBX", rows, ops.export_fbx, filepath=str(work / "m.fbx"))
    timed("Export Result", rows, ops.export_result, filepath=str(work / "copy.npz"))
    keypose.unregister()
    return rows


def roundtrip(result_path: Path, work: Path) -> dict:
    """Errors (mm) of every joint per frame after export and Blender's own re-import."""
    import bpy
    import keypose
    from keypose.addon import armature, exportmath
    from keypose.engine import results
    result = results.load(result_path)
    want = result["joints_3d"] @ armature.fixed_transform()[:3, :3].T
    out = {}
    for fmt in ("bvh", "fbx"):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        keypose.register()
        bpy.ops.keypose.load_result(filepath=str(result_path))       # standalone: no main camera
        path = work / f"rt.{fmt}"
        getattr(bpy.ops.keypose, f"export_{fmt}")(filepath=str(path))
        before = {o.name for o in bpy.data.objects}
        if fmt == "bvh":
            bpy.ops.import_anim.bvh(filepath=str(path), frame_start=1)
        else:
            bpy.ops.import_scene.fbx(filepath=str(path), anim_offset=0.0)   # its default shifts by 1 frame
        obj = next(o for o in bpy.data.objects if o.type == 'ARMATURE' and o.name not in before)
        heads = {b.name: [] for b in obj.pose.bones}
        tails = {b.name: [] for b in obj.pose.bones}
        for i in range(len(want)):
            bpy.context.scene.frame_set(1 + i)
            mw = np.array(obj.matrix_world)
            for pb in obj.pose.bones:
                heads[pb.name].append(mw[:3, :3] @ np.array(pb.head) + mw[:3, 3])
                tails[pb.name].append(mw[:3, :3] @ np.array(pb.tail) + mw[:3, 3])
        got = exportmath.joints_from_bones({k: np.array(v) for k, v in heads.items()},
                                           {k: np.array(v) for k, v in tails.items()})
        err = exportmath.position_errors(got, want) * 1000.0
        out[fmt] = (float(err.max()), float(err.mean()), float(np.percentile(err, 99)))
        print(f"{fmt}: max {out[fmt][0]:.4f} mm, mean {out[fmt][1]:.4f} mm, p99 {out[fmt][2]:.4f} mm", flush=True)
        keypose.unregister()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--result", type=Path, help="only the round trip, of this result.npz")
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it")
    parser.add_argument("--modal", action="store_true", help="run the job buttons as their modal operators "
                        "do (timer polls) and report the longest main-thread hold of each")
    args = parser.parse_args(argv)
    _modal[0] = args.modal
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = [] if args.result else walk_panel(scene(args.frames), work)
        errors = roundtrip(args.result or work / "result.npz", work)
    print("\n| button | s | longest UI hold, ms |\n|---|---|---|")
    for label, sec, hold in rows:
        print(f"| {label} | {sec:.2f} | {'' if hold is None else f'{1000 * hold:.0f}'} |")
    print("\n| format | max mm | mean mm | p99 mm |\n|---|---|---|---|")
    for fmt, (mx, mean, p99) in errors.items():
        print(f"| {fmt} | {mx:.4f} | {mean:.4f} | {p99:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
