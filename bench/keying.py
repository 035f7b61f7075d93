"""Keying speed: 1800 frames x 14 bones onto the Keypose armature (target < 2 s).

Run by hand: ``.venv/bin/python -m bench.keying [--frames 1800] [--repeat 3]``.  Prints the
time to build the armature and to key it densely (4 quaternion curves per bone plus the
root location and the confidence curves), and the sparse variant, on a constructed motion
that carries ``link_quats`` as reconstruct() results do; then the extra time a result
without them costs (the engine's link_quaternions, sequential over frames); then the panel's
Load Result job as its modal operator runs it (:func:`ticks`): the longest time the main
thread is held in one timer tick.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from addon import package  # noqa: E402

package.load()  # the repo as the package Blender would see


def motion(n: int, seed: int = 0) -> dict:
    from scipy.spatial.transform import Rotation
    from keypose.runner import posemath
    from keypose.engine import skeleton
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 20 * np.pi, n)[:, None, None]
    rot = Rotation.from_rotvec((rng.normal(size=(skeleton.L, 3))[None] * np.sin(t)).reshape(-1, 3))
    dirs = rot.apply(np.tile(posemath.REST_POSE_DIRECTIONS, (n, 1))).reshape(n, skeleton.L, 3)
    x = np.zeros((n, skeleton.J, 3))
    lengths = skeleton.default_limb_lengths()
    for k, (p, c) in enumerate(skeleton.LINKS):
        x[:, c] = x[:, p] + lengths[k] * dirs[:, k]
    return {"joints_3d": x, "joints_2d": x[..., :2], "annotated_frames": np.arange(0, n, 60),
            "confidence": rng.uniform(size=(n, skeleton.J))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    import bpy
    import keypose
    from keypose.addon import armature, keying
    from keypose.runner import posemath
    bpy.ops.wm.read_factory_settings(use_empty=True)
    keypose.register()
    result = motion(args.frames)
    lengths, _ = posemath.result_lengths(result["joints_3d"])
    t0 = time.perf_counter()
    obj = armature.build_armature(bpy.context, lengths)
    print(f"build armature + body: {time.perf_counter() - t0:.3f} s")
    quiet = lambda *a: None  # noqa: E731
    from keypose.engine.interpolate import link_quaternions
    t0 = time.perf_counter()
    result["link_quats"] = link_quaternions(result["joints_3d"])
    fallback = time.perf_counter() - t0
    for mode in ("DENSE", "SPARSE"):
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            info = keying.key_armature(bpy.context, obj, result, mode=mode, report=quiet)
            times.append(time.perf_counter() - t0)
        print(f"key {mode.lower():6s} {args.frames} frames x {len(lengths)} bones: best {min(times):.3f} s, "
              f"median {np.median(times):.3f} s, {info['keys']} keys")
    print(f"without link_quats: + {fallback:.3f} s to derive them (engine.interpolate.link_quaternions)")
    for mode in ("DENSE", "SPARSE"):
        for with_camera in (False, True):
            ticks(result, mode, with_camera)
    keypose.unregister()
    return 0


def ticks(result: dict, mode: str, with_camera: bool, timer: float = 0.1) -> dict:
    """The panel's Load Result job as its modal operator runs it: the main thread's work in
    ``prepare`` (reading the scene), then one ``Runner.poll`` per timer event; the longest
    time the main thread is held (the UI frozen) and the wall time to the last key."""
    import bpy
    from keypose.addon import jobs, keying, operators, verify
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.keypose
    n = len(result["joints_3d"])
    if with_camera:      # a zooming main camera: its lens is read per frame, the motion placed
        K = np.tile(np.array([[900.0, 0, 159.5], [0, 900.0, 89.5], [0, 0, 1]]), (n, 1, 1))
        K[:, :2, :2] *= np.linspace(1, 1.5, n)[:, None, None]
        s.main_camera = verify.camera_from_krt(bpy.context, "Main", K, np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)), 320, 180)
        result = dict(result, scale=np.full(n, 100.0), principal_point=np.array([159.5, 89.5]))
    bpy.context.scene.frame_end = n
    t0 = time.perf_counter()
    target = keying.gather(bpy.context, mode=mode)
    job = operators.keying_job("Load result", target, lambda progress: result, lambda *a: None)
    held = [time.perf_counter() - t0]
    runner = jobs.Runner(job)
    runner.start()
    polls, keying_ticks, waiting = 0, [], [0.0]
    while True:
        time.sleep(timer)                      # the modal timer's interval
        computing = runner._thread.is_alive()
        t1 = time.perf_counter()
        state = runner.poll(bpy.context)
        held.append(time.perf_counter() - t1)
        (waiting if computing else keying_ticks).append(held[-1])
        polls += 1
        if state is not None:
            break
    wall = time.perf_counter() - t0
    print(f"job {mode.lower():6s} {n} frames{' + zooming main camera' if with_camera else ''}: {state}, "
          f"longest main-thread hold {1000 * max(held):.0f} ms (prepare {1000 * held[0]:.0f} ms, "
          f"longest keying tick {1000 * max(keying_ticks):.0f} ms, longest poll while the plan is computed "
          f"{1000 * max(waiting):.0f} ms), {len(keying_ticks)} keying ticks of {polls} timer events, "
          f"{wall:.2f} s to the last key", flush=True)
    return {"longest_s": max(held), "ticks": len(keying_ticks), "wall_s": wall}


if __name__ == "__main__":
    sys.exit(main())
