"""Where the whole method's error comes from (issue 12), on a finished run with a truth.

``python -m bench.error_sources --run out/bench/runs/<clip> --scene out/bench/scenes/<clip>``

From the run's ``result.npz`` and the scene's ``truth.npz`` (measurement only, nothing is
fitted): PA-MPJPE on the annotated keyframes and on the frames between, for the key poses'
interpolation and the refined result; the share of the aligned error along the camera's
depth axis against the image plane; per joint; and the solved limb lengths over the truth's.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from keypose.engine import metrics, results  # noqa: E402
from keypose.engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, symmetrise_lengths  # noqa: E402


def _aligned_residual(pred, true):
    """(N, J, 3) of the Procrustes-aligned prediction minus the truth, camera axes."""
    out = np.empty_like(true)
    for i, (p, t) in enumerate(zip(pred, true)):
        pc, tc = p - p.mean(0), t - t.mean(0)
        u, s, vt = np.linalg.svd(pc.T @ tc)
        d = np.sign(np.linalg.det(u @ vt))
        r = u @ np.diag([1, 1, d]) @ vt
        scale = (s * [1, 1, d]).sum() / (pc ** 2).sum()
        out[i] = scale * pc @ r + t.mean(0) - t
    return out


def run(run_dir=None, scene=None) -> dict:
    """The error's sources of a finished run; by default (``make bench``) the whole-method run
    of ``scene`` that bench/run.py made, ``out/bench/runs/<scene's name>``."""
    if run_dir is None:
        run_dir = Path(__file__).resolve().parents[1] / "out" / "bench" / "runs" / Path(scene).name
    res = results.load(Path(run_dir) / "result.npz")
    truth = dict(np.load(Path(scene) / "truth.npz"))
    true = truth["joints_cam"]
    n = len(true)
    keys = np.zeros(n, bool)
    keys[np.asarray(res["annotated_frames"], int)] = True
    fig = {"frames / keyframes": f"{n} / {int(keys.sum())}"}
    for name, arr in (("interpolation", res["initial_joints_3d"]), ("refined", res["joints_3d"])):
        per = np.nanmean(metrics.pa_mpjpe(arr, true), axis=1)
        fig[f"{name}: PA-MPJPE keyframes / between (mm)"] = f"{per[keys].mean():.1f} / {per[~keys].mean():.1f}"
    resid = _aligned_residual(res["joints_3d"], true) * 1000.0
    depth = np.sqrt((resid[..., 2] ** 2).mean())
    plane = np.sqrt((resid[..., :2] ** 2).sum(-1).mean())
    fig["refined, aligned RMS: depth axis / image plane (mm)"] = f"{depth:.1f} / {plane:.1f}"
    per_joint = np.nanmean(metrics.pa_mpjpe(res["joints_3d"], true), axis=0)
    worst = np.argsort(per_joint)[::-1][:5]
    fig["refined, worst joints (mm)"] = ", ".join(f"{JOINT_NAMES[j]} {per_joint[j]:.0f}" for j in worst)
    true_len = symmetrise_lengths(np.median(np.linalg.norm(true[:, LINKS[:, 1]] - true[:, LINKS[:, 0]], axis=-1), 0))
    got = np.asarray(res["limb_lengths"], float)
    ratio = got / true_len * true_len.sum() / got.sum()
    fig["solved lengths over the truth's (same total)"] = ", ".join(
        f"{name} {ratio[k]:.2f}" for k, name in enumerate(LINK_NAMES) if "l_" not in name)
    return fig


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.error_sources", description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True, help="a finished batch run folder (result.npz)")
    p.add_argument("--scene", required=True, help="its scene folder (truth.npz)")
    args = p.parse_args(argv)
    for k, v in run(args.run, args.scene).items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
