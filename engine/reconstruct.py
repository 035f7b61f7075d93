"""From 2D joints on every frame to a valid 3D skeleton on every frame (paper sections 6-7).

:func:`reconstruct` chains Taylor lifting of the annotated keyframes (:mod:`engine.lift`), the
smooth representative reconstruction (:mod:`engine.interpolate`) and the fit to the 2D joints
with outlier handling (:mod:`engine.refine`), and returns the arrays of :mod:`engine.results`.

Projection.  Pixels are first centred on the image centre (``annotations.image_size``; when
unknown, the median of all 2D joints), so that under the scaled orthographic model
``pixel = scale_t * (x, y) + principal_point`` a change of scale (the person walking towards the
camera) does not move the root.  ``principal_point (2,)`` is stored with the result (an extra
array; readers that do not know it lose nothing).

Per-frame status (:data:`engine.results.STATUS_NAMES`), first match wins:
``missing_2d`` no 2D joint at all (the pose is the smooth interpolation from the keyframes,
carried by the fit's smoothness and prior); ``outlier_replaced`` at least a third of the frame's
2D joints were rejected as outliers and the pose follows its neighbours; ``control_point`` a
control point of the upper or lower body; ``refined`` fitted to its 2D joints (``interpolated``
instead when ``solver="none"``).
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .interpolate import interpolate, link_quaternions
from .lift import check_lengths, lift
from .limb_lengths import estimate_from_2d
from .progress import report, scaled
from .refine import refine
from .results import STATUS_NAMES, validate
from .skeleton import J, JOINT_NAMES, LINKS, ROOT, default_limb_lengths

SOLVERS = ("lsq", "paper", "none")
LIFTS = ("taylor", "map")
LENGTHS = ("annotation", "table", "footage")
CLICK_NOISE = 0.02
"""Assumed click noise on keyframes (standard deviation per coordinate) as a fraction of the
figure's image height: the noise of :func:`engine.lift.lift`'s Bayesian lift.
Where a joint centre lies inside a limb is itself uncertain by about a third of the limb's
width, ~3 cm on a 1.7 m body (1.8%), and joints hidden behind the body are guessed; 2 px on
a 150 px figure (the simulated annotator's visible joints) is 1.3%."""
OUTLIER_FRAME_SHARE = 1.0 / 3.0
"""Share of a frame's 2D joints that must be rejected for the frame to count as replaced."""
STATUS = {name: i for i, name in enumerate(STATUS_NAMES)}


def _check_inputs(joints_2d, confidence):
    x2 = np.asarray(joints_2d, dtype=np.float64)
    if x2.ndim != 3 or x2.shape[1:] != (J, 2):
        raise EngineError(f"2D joints have shape {x2.shape}, expected (N, {J}, 2)")
    n = x2.shape[0]
    if n == 0:
        raise EngineError("no frames to reconstruct")
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.shape != (n, J):
        raise EngineError(f"confidence has shape {conf.shape}, expected ({n}, {J})")
    # A NaN joint or confidence is a missing joint: the method copes (section 7).
    conf = np.where(np.isfinite(conf) & np.isfinite(x2).all(-1), np.clip(conf, 0.0, None), 0.0)
    return x2, conf


def _key_poses(annotations, keyframes, n, lengths, centre, click_noise, method="taylor", prior=None):
    """Lift the annotated frames used by either keyframe set; errors name frame and joint."""
    ann_frames = np.asarray(annotations.frames, dtype=np.int64)
    used = []
    for part in ("upper", "lower"):
        if part not in keyframes:
            raise EngineError(f"keyframes must give an 'upper' and a 'lower' KeyframeSet, missing {part!r}")
        ks = keyframes[part]
        for f in np.asarray(ks.frames):
            if not 0 <= f < n:
                raise EngineError(f"{part} keyframe {int(f)} is outside the video (frames 0..{n - 1})")
            if f not in ann_frames:
                raise EngineError(f"{part} keyframe {int(f)} has no annotation")
        used.append(np.asarray(ks.frames, dtype=np.int64))
    frames = np.unique(np.concatenate(used))
    rows = np.searchsorted(ann_frames, frames)
    x = np.asarray(annotations.joints, dtype=np.float64)[rows] - centre
    depth = np.asarray(annotations.depth)[rows]
    figure = np.ptp(x[..., 1], axis=1) if len(x) else np.zeros(0)   # head-to-foot extent, px
    noise = float(click_noise) * np.nan_to_num(figure)
    if method == "map":
        from .keypose_lift import lift_map
        return (frames,) + lift_map(x, depth, lengths, noise, frames, prior)
    joints_3d, s = lift(x, depth, lengths, frames=frames, noise_px=noise)
    return frames, joints_3d, s, lengths, {}


def _prior_terms(lift, prior, lift_info) -> tuple:
    """The pose prior as a residual block of the refinement, when the key poses used it."""
    if lift != "map" or str(lift_info.get("lift_method", "")) != "map":
        return ()
    from .prior.term import PosePriorTerm
    return (PosePriorTerm(prior),)      # loaded by _loaded_prior: the key poses used it


def _loaded_prior(prior):
    """The prior read once for the key poses and the refinement; as given when it cannot be
    read (the MAP lift then warns and falls back to Taylor's rule)."""
    from .prior import model
    if isinstance(prior, model.PosePrior):
        return prior
    try:
        return model.load(prior)
    except EngineError:
        return prior


def _lengths(choice, annotations, x2, conf, fps):
    """(L,) limb lengths and the source used (see :func:`reconstruct`'s ``lengths``)."""
    if choice is None:
        choice = "annotation" if getattr(annotations, "limb_lengths", None) is not None else "footage"
    if isinstance(choice, str):
        if choice == "annotation":
            return check_lengths(annotations.lengths()), choice
        if choice == "table":
            return default_limb_lengths(), choice
        if choice == "footage":
            both = (conf[:, LINKS[:, 0]] > 0) & (conf[:, LINKS[:, 1]] > 0)
            if not both.any():
                # No link seen on any frame (e.g. no 2D at all): nothing to measure, and the
                # method still copes from the keyframes, so the annotation's/table's lengths.
                return check_lengths(annotations.lengths()), "annotation"
            return check_lengths(estimate_from_2d(x2, conf, fps)[0]), choice
        raise EngineError(f"unknown lengths {choice!r}; choose one of {LENGTHS} or give (L,) lengths")
    return check_lengths(choice), "given"


def _centre(annotations, x2, conf):
    size = getattr(annotations, "image_size", None)
    if size is not None:
        return 0.5 * np.asarray(size, dtype=np.float64)
    valid = conf > 0
    if not valid.any():
        raise EngineError("no frame has any 2D joint (all confidences are 0)")
    return np.median(x2[valid], axis=0)


def reconstruct(joints_2d, confidence, keyframes, annotations, solver="lsq", T=None, fps=None,
                click_noise=CLICK_NOISE, lengths=None, progress=None, lift="taylor", prior=None,
                refine_prior: bool = True) -> dict:
    """3D motion for every frame.

    Parameters
    ----------
    joints_2d : ndarray of shape (N, J, 2)
        2D joints of every frame, pixels (x, y) from the top-left; NaN allowed where
        ``confidence`` is 0 (a NaN with positive confidence is treated as missing).
    confidence : ndarray of shape (N, J)
        In [0, 1]; 0 = missing.
    keyframes : dict
        ``{"upper": KeyframeSet, "lower": KeyframeSet}`` (:mod:`engine.keyframes`).
    annotations : engine.annotations.Annotations
        Every keyframe of both sets annotated on all joints with all depth flags.
    solver : {"lsq", "paper", "none"}
        Refinement (:mod:`engine.refine`); "none" returns the smooth estimate.
    T : int, optional
        Largest gap between control points; default each KeyframeSet's ``T``.
    fps : float, optional
        Frame rate (sets the smoothing); default :data:`engine.refine.DEFAULT_FPS`.
    click_noise : float
        Keyframe click noise as a fraction of the figure's height (:data:`CLICK_NOISE`);
        0 for exact annotations (Taylor's exact scale bound).
    lengths : {"annotation", "table", "footage"} or array_like of shape (L,), optional
        Relative limb lengths: the annotation's (the table where it gives none; the behaviour
        before this option), the anthropometric table, or estimated from ``joints_2d`` itself
        (:func:`engine.limb_lengths.estimate_from_2d`, blended with the table where evidence is
        thin).  Default: "annotation" if the annotation gives lengths, else "footage"
        (BENCHMARKS.md, "Limb lengths").
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    lift : {"taylor", "map"}
        Key poses by Taylor's rule (Bayesian with ``click_noise``; the paper's method), or all
        together as one MAP problem under the pose prior (:mod:`engine.keypose_map`; the
        person's limb lengths are then solved too), the prior then also one residual block of
        the lsq refinement (:mod:`engine.prior.term`).  A prior that cannot be loaded falls
        back to Taylor's rule with a warning (``lift_warning`` in the result).
    prior : path-like or engine.prior.model.PosePrior, optional
        The prior of ``lift="map"``; default the committed ``engine/data/pose_prior.npz``.
    refine_prior : bool
        With ``lift="map"``, the prior is also a residual block of the refinement (False: only
        the key poses use it; for the ablation in BENCHMARKS.md).

    Returns
    -------
    dict
        The :mod:`engine.results` arrays: ``joint_names``, ``joints_3d (N, J, 3)``,
        ``joints_2d``, ``confidence``, ``annotated_frames (K,)``, ``link_quats (N, L, 4)``,
        ``root (N, 3)``, ``scale (N,)``, ``status (N,)``, ``keyframes_upper``,
        ``keyframes_lower``, ``assign_upper``, ``assign_lower``, ``limb_lengths (L,)``,
        ``fps`` (if given), plus ``initial_joints_3d (N, J, 3)`` (the smooth estimate before
        refinement), ``outlier (N, J)`` (2D joints rejected) and ``principal_point (2,)``;
        with ``lift="map"`` also ``lift_method`` ("map", or "taylor" after a fallback),
        ``check_flags`` ("frame link" of the person's flags the prior strongly doubts) and
        ``lift_warning`` (why it fell back), and ``limb_lengths`` are the person's as solved.

    Raises
    ------
    EngineError
        Bad shapes, unknown solver, a keyframe outside the video or without annotation, an
        annotation missing a joint or depth flag (naming frame and joint/link), bad lengths.
    """
    if solver not in SOLVERS:
        raise EngineError(f"unknown solver {solver!r}; choose one of {SOLVERS}")
    x2, conf = _check_inputs(joints_2d, confidence)
    n = x2.shape[0]
    lengths, _ = _lengths(lengths, annotations, x2, conf, fps)
    centre = _centre(annotations, x2, conf)
    xc = x2 - centre

    report(progress, 0, 100, "3D key poses")
    if lift not in LIFTS:
        raise EngineError(f"unknown lift {lift!r}; choose one of {LIFTS}")
    if lift == "map":
        prior = _loaded_prior(prior)
    key_frames, key_3d, key_s, lengths, lift_info = _key_poses(
        annotations, keyframes, n, lengths, centre, click_noise, lift, prior)
    report(progress, 5, 100, "interpolating key poses")
    smooth = interpolate(xc, conf, keyframes, key_frames, key_3d, key_s, lengths, T=T)
    report(progress, 15, 100, "interpolating key poses")

    has_2d = (conf > 0).any(axis=1)
    outlier = np.zeros((n, J), bool)
    if solver == "none" or not has_2d.any():
        joints_3d, scale = smooth.joints_3d, smooth.scale
    else:
        fit = refine(smooth.joints_3d, xc, conf, lengths, solver=solver, fps=fps,
                     progress=scaled(progress, 0.15, 0.95, 100), extra_terms=_prior_terms(lift if refine_prior else "taylor", prior, lift_info))
        joints_3d, scale, outlier = fit["joints_3d"], fit["scale"], fit["outlier"]
    report(progress, 95, 100, "link rotations")

    status = np.full(n, STATUS["interpolated" if solver == "none" else "refined"], np.int8)
    status[smooth.any_control] = STATUS["control_point"]
    n_valid = (conf > 0).sum(axis=1)
    replaced = outlier.sum(axis=1) >= np.maximum(1, OUTLIER_FRAME_SHARE * n_valid)
    status[replaced & has_2d] = STATUS["outlier_replaced"]
    status[~has_2d] = STATUS["missing_2d"]

    out_2d = np.where(conf[..., None] > 0, x2, np.nan)
    result = {
        "joint_names": np.array(JOINT_NAMES),
        "joints_3d": joints_3d,
        "joints_2d": out_2d,
        "confidence": conf,
        "annotated_frames": np.asarray(annotations.frames, dtype=np.int64),
        "link_quats": link_quaternions(joints_3d),
        "root": joints_3d[:, ROOT].copy(),
        "scale": np.asarray(scale, dtype=np.float64),
        "status": status,
        "keyframes_upper": np.asarray(keyframes["upper"].frames, dtype=np.int64),
        "keyframes_lower": np.asarray(keyframes["lower"].frames, dtype=np.int64),
        "assign_upper": np.asarray(keyframes["upper"].assign, dtype=np.int64),
        "assign_lower": np.asarray(keyframes["lower"].assign, dtype=np.int64),
        "limb_lengths": lengths,
        "initial_joints_3d": smooth.joints_3d,
        "outlier": outlier,
        "principal_point": centre,
    }
    result.update(lift_info)
    if fps is not None:
        result["fps"] = np.float64(fps)
    for key in ("joints_3d", "initial_joints_3d", "link_quats", "scale", "root"):
        if not np.isfinite(result[key]).all():
            raise EngineError(f"reconstruction produced non-finite {key}; please report this input")
    report(progress, 100, 100, "done")
    return validate(result, "reconstruction")
