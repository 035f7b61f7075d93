"""Retargeting accuracy and speed, and the slerp keys of the key-poses mode, on mocap motion.

``python -m bench.retarget [--scene DIR] [--frames 150]``: the scene's true 3D joints (its
``truth.npz``, camera frame; default the bench scene of cmu_002_07) are the result, retargeted
onto Rigify's generated human and onto a Mixamo-named A-pose rig (tests/addon/rigs.py).
Figures per rig: joint error after the one best similarity for the clip (mm at the rig's
size and % of its height; the rigs' proportions are not the subject's, so this is the
error a user sees, not the method's), feet (the lower ankle's height above the rig's rest
ankle height, median and 95th percentile), bake time per frame.  Then, on the Keypose
Skeleton with key poses every ``--every`` frames, the rotation keys key-poses mode writes
and nlerp's worst error against slerp without and with the extra keys.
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

package.load()
DEFAULT_SCENE = ROOT / "out" / "bench" / "scenes" / "cmu_002_07"


def _similarity_residual(got, want):
    """(n, J) distances, in got's units, after the best similarity taking want onto got (Umeyama)."""
    from keypose.engine.geometry import umeyama
    a, b = want.reshape(-1, 3), got.reshape(-1, 3)
    scale, r, t = umeyama(a, b)
    return np.linalg.norm(scale * a @ r.T + t - b, axis=1).reshape(got.shape[:2])


def retarget_figures(joints_cam, rig_name):
    import bpy
    from keypose.addon import retarget as art
    from keypose.engine.skeleton import JOINT_INDEX
    from tests.addon import rigs
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = rigs.rigify_rig() if rig_name == "rigify" else rigs.mixamo_rig()
    bmap = art.bone_map_for(rig)
    rest = art.rest_pose(rig, bmap)
    height = float(np.ptp(rest["joints"][:, 2]))
    t0 = time.perf_counter()
    art.retarget(bpy.context, rig, {"joints_3d": joints_cam}, frame_start=1)
    per_frame = (time.perf_counter() - t0) / len(joints_cam)
    got = []
    for t in range(len(joints_cam)):
        bpy.context.scene.frame_set(1 + t)
        got.append(art.joint_positions(rig, bmap))
    got = np.array(got)
    mw = np.array(rig.matrix_world)
    local = (got - mw[:3, 3]) @ mw[:3, :3]
    err = _similarity_residual(local, joints_cam)
    ank = [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]
    feet = np.abs(local[:, ank, 2].min(1) - rest["joints"][ank, 2].min())
    return {f"{rig_name}: joint error max (mm)": 1000 * float(err.max()),
            f"{rig_name}: joint error mean (mm)": 1000 * float(err.mean()),
            f"{rig_name}: joint error max (% height)": 100 * float(err.max()) / height,
            f"{rig_name}: lower ankle off the floor, median (mm)": 1000 * float(np.median(feet)),
            f"{rig_name}: lower ankle off the floor, p95 (mm)": 1000 * float(np.percentile(feet, 95)),
            f"{rig_name}: bake (ms per frame)": 1000 * per_frame}


def slerp_key_figures(joints_cam, every):
    from keypose.engine import slerp_keys
    from keypose.runner import posemath
    from keypose.engine.interpolate import link_quaternions
    from scipy.spatial.transform import Rotation, Slerp
    local = posemath.local_bone_quats(link_quaternions(joints_cam))
    n = len(local)
    control = np.unique(np.r_[np.arange(0, n, every), n - 1]).astype(float)
    frames = np.arange(n, dtype=float)
    keys, before, after = 0, 0.0, 0.0
    for k in range(local.shape[1]):
        q = posemath.hemisphere_continuous(local[control.astype(int), k])
        want = Slerp(control, Rotation.from_quat(q, scalar_first=True))(frames).as_quat(scalar_first=True)
        t, kq = slerp_keys.slerp_keys(control, q)
        keys += len(t)
        before = max(before, slerp_keys.angle_deg(slerp_keys.channel_interp(control, q, frames), want).max())
        after = max(after, slerp_keys.angle_deg(slerp_keys.channel_interp(t, kq, frames), want).max())
    bones = local.shape[1]
    return {f"key poses every {every} frames: keys per bone without / with extra": f"{len(control)} / {keys / bones:.1f}",
            "nlerp vs slerp worst without extra keys (deg)": float(before),
            "nlerp vs slerp worst with extra keys (deg)": float(after)}


def run(scene=None, frames=150, every=10) -> dict:
    scene = Path(scene) if scene else DEFAULT_SCENE
    with np.load(scene / "truth.npz") as data:
        joints = data["joints_cam"][:frames].astype(float)
    out = {"frames": len(joints)}
    for rig in ("mixamo", "rigify"):
        out.update(retarget_figures(joints, rig))
    out.update(slerp_key_figures(joints, every))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=None)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--every", type=int, default=10)
    args = ap.parse_args(argv)
    for k, v in run(args.scene, args.frames, args.every).items():
        print(f"{k:60s} {v:.3g}" if isinstance(v, float) else f"{k:60s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
