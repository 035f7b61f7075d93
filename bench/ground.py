"""Benchmark of grounded motion (issue 13): camera motion, foot skate, penetration, world path.

Runs by hand, prints figures (no assertions)::

    nice .venv/bin/python -m bench.ground --scene out/scenes/cmu_002_07_300

Inputs stand in for the earlier stages as ``bench/reconstruct.py``'s "noisy" case does: the
scene's truth 2D + 2 px noise on every frame, keyframes from the greedy selection on truth 2D
poses, the simulated annotator on them, the lsq refinement; the person's box per frame is the
truth 2D joints' box (the localisation's ``bbox`` in the product).  The camera is estimated from
the rendered frames.  Figures:

* camera: rotation error (degrees) of ``R_i R_0^T`` against the truth's, focal error of
  ``f_i / f_0`` (relative zoom) and of ``f_0`` itself, as estimated; and "aligned": the first
  frame's focal length set to the truth's (the same measured homographies refitted), which is
  what "after aligning the first frame" asks;
* foot skate: mean speed (mm per frame) of a foot in the world on frames where the truth's
  foot is in contact (within 5 cm of its lowest height and slower than 0.2 m/s); "today" is
  the reconstruction as it stands (camera frame, no camera motion, pelvis fixed), then the
  world placement without contact, then with;
* penetration: the lowest foot point below the estimated ground (cm), and the share of frames
  with a foot more than 2 cm below; world trajectory: pelvis path error after one similarity
  alignment of the whole sequence on all joints (median, m); world-aligned MPJPE (all joints,
  same alignment, mm); "f0known_contact": the same with the first frame's focal length known;
  PA-MPJPE and sequence MPJPE of ``joints_3d`` (unchanged by the world solve).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT_DIR))

from bench.reconstruct import keyframe_sets  # noqa: E402
from keypose.engine import annotate_sim, metrics  # noqa: E402
from keypose.engine import camera_motion as cm  # noqa: E402
from keypose.engine.contact import FEET  # noqa: E402
from keypose.engine.contact_refine import refine_with_contact  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402
from keypose.engine.geometry import umeyama  # noqa: E402
from keypose.engine.ground import metres_per_unit, world_arrays  # noqa: E402
from keypose.engine.reconstruct import reconstruct  # noqa: E402
from keypose.engine.skeleton import J, ROOT  # noqa: E402

CONTACT_HEIGHT, CONTACT_SPEED = 0.05, 0.2


def truth_contact(truth) -> np.ndarray:
    """(N, 2) the truth's feet in contact: within 5 cm of their lowest height, slower than 0.2 m/s."""
    fps = float(truth["fps"])
    feet = truth["joints_world"][:, list(FEET)]
    v = np.zeros(feet.shape[:2])
    v[1:] = np.linalg.norm(np.diff(feet, axis=0), axis=-1) * fps
    v[0] = v[1]
    height = feet[..., 2] - feet[..., 2].min(axis=0)
    return (height < CONTACT_HEIGHT) & (v < CONTACT_SPEED)


def skate_mm(world_feet, contact) -> float:
    """Mean frame-to-frame motion (mm) of the feet over frame pairs both in contact."""
    both = contact[1:] & contact[:-1]
    d = np.linalg.norm(np.diff(world_feet, axis=0), axis=-1)
    return float(d[both].mean() * 1000) if both.any() else float("nan")


def camera_figures(est, truth) -> dict:
    """Rotation and zoom errors as estimated, and with the first frame's focal length aligned
    to the truth's (the measured homographies refitted with it: ``aligned_*``)."""
    Rt = truth["R"] @ np.transpose(truth["R"][0])
    ft = truth["K"][:, 0, 0]

    def errors(R, f, rows=slice(None)):
        err = np.degrees(Rotation.from_matrix(np.transpose(R @ R[0].T, (0, 2, 1)) @ Rt[rows]).magnitude())
        return err, np.abs((f / f[0]) / (ft[rows] / ft[0]) - 1) * 100
    err, zoom_err = errors(est.R, est.focal_px)
    ok = ~est.flagged
    Ra, fa, _ = cm.fit(est.H[ok], float(ft[0]), est.principal_point, tuple(int(v) for v in (truth["width"], truth["height"])))
    aerr, azoom = errors(Ra, fa, ok)
    aerr_all, azoom_all = np.full(len(ft), np.nan), np.full(len(ft), np.nan)
    aerr_all[ok], azoom_all[ok] = aerr, azoom
    R_full, f_full = est.R.copy(), est.focal_px.copy()
    R_full[ok], f_full[ok] = Ra, fa
    aligned = dataclasses.replace(est, R=R_full, focal_px=f_full)
    return aligned, {"aligned_camera_rotation_err_median_deg": float(np.nanmedian(aerr_all)),
            "aligned_camera_rotation_err_max_deg": float(np.nanmax(aerr_all)),
            "aligned_camera_zoom_err_median_pct": float(np.nanmedian(azoom_all)),
            "aligned_camera_zoom_err_max_pct": float(np.nanmax(azoom_all)),
            "camera_rotation_err_median_deg": float(np.median(err)),
            "camera_rotation_err_max_deg": float(err.max()),
            "camera_truth_rotation_max_deg": float(np.degrees(Rotation.from_matrix(Rt).magnitude()).max()),
            "camera_zoom_err_median_pct": float(np.median(zoom_err)),
            "camera_zoom_err_max_pct": float(zoom_err.max()),
            "camera_truth_zoom_range_pct": float(100 * (ft.max() / ft.min() - 1)),
            "camera_f0_err_pct": float(100 * (est.focal_px[0] / ft[0] - 1)),
            "camera_focal_source": est.focal_source,
            "camera_flagged_frames": int(est.flagged.sum()),
            "camera_model_residual_px": float(np.nanmedian(est.residual_px))}


def world_figures(tag, world, truth, contact_true) -> dict:
    jw = world["joints_world"]
    feet = jw[:, list(FEET)]
    s, R, t = umeyama(jw.reshape(-1, 3), truth["joints_world"].reshape(-1, 3))
    aligned = s * jw @ R.T + t
    path_err = np.linalg.norm(aligned[:, ROOT] - truth["joints_world"][:, ROOT], axis=-1)
    wa = np.linalg.norm(aligned - truth["joints_world"], axis=-1).mean(axis=1)
    ankle = world["ankle_height"]
    below = feet[..., 2] - ankle
    return {f"{tag}_skate_mm_per_frame": skate_mm(feet, contact_true),
            f"{tag}_lowest_foot_below_ground_cm": float(-100 * min(0.0, below.min())),
            f"{tag}_frames_foot_2cm_below_pct": float(100 * (below < -0.02).any(axis=1).mean()),
            f"{tag}_pelvis_path_err_median_m": float(np.median(path_err)),
            f"{tag}_wa_mpjpe_mm": float(1000 * np.mean(wa)),
            f"{tag}_similarity_scale": float(s)}


def _reconstruction(truth, seed=0):
    fps = float(truth["fps"])
    x2 = truth["joints_2d"]
    rng = np.random.default_rng(seed)
    sigma = annotate_sim.noise_scale(truth["width"], truth["height"], 2.0)
    noisy = x2 + rng.normal(scale=sigma, size=x2.shape)
    ks = keyframe_sets(x2, fps)
    frames = np.union1d(ks["upper"].frames, ks["lower"].frames)
    ann = annotate_sim.simulate(truth, frames, sigma_px=2.0, seed=seed)
    return reconstruct(noisy, np.ones((len(x2), J)), ks, ann, solver="lsq", fps=fps)


def run(scene=None) -> dict:
    scene = Path(scene or ROOT_DIR / "out/scenes/cmu_002_07_300")
    truth = dict(np.load(scene / "truth.npz"))
    fps = float(truth["fps"])
    height_m = float(truth.get("person_height", 1.75))
    figs = {"frames": int(len(truth["joints_2d"])), "person_height_m": height_m}
    x2 = truth["joints_2d"]
    boxes = np.c_[np.nanmin(x2, axis=1), np.nanmax(x2, axis=1)]
    t0 = time.perf_counter()
    cache = ROOT_DIR / "out" / "ground" / f"{scene.name}.camera.npz"
    cache.parent.mkdir(parents=True, exist_ok=True)
    est = cm.estimate_camera_motion(open_frames(scene / "main"), boxes, cache=cache)
    figs["camera_s_per_frame"] = (time.perf_counter() - t0) / len(x2)
    aligned, cam_figs = camera_figures(est, truth)
    figs.update(cam_figs)
    res = _reconstruction(truth)
    contact_true = truth_contact(truth)
    figs["truth_contact_share"] = float(contact_true.mean())
    # Today: the camera-frame reconstruction in metres, pelvis fixed, no camera motion.
    k = metres_per_unit(res["limb_lengths"], height_m)
    today = k * (res["joints_3d"] - res["joints_3d"][:, ROOT:ROOT + 1])
    figs["today_skate_mm_per_frame"] = skate_mm(today[:, list(FEET)], contact_true)
    for tag, use, camera in (("nocontact", False, est), ("contact", True, est),
                             ("f0known_contact", True, aligned)):
        t0 = time.perf_counter()
        world = world_arrays(res, camera, fps, height_m, use_contact=use)
        figs[f"{tag}_s"] = time.perf_counter() - t0
        world["ankle_height"] = 0.039 * height_m
        figs.update(world_figures(tag, world, truth, contact_true))
        if tag == "contact":
            c = world["contact"]
            figs["contact_precision"] = float((c & contact_true).sum() / max(1, c.sum()))
            figs["contact_recall"] = float((c & contact_true).sum() / max(1, contact_true.sum()))
    # contact inside the refinement: the legs move too (engine.contact_refine)
    t0 = time.perf_counter()
    res_c = refine_with_contact(res, est, fps, height_m)
    figs["refined_contact_refine_s"] = time.perf_counter() - t0
    world = world_arrays(res_c, est, fps, height_m, use_contact=True)
    world["ankle_height"] = 0.039 * height_m
    figs.update(world_figures("refined_contact", world, truth, contact_true))
    cam = truth["joints_cam"]
    for tag, r in (("", res), ("refined_contact_", res_c)):
        figs[f"{tag}pa_mpjpe_mm"] = float(np.nanmean(metrics.pa_mpjpe(r["joints_3d"], cam)))
        g = metrics.global_scale(r["joints_3d"], cam)
        figs[f"{tag}seq_mpjpe_mm"] = float(np.nanmean(metrics.mpjpe_scaled(r["joints_3d"], cam, g)))
    return figs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", nargs="*", default=[str(ROOT_DIR / "out/scenes/cmu_002_07_300")])
    ap.add_argument("--real", nargs=3, metavar=("VIDEO", "SETUP_JSON", "OUT_PNG"),
                    help="the real-footage check: warp frames into frame 0, write a picture")
    args = ap.parse_args(argv)
    if args.real:
        for k, v in real_check(*args.real).items():
            print(f"  {k:<40s} {v:.4g}" if isinstance(v, float) else f"  {k:<40s} {v}")
    for s in args.scene:
        print(f"scene {s}")
        for k, v in run(s).items():
            print(f"  {k:<40s} {v:.4g}" if isinstance(v, float) else f"  {k:<40s} {v}")
    return 0



def real_check(video, setup_json, out_png) -> dict:
    """Real footage: warp every frame into frame 0 by the estimate and show the background stays.

    The person's box is the set-up marks' box widened to the barbell's reach (the
    localisation does not run on this clip yet, README of the data).  The picture: the mean of
    all frames as filmed | the mean of all frames warped into frame 0 (a still background stays
    sharp), and below, one image row through the banner over time, as filmed | warped (straight
    vertical streaks = lines that stay put).
    """
    import json

    import cv2
    setup = json.loads(Path(setup_json).read_text())["setup"]
    src = open_frames(video)
    n = len(src)
    w, h = src.size
    head, lf, rf = (np.asarray(setup[k], float) for k in ("head", "l_foot", "r_foot"))
    tall = max(lf[1], rf[1]) - head[1]
    cx = 0.5 * (lf[0] + rf[0])
    box = np.array([cx - 0.45 * tall, head[1] - 0.3 * tall, cx + 0.45 * tall, max(lf[1], rf[1]) + 0.05 * tall])
    t0 = time.perf_counter()
    est = cm.estimate_camera_motion(src, np.repeat(box[None], n, 0))
    seconds = time.perf_counter() - t0
    Hinv = np.linalg.inv(est.H)
    raw = np.zeros((h, w, 3))
    stab = np.zeros((h, w, 3))
    cover = np.zeros((h, w, 1))
    row = int(0.25 * h)                                  # through the banner above the lifter
    slice_raw, slice_stab = [], []
    for i, img in src:
        if img is None:
            continue
        raw += img
        warped = cv2.warpPerspective(img, Hinv[i], (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
        valid = cv2.warpPerspective(np.ones((h, w), np.float32), Hinv[i], (w, h))[..., None]
        stab += warped
        cover += valid
        slice_raw.append(img[row])
        slice_stab.append(warped[row])
    raw /= n
    stab = stab / np.maximum(cover, 1)
    top = np.hstack([raw, stab]).astype(np.uint8)
    bottom = np.hstack([np.array(slice_raw), np.array(slice_stab)]).astype(np.uint8)
    bottom = cv2.resize(bottom, (top.shape[1], min(n, 2 * h)), interpolation=cv2.INTER_NEAREST)
    sheet = np.vstack([top, np.full((6, top.shape[1], 3), 255, np.uint8), bottom])
    for x, text in ((5, "mean as filmed"), (w + 5, "mean warped into frame 0")):
        cv2.putText(sheet, text, (x, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1, cv2.LINE_AA)
    for x, text in ((5, f"row {row} over time"), (w + 5, f"row {row} over time, warped")):
        cv2.putText(sheet, text, (x, h + 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1, cv2.LINE_AA)
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), sheet)
    # sharpness of the mean: a still background keeps its edges when stabilised
    def sharp(im):
        g = cv2.cvtColor(im.astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(float)
        m = np.ones_like(g, bool)
        x0, y0, x1, y1 = np.clip(box, 0, [w, h, w, h]).astype(int)
        m[y0:y1, x0:x1] = False
        return float(np.abs(cv2.Laplacian(g, cv2.CV_64F))[m].mean())
    ang = np.degrees(Rotation.from_matrix(est.R).magnitude())
    return {"real_frames": n, "real_s_per_frame": seconds / n,
            "real_pan_range_deg": float(ang.max()),
            "real_zoom_range_pct": float(100 * (est.focal_px.max() / est.focal_px.min() - 1)),
            "real_flagged_frames": int(est.flagged.sum()),
            "real_model_residual_px": float(np.nanmedian(est.residual_px)),
            "real_background_sharpness_raw": sharp(raw), "real_background_sharpness_warped": sharp(stab),
            "real_focal_source": est.focal_source, "real_warnings": " | ".join(est.warnings)}


if __name__ == "__main__":
    sys.exit(main())
