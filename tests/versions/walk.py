"""The built zip walked as a person would, in a fresh headless Blender (run by hand):

    python tests/versions/walk.py -- ZIP SCENE_DIR WORK_DIR

with the Python of a bpy wheel (``.venv/bin/python`` for 5.0).  Installs the zip into a
temporary user repository and enables it; then, with the *installed* extension only: opens
the scene's ``main/`` frames, places the set-up marks and each keyframe's joints and depth
flags (the simulated annotator answers from the scene's ``truth.npz``), Learn Subject, Find
Keyframes, Reconstruct, Load Result; then Load Result again, as the modal operator runs it,
cancelled with Esc after two timer ticks: the file must be as it was.  Prints each button's
time; exit 0 only if every step worked.  Standard library and the installed extension only;
Blender's user folders go under WORK_DIR/home (a child process), as in test_extension.py.
"""
import sys
import time
import traceback
import types
from pathlib import Path


def snapshot(bpy) -> dict:
    out = {name: sorted(b.name for b in getattr(bpy.data, name))
           for name in ("objects", "armatures", "meshes", "actions", "materials", "cameras")}
    out["frames"] = (bpy.context.scene.frame_start, bpy.context.scene.frame_end)
    return out


def cancelled_job(bpy, kp, cls, ticks: int, **props) -> str:
    """Run an operator's job as its modal operator does, press Esc after ``ticks`` keying steps."""
    op = types.SimpleNamespace(report=lambda level, message: print(f"  {level} {message}"), **props)
    runner = kp.addon.jobs.Runner(cls.prepare(op, bpy.context))
    runner.start()
    steps = 0
    while True:
        time.sleep(0.1)
        if steps >= ticks:
            runner.cancel_requested = True
        state = runner.poll(bpy.context)
        steps += runner._apply_iter is not None
        if state is not None:
            print(f"  {state} after {steps} ticks at {runner.done}/{runner.total}: {runner.message}")
            return state


def walk(zip_path: str, scene_dir: Path, work: Path) -> int:
    import bpy
    import addon_utils
    import numpy as np
    bpy.ops.wm.read_factory_settings(use_empty=True)
    repo = bpy.context.preferences.extensions.repos.new(name="keypose_walk", module="keypose_walk",
                                                        custom_directory=str(work / "repo"), source='USER')
    t0 = time.monotonic()
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo=repo.module, enable_on_install=True)
    name = "bl_ext.keypose_walk.keypose"
    if addon_utils.check(name) != (True, True):
        print(f"FAIL: {name} not enabled after install")
        return 1
    print(f"install + enable: {time.monotonic() - t0:.1f} s")
    kp = sys.modules[name]
    import importlib
    for sub in ("addon.tracks", "addon.jobs", "addon.operators", "engine.annotate_sim", "engine.annotations",
                "engine.skeleton"):
        importlib.import_module(f"{name}.{sub}")
    tracks, sim = kp.addon.tracks, kp.engine.annotate_sim
    with np.load(scene_dir / "truth.npz") as data:
        truth = {k: data[k] for k in data.files}
    ops, s = bpy.ops.keypose, bpy.context.scene.keypose

    def press(label, fn, **kw):
        t = time.monotonic()
        out = fn(**kw)
        print(f"{label:24s} {time.monotonic() - t:6.2f} s  {out}")
        if out != {'FINISHED'}:
            raise RuntimeError(f"{label}: {out}")

    press("Open Video", ops.load_clip, filepath=str(sorted((scene_dir / "main").glob("*.png"))[0]))
    bpy.context.scene.render.fps = int(round(float(truth["fps"])))
    clip = s.clip
    bpy.context.scene.frame_current = tracks.engine_to_scene_frame(clip, 0)
    press("Create Set-up Tracks", ops.add_setup_tracks)
    marks = sim.setup_marks(truth, 0, seed=0)
    for m in kp.engine.annotations.SETUP_MARKS:
        tracks.set_marker(clip, tracks.setup_track_name(m), 0, marks[m])
    press("Learn Subject", ops.learn_subject)
    s.cache_dir = str(work / "cache")
    press("Find Keyframes", ops.find_keyframes)
    frames = [it.frame for it in s.keyframes if not it.kept]
    ann = sim.simulate(truth, frames, seed=2)
    joint_names = list(kp.engine.skeleton.JOINT_NAMES)
    for k, frame in enumerate(ann.frames):
        for j, joint in enumerate(joint_names):
            tracks.set_marker(clip, tracks.joint_track_name(joint), int(frame), ann.joints[k, j])
        s.keyframes[[it.frame for it in s.keyframes].index(int(frame))].depth = [int(v) for v in ann.depth[k]]
    s.result_path = str(work / "result.npz")
    press("Reconstruct", ops.reconstruct)
    press("Load Result", ops.load_result, filepath=str(work / "result.npz"))
    if snapshot(bpy)["armatures"] != ["Keypose Skeleton"] or snapshot(bpy)["meshes"] != ["Keypose Body"]:
        print(f"FAIL: a second Load Result renamed the data: {snapshot(bpy)}")
        return 1
    load = kp.addon.operators.KEYPOSE_OT_load_result
    before = snapshot(bpy)
    if cancelled_job(bpy, kp, load, 0, filepath=str(work / "result.npz")) != 'CANCELLED' or snapshot(bpy) != before:
        print("FAIL: Esc while the result loads changed the file")
        return 1
    # A clip of 120 frames keys in one tick: a 1800-frame result (the motion repeated) has
    # ticks to cancel between.  Without a clip nothing refuses its length.
    from_file = kp.engine.results
    importlib.import_module(f"{name}.engine.results")
    long = dict(from_file.load(work / "result.npz"))
    reps = -(-1800 // len(long["joints_3d"]))
    for key in ("joints_3d", "joints_2d", "confidence", "link_quats", "scale", "status", "root"):
        if key in long:
            long[key] = np.concatenate([long[key]] * reps)[:1800]
    long["annotated_frames"] = np.arange(0, 1800, 30)
    for key in [k for k in long if k not in ("joints_3d", "joints_2d", "confidence", "link_quats", "scale",
                                             "status", "root", "annotated_frames", "joint_names", "fps",
                                             "principal_point", "limb_lengths", "first_frame")]:
        del long[key]
    from_file.save(work / "long.npz", **long)
    s.clip = None
    for mode, ticks in (("DENSE", 2), ("SPARSE", 1)):
        s.key_mode = mode
        state = cancelled_job(bpy, kp, load, ticks, filepath=str(work / "long.npz"))
        if state != 'CANCELLED' or snapshot(bpy) != before:
            print(f"FAIL: Load Result ({mode.lower()}) cancelled after {ticks} ticks changed the file")
            return 1
    press("Load Result (1800 fr)", ops.load_result, filepath=str(work / "long.npz"))
    print("Esc while loading, and mid-way (dense after 2 ticks, key poses after 1): the file as it was")
    print("KEYPOSE_WALK_OK")
    return 0


def isolated(args) -> int:
    """Run the walk in a child Blender whose user folders (where an extension's wheels are
    installed, on every bpy process's path) are under WORK_DIR, never the real ones."""
    import os
    import subprocess
    home = Path(args[2]).resolve() / "home"
    home.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, HOME=str(home), BLENDER_USER_RESOURCES=str(home / "resources"), KEYPOSE_WALK_CHILD="1")
    return subprocess.run([sys.executable, __file__, "--", *args], env=env).returncode


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:]
    if "KEYPOSE_WALK_CHILD" not in __import__("os").environ:
        sys.exit(isolated(args))
    try:
        code = walk(args[0], Path(args[1]), Path(args[2]))
    except Exception:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.exit(code)
