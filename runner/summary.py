"""What a run shows: headline figures, the keyframe contact sheet, report.html, placements.

The placements put the reconstruction where a camera sees it (the verification render and
the keyed armature of ``scene.blend``); ``result.npz`` keeps the engine's own numbers.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..engine import EngineError
from .settings import Outcome, Settings


def headline_metrics(m: dict, per_frame: dict) -> dict:
    """The figures the demo prints, from :func:`engine.evaluate.evaluate`'s dict."""
    out = {}
    for want, key in (("pa_mpjpe_mm", "pa_mpjpe_mm"), ("mpjpe_mm", "mpjpe_mm"), ("pck_10", "pck_10"),
                      ("reference_view_error", "ref_error_height")):
        if isinstance(m.get(key), (int, float)):
            out[want] = float(m[key])
    if "keyframe interpolation only" in per_frame:
        out["pa_mpjpe_interpolation_mm"] = float(np.nanmean(per_frame["keyframe interpolation only"]))
    from .lift_compare import TAYLOR_REFINED
    if TAYLOR_REFINED in per_frame:       # the old lift beside the new one
        out["pa_mpjpe_taylor_lift_mm"] = float(np.nanmean(per_frame[TAYLOR_REFINED]))
        out["pa_mpjpe_map_lift_mm"] = float(np.nanmean(per_frame["refined"]))
    return out


def jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


# ------------------------------------------------------------------------------ pictures
def write_keyframe_sheet(source, analysis, parts: dict, path: Path) -> Path:
    """Contact sheet of every keyframe to annotate (both parts), captioned with its video frame.

    Drawn by :func:`engine.pictures.contact_sheet`, the same picture the panel shows.
    """
    from ..engine import pictures
    frames = np.array(sorted(parts), np.int64)
    loc = analysis.localisation
    # The picture numbers frames from the run's first; captions add the video's own number
    # when the run is a sub-range, and which part chose the keyframe.
    which = {("upper",): "upper", ("lower",): "lower"}
    captions = [(f"v{int(f) + source.start} " if source.start else "") + which.get(tuple(parts[int(f)]), "both")
                for f in frames]
    pictures.contact_sheet(source, frames, np.asarray(loc.head), np.asarray(loc.feet), path, captions=captions)
    return path


def write_report(settings: Settings, source, analysis, arrays: dict, outcome: Outcome,
                 per_frame: dict, sheet_path: Path, truth: dict = None) -> Path:
    """``report.html`` from what the run holds (``truth``: the run's scene truth, its frames)."""
    from . import report
    pics = {k: Path(v) for k, v in (getattr(analysis, "pictures", None) or {}).items() if Path(v).exists()}
    matrices = {f"{part} body D": pics[f"matrix_{part}"] for part in ("upper", "lower") if f"matrix_{part}" in pics}
    occurrence = {f"{part} body ({len(getattr(analysis, part).frames)} keyframes)": pics[f"occurrence_{part}"]
                  for part in ("upper", "lower") if f"occurrence_{part}" in pics}
    sheets = {"keyframes annotated, both parts": sheet_path} if sheet_path.exists() else {}
    h = outcome.headline
    headline = {"video": str(settings.video), "frames": f"{h.get('frames')} (from video frame {source.start})",
                "keyframes annotated": f"{h.get('keyframes')} (upper {h.get('keyframes_upper')}, lower "
                                       f"{h.get('keyframes_lower')}), {100 * h.get('annotated_share', 0):.2f}% of frames"}
    if "check these depth flags" in h:      # the person's flags that the pose prior doubts
        headline["check these depth flags"] = h["check these depth flags"]
    if "pa_mpjpe_mm" in h:
        headline["PA-MPJPE"] = f"{h['pa_mpjpe_mm']:.1f} mm"
    if "pa_mpjpe_interpolation_mm" in h:
        headline["PA-MPJPE of the keyframe interpolation alone"] = f"{h['pa_mpjpe_interpolation_mm']:.1f} mm"
    if "pa_mpjpe_taylor_lift_mm" in h:
        headline["PA-MPJPE per frame, MAP lift (new) / Taylor lift (old)"] = (
            f"{h['pa_mpjpe_map_lift_mm']:.1f} / {h['pa_mpjpe_taylor_lift_mm']:.1f} mm (same 2D joints)")
    if "mpjpe_mm" in h:
        headline["sequence MPJPE (one scale, pelvis aligned)"] = f"{h['mpjpe_mm']:.1f} mm"
    if "reference_view_error" in h:
        headline["reference-view error"] = f"{h['reference_view_error']:.4f} of the person's height"
    headline["wall time"] = f"{h.get('wall_time_s', 0):.1f} s  (" + ", ".join(
        f"{k} {v:.1f}" for k, v in outcome.timings.items() if k != "total") + ")"
    headline["options"] = (f"alpha {settings.alpha}, T {getattr(analysis.upper, 'T', settings.T)}, beta upper "
                           f"{analysis.upper.beta:.4g} / lower {analysis.lower.beta:.4g}, "
                           f"{'one keyframe set for both parts' if settings.shared_keyframes else 'keyframes per part'}, "
                           f"solver {settings.solver}, lift {settings.lift}")
    for name, p in sorted(outcome.paths.items()):
        headline[f"file: {name}"] = str(Path(p).resolve())
    notes = list(getattr(analysis, "warnings", []) or []) + [f"not written: {m}" for m in h.get("not_written", [])]
    verify = outcome.paths.get("verify_sheet")
    check = outcome.paths.get("check_sheet")
    extra = [("The 3D from the side and from above",
              "Input frame with its 2D joints | the reconstruction seen from the person's side | seen from "
              "above, one scale for the clip: depth errors (a knee toward the camera, a limb flipped front to "
              "back) that the input view cannot show.", [(Path(check), "check views")])] \
        if check and Path(check).exists() else []
    from ..engine.path_picture import world_path_section   # the path seen from above
    extra += world_path_section(arrays, truth)
    return report.build_report(settings.out / "report.html", title=f"Keypose Mocap: {settings.video.name}",
                               headline=headline, matrices=matrices, occurrence=occurrence, keyframe_sheets=sheets,
                               per_frame_error=per_frame or None,
                               annotated_frames=np.asarray(arrays.get("annotated_frames", [])),
                               confidence=arrays.get("confidence"),
                               verify_sheet=Path(verify) if verify and Path(verify).exists() else None, notes=notes,
                               extra=extra)


# ------------------------------------------------------------------------------ reference camera
def place_at_truth(result: dict, truth: dict) -> np.ndarray:
    """The reconstruction as the reference-view error sees it: one global scale, true pelvis.

    The same alignment :func:`engine.evaluate.evaluate` uses for ``ref_error_height``
    (:func:`engine.metrics.global_scale`, pelvis at the truth's in every frame), so the
    verification render shows exactly what that figure measures.

    Returns
    -------
    ndarray of shape (N, J, 3), the main camera's frame, metres
    """
    from ..engine import metrics
    from ..engine.skeleton import ROOT
    x3 = np.asarray(result["joints_3d"], float)
    cam = np.asarray(truth["joints_cam"], float)
    scale = metrics.global_scale(x3, cam)
    return scale * metrics.root_relative(x3) + cam[:, ROOT:ROOT + 1]


# The placement is engine maths (engine/placement.py); the batch and the panel import it here.
from ..engine.placement import place_in_camera  # noqa: E402,F401


