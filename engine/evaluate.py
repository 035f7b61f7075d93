"""Score a result against a scene's truth: ``python -m engine.evaluate --truth T --result R``.

:func:`evaluate` is what stages and the benchmark call; the command prints a table and
writes the same figures as JSON.  Bad input (a missing file, other frame counts or joints)
is an :class:`engine.EngineError`; the command then prints it and exits with status 2.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from . import EngineError
from . import metrics as M
from .fileio import atomic_write_json, load_npz
from .results import validate as validate_result
from .skeleton import J, JOINT_NAMES, LINK_NAMES

TRUTH_REQUIRED = ("joints_cam", "joints_cam_ref", "joints_2d", "joints_2d_ref", "visible",
                  "K", "R", "K_ref", "R_ref", "height_px", "fps")
PCK_FRACTIONS = (0.05, 0.10)


def load_truth(path) -> dict:
    """Read and check ``truth.npz`` (see ARCHITECTURE.md, "Scene truth"); errors name the file."""
    from .truth import validate_truth
    return validate_truth(load_npz(path, "truth"), str(path))


def _check_truth(truth: dict, source: str) -> int:
    missing = [k for k in TRUTH_REQUIRED if k not in truth]
    if missing:
        raise EngineError(f"{source}: missing array(s) {missing}")
    if "joint_names" in truth:
        names = [str(n) for n in truth["joint_names"]]
        if names != list(JOINT_NAMES):
            raise EngineError(f"{source}: joint_names {names} are not the canonical {J} joints")
    n = np.asarray(truth["joints_cam"]).shape[0]
    shapes = {"joints_cam": (n, J, 3), "joints_cam_ref": (n, J, 3), "joints_2d": (n, J, 2),
              "joints_2d_ref": (n, J, 2), "visible": (n, J), "K": (n, 3, 3), "R": (n, 3, 3),
              "K_ref": (n, 3, 3), "R_ref": (n, 3, 3), "height_px": (n,)}
    for key, shape in shapes.items():
        got = np.asarray(truth[key]).shape
        if got != shape:
            raise EngineError(f"{source}: {key} has shape {got}, expected {shape}")
    for key in ("joints_cam", "joints_cam_ref", "joints_2d", "joints_2d_ref"):
        bad = np.argwhere(~np.isfinite(np.asarray(truth[key], np.float64)).all(axis=-1))
        if bad.size:
            f, j = bad[0]
            raise EngineError(f"{source}: {key} is not finite at frame {f}, joint {JOINT_NAMES[j]}")
    if not (np.asarray(truth["height_px"]) > 0).all():
        f = int(np.flatnonzero(~(np.asarray(truth["height_px"]) > 0))[0])
        raise EngineError(f"{source}: height_px must be > 0 (frame {f})")
    return n


def evaluate(truth: dict, result: dict, per_frame: bool = False,
             truth_source: str = "truth", result_source: str = "result") -> dict:
    """Every metric of a result against a scene's truth.

    Parameters
    ----------
    truth : dict of arrays
        As in ``truth.npz``: ``joints_cam (N, J, 3)`` m, ``joints_cam_ref``, ``joints_2d``,
        ``joints_2d_ref (N, J, 2)`` px, ``visible (N, J)``, ``K, R, K_ref, R_ref (N, 3, 3)``,
        ``height_px (N,)``, ``fps``.
    result : dict of arrays
        As in ``result.npz`` (:mod:`engine.results`): ``joints_3d (N, J, 3)`` in the main
        camera's frame, ``joints_2d (N, J, 2)``, ``annotated_frames (K,)``, optionally
        ``confidence (N, J)``.
    per_frame : bool
        Also return per-frame lists (for plots).

    Returns
    -------
    dict
        JSON-ready figures; ``None`` where a figure is undefined (e.g. no 2D at all).

    Raises
    ------
    EngineError
        Missing arrays, other frame counts or joints, annotated frames out of range.
    """
    n = _check_truth(truth, truth_source)
    validate_result(result, result_source)
    pred = np.asarray(result["joints_3d"], np.float64)
    if pred.shape[0] != n:
        raise EngineError(f"{result_source} has {pred.shape[0]} frames but {truth_source} has {n}")
    cam = np.asarray(truth["joints_cam"], np.float64)
    fps = float(np.asarray(truth["fps"]))

    # 3D in the main camera's frame.
    pa = M.pa_mpjpe(pred, cam)
    scale = M.global_scale(pred, cam)
    mp = M.mpjpe_scaled(pred, cam, scale)
    # The same with the truth turned into the ray frame (see metrics.ray_frame_rotation):
    # what MPJPE would be if the orthographic model's off-axis tilt were not counted.
    cam_ray = np.einsum("nab,njb->nja", M.ray_frame_rotation(cam), M.root_relative(cam))
    scale_ray = M.global_scale(pred, cam_ray)
    mp_ray = M.mpjpe_scaled(pred, cam_ray, scale_ray)
    scaled = scale * M.root_relative(pred)
    acc = M.acceleration_error(scaled, M.root_relative(cam)) * M.MM_PER_M    # mm / frame^2
    acc[:, M.ROOT] = np.nan        # zero by construction after pelvis alignment, as in MPJPE
    depth_acc, depth_n = M.depth_order_accuracy(pred, cam)
    cv = M.bone_length_cv(pred)

    # 2D in the main view, on the joints the result has (confidence > 0).
    conf = np.asarray(result["confidence"]) > 0 if "confidence" in result else None
    err2d = M.pixel_errors(result["joints_2d"], truth["joints_2d"], conf)
    height = np.asarray(truth["height_px"], np.float64)
    visible = np.asarray(truth["visible"], bool)

    ref_err, ref_height, ref_frac = _reference_view(pred, scale, truth, height, cam)
    ann = _annotated_frames(result, n, result_source)

    off = M.off_axis_angle(cam)
    out = {
        "frames": int(n),
        "fps": fps,
        "pa_mpjpe_mm": M.nanmean(pa),
        "mpjpe_mm": M.nanmean(mp),
        "mpjpe_ray_mm": M.nanmean(mp_ray),
        "global_scale": scale,
        "error_2d_px": M.nanmean(err2d),
        "error_2d_visible_px": M.nanmean(np.where(visible, err2d, np.nan)),
        "error_2d_hidden_px": M.nanmean(np.where(~visible, err2d, np.nan)),
        **{f"pck_{round(f * 100)}": _none(M.pck(err2d, height, f)) for f in PCK_FRACTIONS},
        "coverage_2d": float(np.isfinite(err2d).mean()),
        "ref_error_height": M.nanmean(ref_frac),
        "ref_error_px": M.nanmean(ref_err),
        **{f"ref_pck_{round(f * 100)}": _none(M.pck(ref_err, ref_height, f)) for f in PCK_FRACTIONS},
        "bone_cv_mean": float(cv.mean()),
        "bone_cv_max": float(cv.max()),
        "bone_cv_max_link": LINK_NAMES[int(cv.argmax())],
        "accel_error_mm_per_frame2": M.nanmean(acc),
        "accel_error_m_per_s2": None if acc.size == 0 else M.nanmean(acc) / M.MM_PER_M * fps ** 2,
        "depth_order_accuracy": _none(depth_acc),
        "depth_order_links_counted": depth_n,
        "annotated_frames": int(ann.size),
        "annotated_share": float(ann.size / n),
        "off_axis_deg_mean": float(off.mean()),
        "off_axis_deg_max": float(off.max()),
        "per_joint": {
            "pa_mpjpe_mm": _by_name(pa, JOINT_NAMES),
            "mpjpe_mm": _by_name(mp, JOINT_NAMES),
            "error_2d_px": _by_name(err2d, JOINT_NAMES),
            "ref_error_height": _by_name(ref_frac, JOINT_NAMES),
        },
        "per_link": {"bone_cv": {name: float(v) for name, v in zip(LINK_NAMES, cv)}},
    }
    if per_frame:
        out["per_frame"] = {
            "pa_mpjpe_mm": _rows(pa), "mpjpe_mm": _rows(mp), "error_2d_px": _rows(err2d),
            "ref_error_height": _rows(ref_frac), "off_axis_deg": [float(v) for v in off],
        }
    return out


def _reference_view(pred, scale, truth, height, cam):
    """Reference-view joint errors (px), the person's height there (px), their ratio."""
    ref_px = M.project_to_reference(pred, scale, truth["R"], truth["R_ref"],
                                    np.asarray(truth["joints_cam_ref"])[:, M.ROOT], truth["K_ref"])
    ref_err = M.joint_errors(ref_px, truth["joints_2d_ref"])
    ref_height = M.reference_height(height, cam, truth["K"], truth["joints_cam_ref"], truth["K_ref"])
    return ref_err, ref_height, ref_err / ref_height[:, None]


def _annotated_frames(result, n: int, result_source: str) -> np.ndarray:
    ann = np.unique(np.asarray(result["annotated_frames"]).astype(np.int64).ravel())
    if ann.size and (ann.min() < 0 or ann.max() >= n):
        bad = int(ann[(ann < 0) | (ann >= n)][0])
        raise EngineError(f"{result_source}: annotated frame {bad} is outside 0..{n - 1}")
    return ann


def _none(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _by_name(err: np.ndarray, names) -> dict:
    """Mean over frames per column, None for a column with no finite entry."""
    return {name: M.nanmean(err[:, j]) for j, name in enumerate(names)}


def _rows(err: np.ndarray) -> list:
    return [M.nanmean(row) for row in err]


_TABLE = (
    ("PA-MPJPE", "pa_mpjpe_mm", "mm", "{:.1f}"),
    ("MPJPE (pelvis, global scale)", "mpjpe_mm", "mm", "{:.1f}"),
    ("MPJPE in the ray frame", "mpjpe_ray_mm", "mm", "{:.1f}"),
    ("global scale", "global_scale", "truth unit / result unit", "{:.4g}"),
    ("2D error", "error_2d_px", "px", "{:.2f}"),
    ("2D error, visible joints", "error_2d_visible_px", "px", "{:.2f}"),
    ("2D error, hidden joints", "error_2d_hidden_px", "px", "{:.2f}"),
    ("PCK @ 5% height", "pck_5", "share", "{:.3f}"),
    ("PCK @ 10% height", "pck_10", "share", "{:.3f}"),
    ("2D coverage", "coverage_2d", "share", "{:.3f}"),
    ("reference-view error", "ref_error_height", "x height", "{:.4f}"),
    ("reference-view error", "ref_error_px", "px", "{:.2f}"),
    ("reference PCK @ 5% height", "ref_pck_5", "share", "{:.3f}"),
    ("reference PCK @ 10% height", "ref_pck_10", "share", "{:.3f}"),
    ("bone length CV, mean", "bone_cv_mean", "", "{:.4f}"),
    ("bone length CV, max", "bone_cv_max", "", "{:.4f}"),
    ("  worst link", "bone_cv_max_link", "", "{}"),
    ("acceleration error", "accel_error_mm_per_frame2", "mm/frame^2", "{:.2f}"),
    ("acceleration error", "accel_error_m_per_s2", "m/s^2", "{:.2f}"),
    ("depth order right", "depth_order_accuracy", "share", "{:.3f}"),
    ("annotated frames", "annotated_frames", "", "{}"),
    ("annotated share", "annotated_share", "share", "{:.4f}"),
    ("off-axis angle, mean / max", "off_axis_deg_mean", "deg", "{:.2f}"),
)


def format_table(figures: dict) -> str:
    """A readable two-column table of :func:`evaluate`'s figures."""
    lines = [f"{'metric':<32s} {'value':>16s}  unit", "-" * 64]
    for label, key, unit, fmt in _TABLE:
        value = figures.get(key)
        text = "n/a" if value is None else fmt.format(value)
        if key == "off_axis_deg_mean":
            text = f"{value:.2f} / {figures['off_axis_deg_max']:.2f}"
        lines.append(f"{label:<32s} {text:>16s}  {unit}".rstrip())
    lines.append(f"({figures['frames']} frames at {figures['fps']:g} fps)")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m engine.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--truth", required=True, help="truth.npz of a scene")
    parser.add_argument("--result", required=True, help="result.npz of a run")
    parser.add_argument("--json", help="write the figures here as JSON")
    parser.add_argument("--per-frame", action="store_true", help="include per-frame lists in the JSON")
    args = parser.parse_args(argv)
    from .results import load as load_result
    try:
        truth = load_truth(args.truth)
        result = load_result(args.result)
        figures = evaluate(truth, result, per_frame=args.per_frame,
                           truth_source=args.truth, result_source=args.result)
    except EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_table(figures))
    if args.json:
        atomic_write_json(args.json, figures)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
