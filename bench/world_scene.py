"""World placement in Blender on a run's own result (issue 13 item 4), and the turntable's cost.

Run by hand: ``nice .venv/bin/python -m bench.world_scene --run OUT --frames DIR [--turntable N]``
with ``OUT/result.npz`` from a batch run (with world arrays) and ``DIR`` the run's PNG frames.
Loads the result through ``keypose.load_result`` (Placement: World) into a fresh scene with the
clip, then prints, over every frame: the largest distance of an armature joint from
``joints_world`` (mm), the largest and median gap between the Blender camera's projection of
``joints_world`` and the result camera's own projection (px), the overlay error (the median
distance between that projection and the result's ``joints_2d``: the world solve's
reprojection, not the add-on's), whether the contact properties equal ``contact``, the seconds
of Load Result, and with ``--turntable N`` the seconds of an N-frame 384 px turntable.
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, type=Path, help="batch output folder with result.npz")
    p.add_argument("--frames", required=True, type=Path, help="folder of the run's numbered PNG frames")
    p.add_argument("--turntable", type=int, default=0, help="also time an N-frame turntable")
    args = p.parse_args(argv)
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    import keypose
    from keypose.addon import armature, tracks, world_scene
    from keypose.engine import results
    from keypose.runner import worldmath

    result = results.load(args.run / "result.npz")
    if not worldmath.has_world(result):
        print(f"{args.run}/result.npz has no world arrays: nothing to measure", file=sys.stderr)
        return 2
    bpy.ops.wm.read_factory_settings(use_empty=True)
    keypose.register()
    bpy.ops.keypose.load_clip(filepath=str(sorted(args.frames.glob("*.png"))[0]))
    scene = bpy.context.scene
    clip = scene.keypose.clip
    w, h = tracks.clip_size(clip)
    scene.render.resolution_x, scene.render.resolution_y = w, h
    t0 = time.perf_counter()
    assert bpy.ops.keypose.load_result(filepath=str(args.run / "result.npz")) == {'FINISHED'}
    load_s = time.perf_counter() - t0
    arm = bpy.data.objects[armature.ARMATURE_NAME]
    cam = bpy.data.objects[world_scene.CAMERA_NAME]
    xw = result["joints_world"]
    engine_px = worldmath.project(xw, result["camera_R"], result["camera_t"], result["focal_px"], w, h)
    joint_err, px_err, overlay, contact_ok = [], [], [], True
    start = tracks.engine_to_scene_frame(clip, 0)
    for row in range(len(xw)):
        scene.frame_set(start + row)
        joint_err.append(np.abs(armature.joint_world_positions(arm) - xw[row]).max())
        px = np.array([tracks.to_pixels(world_to_camera_view(scene, cam, Vector(q.tolist()))[:2], (w, h))
                       for q in xw[row]])
        px_err.append(np.abs(px - engine_px[row]).max())
        ok = np.isfinite(result["joints_2d"][row]).all(axis=1)
        overlay.extend(np.linalg.norm(px[ok] - result["joints_2d"][row][ok], axis=1))
        contact_ok &= [arm[k] for k in world_scene.CONTACT_PROPS] == [int(v) for v in result["contact"][row]]
    print(f"{len(xw)} frames, {w} x {h}: Load Result (World) {load_s:.2f} s")
    print(f"armature joints vs joints_world: max {1000 * max(joint_err):.4f} mm")
    print(f"Blender camera vs the result's camera: max {max(px_err):.4f} px, median {np.median(px_err):.4f} px")
    print(f"overlay (joints_world through the camera vs joints_2d): median {np.median(overlay):.2f} px, "
          f"90th percentile {np.percentile(overlay, 90):.2f} px")
    print(f"contact properties equal contact on every frame: {contact_ok}")
    if args.turntable:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            out = Path(tmp) / "t.mp4"
            bpy.ops.keypose.turntable(frame_start=start, frame_end=start + args.turntable - 1, filepath=str(out))
            print(f"turntable, {args.turntable} frames at 384 px: {time.perf_counter() - t0:.1f} s, "
                  f"{out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
