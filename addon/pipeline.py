"""The batch run as plain steps, without bpy: settings, output-folder rules, the two phases.

:func:`run` drives the engine stages in the order the panel does (analyse, annotate,
transfer, reconstruct, evaluate, report) and leaves what needs Blender (the keyed armature
in ``scene.blend``, ``motion.bvh``, the verification renders) to a ``blender_steps``
callable that :mod:`addon.batch` passes in.  Every failure the person can fix is a
:class:`BatchError` carrying one of the documented exit codes:

====  ========================================================================
code  meaning
====  ========================================================================
0     done: result.npz, scene.blend, motion.bvh, verify/, report.html written
1     internal error (a bug: the traceback is printed)
2     bad input: missing or unreadable video, annotations, truth or camera; bad option
3     annotations needed (phase one): the set-up marks or the keyframes are to be
      annotated in the annotation file, whose template was written
4     the output folder holds another run's results (use ``--overwrite``)
5     the annotation file does not cover the keyframes this run chose; the missing
      frames are named and ``annotations.todo.json`` lists them
130   cancelled (Ctrl+C)
====  ========================================================================

Frame numbers in the annotation file are those of the whole video (or image folder);
with ``--frames A:B`` the run works on rows ``0 .. B-A-1`` internally (result arrays are
rows of the range; ``result.npz`` holds ``first_frame = A``).
"""
from __future__ import annotations

import copy
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..engine import EngineError, annotations as annotations_io, results
from ..engine.fileio import atomic_write_json, backup

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_ANNOTATE = 3
EXIT_OUTPUT_BUSY = 4
EXIT_KEYFRAMES_MISSING = 5
EXIT_CANCELLED = 130

RUN_FILE = "run.json"
RUN_FORMAT = "keypose-batch-run"
# Everything a run writes into its folder; --overwrite removes exactly these (never the
# annotation file, wherever it is).
OUTPUT_FILES = ("result.npz", "scene.blend", "scene.blend1", "motion.bvh", "report.html", "metrics.json",
                "keyframes.png", "annotations.todo.json", RUN_FILE)
OUTPUT_DIRS = ("verify", "cache")


class BatchError(Exception):
    """A failure the person can act on; ``code`` is the process exit code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


@dataclass
class Settings:
    """What one batch run is asked to do (the command line, parsed).

    ``frames`` is ``(first, stop)`` in the video's numbering, stop exclusive, or None for all.
    ``truth`` is a scene's ``truth.npz``: the simulated annotator answers from it and the run
    is scored against it.  ``fps`` overrides the video's frame rate (image folders have none
    and are read at 30): it sets T and the refinement's smoothing.  ``reference_camera`` is a
    JSON of K, R, t, a ``truth.npz``, or a ``.blend`` holding a camera.
    """
    video: Path
    out: Path
    annotations: Optional[Path] = None
    alpha: float = 0.95
    T: Optional[int] = None
    beta: Optional[float] = None
    shared_keyframes: bool = False
    solver: str = "lsq"
    reference_camera: Optional[Path] = None
    reference_video: Optional[Path] = None
    truth: Optional[Path] = None
    frames: Optional[tuple] = None
    overwrite: bool = False
    setup_frame: Optional[int] = None
    verify_every: Optional[int] = None
    render: bool = True
    fps: Optional[float] = None
    person_height: float = 1.75
    focal_px: Optional[float] = None

    def __post_init__(self):
        self.video = Path(self.video)
        self.out = Path(self.out)
        if self.annotations is None:
            self.annotations = self.out / "annotations.json"
        self.annotations = Path(self.annotations)
        for name in ("reference_camera", "reference_video", "truth"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, Path(value))

    def identity(self) -> dict:
        """What makes two runs "the same run" for the output-folder rule."""
        return {"video": str(self.video.resolve()),
                "frames": None if self.frames is None else [int(v) for v in self.frames]}


@dataclass
class Outcome:
    """What a run produced: paths, headline figures, per-stage seconds."""
    code: int = EXIT_OK
    message: str = ""
    paths: dict = field(default_factory=dict)
    headline: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def parse_frames(text: str) -> tuple:
    """``"A:B"`` -> ``(A, B)``; ``"A:"`` means to the end. Raises BatchError(2)."""
    try:
        a, b = text.split(":")
        first = int(a) if a.strip() else 0
        stop = int(b) if b.strip() else sys.maxsize
    except ValueError:
        raise BatchError(EXIT_BAD_INPUT, f"--frames: expected A:B (first frame, stop frame), got {text!r}") from None
    if first < 0 or stop <= first:
        raise BatchError(EXIT_BAD_INPUT, f"--frames {text}: need 0 <= A < B")
    return first, stop


# ------------------------------------------------------------------------------ output folder
def check_output_folder(settings: Settings) -> bool:
    """Refuse a folder holding another run's results unless ``overwrite``.

    A folder whose ``run.json`` names the same video and frame range is the same run
    (phase two after phase one, or a rerun) and is reused.  Results with no ``run.json``
    cannot be attributed, so they count as another run's.

    Returns
    -------
    bool
        True when the folder holds another run's results that ``overwrite`` allows to clear
        (:func:`clear_outputs`, called once every input has been checked).

    Raises
    ------
    BatchError
        Code 4 naming the other run, or 2 when ``out`` is a file.
    """
    out = settings.out
    if out.exists() and not out.is_dir():
        raise BatchError(EXIT_BAD_INPUT, f"--out {out}: is a file, not a folder")
    if not out.exists():
        return False
    run_file = out / RUN_FILE
    other = None
    if run_file.exists():
        try:
            doc = json.loads(run_file.read_text())
            if doc.get("format") != RUN_FORMAT:
                raise ValueError("not a run file")
            if doc.get("identity") != settings.identity():
                other = f"a run on {doc['identity'].get('video')} frames {doc['identity'].get('frames')}"
        except (OSError, ValueError, KeyError, AttributeError):
            other = f"an unreadable {RUN_FILE}"
    else:
        present = [n for n in OUTPUT_FILES if (out / n).exists()] + [n for n in OUTPUT_DIRS if (out / n).exists()]
        if present:
            other = f"results of an unknown run ({', '.join(present)})"
    if other is None:
        return False
    if not settings.overwrite:
        raise BatchError(EXIT_OUTPUT_BUSY, f"--out {out}: the folder holds {other}; choose another folder "
                                           f"or pass --overwrite (annotation files are never deleted)")
    return True


def clear_outputs(out: Path, keep: Optional[Path] = None) -> list:
    """Delete the files and folders a run writes (:data:`OUTPUT_FILES`, :data:`OUTPUT_DIRS`).

    ``keep`` (the annotation file) survives even if it lies among them.  Returns what was removed.
    """
    keep = None if keep is None else Path(keep).resolve()
    removed = []
    for name in OUTPUT_FILES:
        p = out / name
        if p.is_file() and p.resolve() != keep:
            p.unlink()
            removed.append(p)
    for name in OUTPUT_DIRS:
        p = out / name
        if p.is_dir():
            if keep is not None and p.resolve() in keep.parents:
                continue
            shutil.rmtree(p)
            removed.append(p)
    return removed


def write_run_file(settings: Settings, phase: str, **extra) -> None:
    atomic_write_json(settings.out / RUN_FILE, {"format": RUN_FORMAT, "version": 1,
                                                "identity": settings.identity(), "phase": phase,
                                                "written": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})


# ------------------------------------------------------------------------------ inputs
def open_video(settings: Settings):
    """The frame source of the run (sub-range applied). Raises BatchError(2)."""
    from ..engine.frames import open_frames
    if not settings.video.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--video {settings.video}: no such video file or image folder")
    if settings.fps is not None and not (math.isfinite(settings.fps) and settings.fps > 0):
        raise BatchError(EXIT_BAD_INPUT, f"--fps {settings.fps}: must be a positive number of frames per second")
    try:
        return open_frames(settings.video, frames=settings.frames, fps=settings.fps)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"--video: {exc}") from None


def load_truth(path: Path, source) -> dict:
    """The scene truth, rows cut to the source's range. Raises BatchError(2)."""
    from ..engine.evaluate import load_truth as read_truth
    try:
        truth = read_truth(path)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, str(exc)) from None
    for key in ("joints_cam", "joints_2d"):
        if key not in truth:
            raise BatchError(EXIT_BAD_INPUT, f"{path}: not a scene truth (no {key!r})")
    n_total = truth["joints_2d"].shape[0]
    start, stop = source.start, source.start + len(source)
    if stop > n_total:
        raise BatchError(EXIT_BAD_INPUT, f"{path}: the truth has {n_total} frames but the video range "
                                         f"reaches frame {stop - 1}")
    for key, value in list(truth.items()):
        if value.ndim >= 1 and value.shape[0] == n_total and key not in ("joint_names",):
            truth[key] = value[start:stop]
    return truth


def load_annotations(settings: Settings, source) -> Optional[annotations_io.Annotations]:
    """The annotation file if it exists (None otherwise), checked against the video."""
    path = settings.annotations
    if not path.exists():
        return None
    try:
        ann = annotations_io.load(path)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"--annotations: {exc}") from None
    if ann.image_size is not None and tuple(ann.image_size) != tuple(source.size):
        raise BatchError(EXIT_BAD_INPUT, f"{path}: image_size {list(ann.image_size)} does not match the "
                                         f"video's {list(source.size)}")
    return ann


def shift_frames(ann: annotations_io.Annotations, offset: int) -> annotations_io.Annotations:
    """A copy with every frame number (keyframes and set-up) moved by ``offset``."""
    out = copy.deepcopy(ann)
    out.frames = np.asarray(ann.frames, np.int64) + offset
    if out.setup is not None:
        out.setup = dict(out.setup, frame=int(out.setup["frame"]) + offset)
    return out


def annotated_mask(ann: annotations_io.Annotations, complete: bool = False) -> np.ndarray:
    """(K,) bool: keyframes with at least one joint marked (a template row has none).

    With ``complete``, only keyframes with every joint marked and every depth flag given
    (what :func:`engine.reconstruct.reconstruct` needs).
    """
    if not len(ann.frames):
        return np.zeros(0, bool)
    marked = np.isfinite(ann.joints).all(axis=2)
    if complete:
        return marked.all(axis=1) & (np.asarray(ann.depth) != 0).all(axis=1)
    return marked.any(axis=1)


def describe_incomplete(ann: annotations_io.Annotations, frames, offset: int = 0, limit: int = 5) -> str:
    """What is missing on the partly annotated ``frames``: "frame 12: joints l_wrist; depth r_knee-r_ankle"."""
    from ..engine.skeleton import JOINT_NAMES, LINK_NAMES
    parts = []
    for f in list(frames)[:limit]:
        if int(f) not in set(int(v) for v in ann.frames):
            continue
        k = ann.index_of(int(f))
        joints = [JOINT_NAMES[j] for j in np.flatnonzero(~np.isfinite(ann.joints[k]).all(axis=1))]
        links = [LINK_NAMES[i] for i in np.flatnonzero(np.asarray(ann.depth[k]) == 0)]
        what = "; ".join(w for w in (f"joints {', '.join(joints)}" if joints else "",
                                     f"depth flags {', '.join(links)}" if links else "") if w)
        parts.append(f"frame {int(f) + offset}: {what}")
    return " | ".join(parts)


def keyframe_parts(analysis) -> dict:
    """Local keyframe -> list of the parts ("upper", "lower") that chose it."""
    return dict(sorted(analysis.keyframe_parts().items()))


def template(source, base: Optional[annotations_io.Annotations], setup_frame: int,
             keyframes: Optional[dict]) -> annotations_io.Annotations:
    """An annotation document listing what is still to mark, keeping what is marked.

    Parameters
    ----------
    source : FrameSource of the run
    base : existing annotations (video numbering) or None
    setup_frame : frame (video numbering) for the set-up marks when ``base`` has none
    keyframes : {frame (video numbering): parts} to list, or None before the analysis

    Returns
    -------
    Annotations (video numbering); unmarked joints are NaN (written as null); ``setup`` is
    None when the set-up marks are still to place (:func:`save_template` writes them as null).
    """
    from ..engine.skeleton import J, L
    ann = copy.deepcopy(base) if base is not None else annotations_io.Annotations()
    ann.video = str(source.path)
    ann.image_size = tuple(source.size)
    have = set(int(f) for f in ann.frames)
    for frame, parts in (keyframes or {}).items():
        if int(frame) not in have:
            ann.set_keyframe(int(frame), np.full((J, 2), np.nan), np.zeros(L, np.int8), parts)
    return ann


def save_template(ann: annotations_io.Annotations, path: Path, setup_frame: int) -> None:
    """Write a template (backing up a file it replaces); unplaced set-up marks are null.

    :func:`engine.annotations.save` cannot write those (a loaded file must have all three
    marks), and that is the point: a template run again unfilled fails with that message.
    """
    doc = annotations_io.to_dict(ann)
    if doc["setup"] is None:
        doc["setup"] = {"frame": int(setup_frame), **{m: None for m in annotations_io.SETUP_MARKS}}
    backup(path)
    atomic_write_json(path, doc)


# ------------------------------------------------------------------------------ the run
def run(settings: Settings, progress=None, log: Callable[[str], None] = print,
        blender_steps: Optional[Callable] = None) -> Outcome:
    """Run the batch: phase one (analyse, list keyframes) and, when annotated, phase two.

    Parameters
    ----------
    settings : Settings
    progress : ``progress(done, total, label)`` or None, handed to each stage as it is (so
        a console shows each stage's own rate and time left)
    log : where one-line notes go (the analysis' warnings; stderr in the batch)
    blender_steps : ``blender_steps(result_path, settings, source, truth, outcome) -> dict``
        of written paths (scene.blend, motion.bvh, verify sheet); None skips them.

    Returns
    -------
    Outcome
        ``code`` 0, or 3 / 5 when annotation is needed (phase one).

    Raises
    ------
    BatchError
        Bad input (2), busy output folder (4); engine.Cancelled when cancelled.
    """
    t_run = time.monotonic()
    outcome = Outcome()
    timings = outcome.timings

    def timed(name, fn, *args, **kw):
        t0 = time.monotonic()
        try:
            return fn(*args, **kw)
        finally:
            timings[name] = timings.get(name, 0.0) + time.monotonic() - t0

    # Every input is checked before anything in the output folder changes.
    _check_options(settings)
    source = open_video(settings)
    start = source.start
    clear = check_output_folder(settings)
    truth = load_truth(settings.truth, source) if settings.truth is not None else None
    if truth is not None and "fps" in truth and settings.fps is None \
            and abs(float(truth["fps"]) - source.fps) > 1e-3 * source.fps:
        log(f"{settings.truth} was filmed at {float(truth['fps']):g} fps, the video is read at "
            f"{source.fps:g} fps (pass --fps {float(truth['fps']):g} to match it)")
    ref_camera = load_reference_camera(settings.reference_camera, source) if settings.reference_camera else None
    ann_file = load_annotations(settings, source) if truth is None else None
    if clear:
        clear_outputs(settings.out, keep=settings.annotations)
    settings.out.mkdir(parents=True, exist_ok=True)
    write_run_file(settings, "started")

    # --- set-up marks (video numbering in the file, local rows inside).
    setup_frame = start if settings.setup_frame is None else int(settings.setup_frame)
    if not start <= setup_frame < start + len(source):
        raise BatchError(EXIT_BAD_INPUT, f"--setup-frame {setup_frame} is outside the video range "
                                         f"{start}..{start + len(source) - 1}")
    if truth is not None:
        from ..engine import annotate_sim
        local_setup = annotate_sim.setup_marks(truth, setup_frame - start)
        setup = dict(local_setup, frame=int(local_setup.get("frame", setup_frame - start)))
    elif ann_file is not None and ann_file.setup is not None:
        setup = dict(ann_file.setup, frame=int(ann_file.setup["frame"]) - start)
        if not 0 <= setup["frame"] < len(source):
            raise BatchError(EXIT_BAD_INPUT, f"{settings.annotations}: set-up frame {ann_file.setup['frame']} "
                                             f"is outside the video range {start}..{start + len(source) - 1}")
    else:
        save_template(template(source, ann_file, setup_frame, None), settings.annotations, setup_frame)
        write_run_file(settings, "annotate-setup")
        outcome.code = EXIT_ANNOTATE
        outcome.message = (f"Set-up needed: mark the head and both feet on frame {setup_frame} in "
                           f"{settings.annotations} (template written), then run the same command again.")
        return outcome

    # --- phase one: analysis and keyframes.
    from ..engine.analyse import analyse
    cache = settings.out / "cache"
    try:
        analysis = timed("analyse", analyse, source, setup, cache_dir=cache, alpha=settings.alpha, T=settings.T,
                         beta=settings.beta, shared=settings.shared_keyframes, progress=progress)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"analysis: {exc}") from None
    for warning in getattr(analysis, "warnings", None) or []:
        log(f"analysis: {warning}")
    parts = keyframe_parts(analysis)
    needed = np.array(sorted(parts), np.int64)
    outcome.headline.update(frames=len(source), keyframes=len(needed),
                            keyframes_upper=len(analysis.upper.own_frames),
                            keyframes_lower=len(analysis.lower.own_frames))
    sheet_path = settings.out / "keyframes.png"
    timed("report", write_keyframe_sheet, source, analysis, parts, sheet_path)
    outcome.paths["keyframes"] = sheet_path

    if truth is not None:
        from ..engine import annotate_sim
        ann_local = timed("annotate", annotate_sim.simulate, truth, needed, parts=[parts[int(f)] for f in needed],
                          video=str(settings.video))
        ann_local.setup = setup
        ann_local.image_size = tuple(source.size)
        ann_local.video = str(settings.video)
        annotations_io.save(shift_frames(ann_local, start), settings.annotations)
    else:
        ann_video = ann_file if ann_file is not None else annotations_io.Annotations()
        ann_local = shift_frames(ann_video, -start)
        marked = set(int(f) for f in np.asarray(ann_local.frames)[annotated_mask(ann_local)])
        complete = set(int(f) for f in np.asarray(ann_local.frames)[annotated_mask(ann_local, complete=True)])
        missing = [int(f) for f in needed if int(f) not in complete]
        if missing:
            todo = {f + start: parts[f] for f in missing}
            shown = ", ".join(str(f) for f in list(todo)[:30]) + (" ..." if len(todo) > 30 else "")
            if not marked:
                save_template(template(source, ann_file, setup_frame, todo), settings.annotations, setup_frame)
                write_run_file(settings, "annotate-keyframes", keyframes=[int(f) for f in todo])
                outcome.code = EXIT_ANNOTATE
                outcome.message = (f"Phase one done: {len(needed)} keyframes of {len(source)} frames to annotate "
                                   f"(frames {shown}); contact sheet {sheet_path}; mark their joints and depth "
                                   f"flags in {settings.annotations} (template written), then run the same "
                                   f"command again.")
                return outcome
            todo_path = settings.out / "annotations.todo.json"
            save_template(template(source, ann_file, setup_frame, todo), todo_path, setup_frame)
            write_run_file(settings, "annotate-keyframes", keyframes=[int(f) for f in todo])
            outcome.code = EXIT_KEYFRAMES_MISSING
            partial = [f for f in missing if f in marked]
            detail = (f" Partly annotated: {describe_incomplete(ann_local, partial, start)}." if partial else "")
            outcome.message = (f"{settings.annotations} does not fully annotate {len(missing)} of the {len(needed)} "
                               f"keyframes this run chose: frames {shown}.{detail} Nothing was reconstructed. "
                               f"{todo_path} lists them beside your annotations (contact sheet {sheet_path}).")
            return outcome
        if ann_local.setup is None:
            ann_local.setup = setup
    outcome.headline["annotated_share"] = len(needed) / len(source)

    # --- phase two: transfer, reconstruct.
    from ..engine.reconstruct import reconstruct
    from ..engine.transfer import transfer
    try:
        joints_2d, confidence = timed("transfer", transfer, source, analysis, ann_local,
                                      progress=progress)
        result = timed("reconstruct", reconstruct, joints_2d, confidence,
                       {"upper": analysis.upper, "lower": analysis.lower}, ann_local, solver=settings.solver,
                       fps=source.fps, progress=progress)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"reconstruction: {exc}") from None
    arrays = dict(result)
    arrays.setdefault("joints_2d", joints_2d)
    arrays.setdefault("confidence", confidence)
    arrays.setdefault("annotated_frames", np.asarray(ann_local.frames, np.int64))
    arrays.setdefault("limb_lengths", ann_local.lengths())
    arrays["fps"] = np.float64(source.fps)
    arrays["first_frame"] = np.int64(start)
    for part in ("upper", "lower"):
        ks = getattr(analysis, part)
        arrays.setdefault(f"keyframes_{part}", np.asarray(ks.frames, np.int64))
        arrays.setdefault(f"assign_{part}", np.asarray(ks.assign, np.int64))
    arrays.update(timed("world", world_phase, settings, source, analysis, arrays, cache, progress, log))
    result_path = settings.out / "result.npz"
    timed("save", results.save, result_path, **arrays)
    outcome.paths["result"] = result_path

    # --- Blender: armature, BVH, verification renders.
    if blender_steps is not None:
        outcome.paths.update(blender_steps(result_path, settings, source, truth, ref_camera, outcome) or {})

    # --- score against the truth.
    per_frame = {}
    if truth is not None:
        from ..engine import evaluate as evaluate_mod, metrics
        loaded = results.load(result_path)
        outcome.metrics = timed("evaluate", evaluate_mod.evaluate, truth, loaded)
        atomic_write_json(settings.out / "metrics.json", _jsonable(outcome.metrics))
        outcome.paths["metrics"] = settings.out / "metrics.json"
        per_frame["refined"] = np.nanmean(metrics.pa_mpjpe(loaded["joints_3d"], truth["joints_cam"]), axis=1)
        if "initial_joints_3d" in loaded:
            per_frame["keyframe interpolation only"] = np.nanmean(
                metrics.pa_mpjpe(loaded["initial_joints_3d"], truth["joints_cam"]), axis=1)
        outcome.headline.update(_headline_metrics(outcome.metrics, per_frame))

    timings["total"] = time.monotonic() - t_run
    outcome.headline["wall_time_s"] = timings["total"]
    timed("report", write_report, settings, source, analysis, arrays, outcome, per_frame, sheet_path)
    outcome.paths["report"] = settings.out / "report.html"
    write_run_file(settings, "done", headline=_jsonable(outcome.headline), timings=timings)
    return outcome


def world_phase(settings: Settings, source, analysis, arrays: dict, cache: Path, progress, log) -> dict:
    """Camera motion and the world-frame arrays (engine.world); notes go to ``log``."""
    from ..engine.world import world_stage
    try:
        world, notes = world_stage(source, analysis.localisation.bbox, arrays, source.fps,
                                   height_m=settings.person_height, focal_px=settings.focal_px,
                                   cache=cache / "camera-motion.npz", progress=progress)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"world placement: {exc}") from None
    for note in notes:
        log(f"camera: {note}")
    return world


def _check_options(settings: Settings) -> None:
    if not (0.0 < float(settings.alpha) <= 1.0):
        raise BatchError(EXIT_BAD_INPUT, f"--alpha {settings.alpha}: must be in (0, 1]")
    if settings.T is not None and int(settings.T) < 1:
        raise BatchError(EXIT_BAD_INPUT, f"--T {settings.T}: must be at least 1 frame")
    if settings.beta is not None and not (np.isfinite(settings.beta) and settings.beta > 0):
        raise BatchError(EXIT_BAD_INPUT, f"--beta {settings.beta}: must be a positive number")
    if settings.reference_video is not None and not settings.reference_video.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--reference-video {settings.reference_video}: not found")
    if not (np.isfinite(settings.person_height) and 0.5 < settings.person_height < 2.6):
        raise BatchError(EXIT_BAD_INPUT, f"--person-height {settings.person_height}: a standing height "
                                         "in metres, 0.5 to 2.6")
    if settings.focal_px is not None and not (np.isfinite(settings.focal_px) and settings.focal_px > 0):
        raise BatchError(EXIT_BAD_INPUT, f"--focal-px {settings.focal_px}: must be a positive number")


def _headline_metrics(m: dict, per_frame: dict) -> dict:
    """The figures the demo prints, from :func:`engine.evaluate.evaluate`'s dict."""
    out = {}
    for want, key in (("pa_mpjpe_mm", "pa_mpjpe_mm"), ("mpjpe_mm", "mpjpe_mm"), ("pck_10", "pck_10"),
                      ("reference_view_error", "ref_error_height")):
        if isinstance(m.get(key), (int, float)):
            out[want] = float(m[key])
    if "keyframe interpolation only" in per_frame:
        out["pa_mpjpe_interpolation_mm"] = float(np.nanmean(per_frame["keyframe interpolation only"]))
    return out


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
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
                 per_frame: dict, sheet_path: Path) -> Path:
    """``report.html`` from what the run holds."""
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
    if "pa_mpjpe_mm" in h:
        headline["PA-MPJPE"] = f"{h['pa_mpjpe_mm']:.1f} mm"
    if "pa_mpjpe_interpolation_mm" in h:
        headline["PA-MPJPE of the keyframe interpolation alone"] = f"{h['pa_mpjpe_interpolation_mm']:.1f} mm"
    if "mpjpe_mm" in h:
        headline["sequence MPJPE (one scale, pelvis aligned)"] = f"{h['mpjpe_mm']:.1f} mm"
    if "reference_view_error" in h:
        headline["reference-view error"] = f"{h['reference_view_error']:.4f} of the person's height"
    headline["wall time"] = f"{h.get('wall_time_s', 0):.1f} s  (" + ", ".join(
        f"{k} {v:.1f}" for k, v in outcome.timings.items() if k != "total") + ")"
    headline["options"] = (f"alpha {settings.alpha}, T {getattr(analysis.upper, 'T', settings.T)}, beta upper "
                           f"{analysis.upper.beta:.4g} / lower {analysis.lower.beta:.4g}, "
                           f"{'one keyframe set for both parts' if settings.shared_keyframes else 'keyframes per part'}, "
                           f"solver {settings.solver}")
    for name, p in sorted(outcome.paths.items()):
        headline[f"file: {name}"] = str(Path(p).resolve())
    notes = list(getattr(analysis, "warnings", []) or []) + [f"not written: {m}" for m in h.get("not_written", [])]
    verify = outcome.paths.get("verify_sheet")
    return report.build_report(settings.out / "report.html", title=f"Keypose Mocap: {settings.video.name}",
                               headline=headline, matrices=matrices, occurrence=occurrence, keyframe_sheets=sheets,
                               per_frame_error=per_frame or None,
                               annotated_frames=np.asarray(arrays.get("annotated_frames", [])),
                               confidence=arrays.get("confidence"),
                               verify_sheet=Path(verify) if verify and Path(verify).exists() else None, notes=notes,
                               extra=_world_sections(settings, arrays))


def _world_sections(settings: Settings, arrays: dict) -> list:
    """The path-from-above section (engine.path_picture), with the truth's path when given."""
    from ..engine.path_picture import world_path_section
    truth = dict(np.load(settings.truth)) if settings.truth is not None else None
    return world_path_section(arrays, truth)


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


def place_in_camera(result: dict, K: np.ndarray) -> np.ndarray:
    """The reconstruction moved to where the main camera sees the person.

    The result is orthographic: pixel = ``scale * (X, Y) + principal_point``, depth only
    relative.  Read as weak perspective through the main camera's ``K``, the person stands
    at depth ``Z = f / scale`` and the image offset of the principal point from ``K``'s
    centre is ``(pp - c) / scale`` in the same units; joints keep their relative depths.
    That puts the armature in front of the main camera, where a reference camera that
    looks at the person sees it (the verification render); shape and rotations are unchanged.

    Parameters
    ----------
    result : dict with ``joints_3d (N, J, 3)``, ``scale (N,)``, ``principal_point (2,)``
    K : ndarray of shape (N, 3, 3) or (3, 3), the main camera's intrinsics per frame

    Returns
    -------
    ndarray of shape (N, J, 3), the main camera's frame (OpenCV axes), units of the limb lengths
    """
    from ..engine.skeleton import ROOT
    x3 = np.asarray(result["joints_3d"], float)
    n = x3.shape[0]
    K = np.broadcast_to(np.asarray(K, float), (n, 3, 3))
    s = np.asarray(result["scale"], float).reshape(n)
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise EngineError("result: scale must be positive and finite to place it in the camera")
    pp = np.asarray(result.get("principal_point", K[0, :2, 2]), float).reshape(2)
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    offset = np.empty((n, 3))
    offset[:, :2] = (pp[None] - K[:, :2, 2]) / s[:, None]
    offset[:, 2] = f / s - x3[:, ROOT, 2]
    return x3 + offset[:, None, :]



def load_reference_camera(path: Path, source) -> dict:
    """The reference camera (and the main one when known) in one world frame, per frame.

    Accepted:

    * a scene's ``truth.npz``: ``K, R, t`` (main) and ``K_ref, R_ref, t_ref`` (reference),
      world -> camera, per frame, plus ``width``/``height``;
    * a JSON ``{"K": 3x3, "R": 3x3, "t": [3], "width": w, "height": h, "K_main": 3x3}``: the
      reference camera relative to the main camera (``x_ref = R @ x_main + t``; the world is
      then the main camera's frame); ``R``/``t`` may also be per frame, ``(N, 3, 3)``/``(N, 3)``;
      ``K_main`` (optional) places the reconstruction at the person's depth for the render;
    * a ``.blend`` holding a camera (read on the Blender side).

    Per-frame arrays are in the video's numbering and are cut to the source's range.

    Returns
    -------
    dict
        ``ref``: (K (N, 3, 3), R (N, 3, 3), t (N, 3)); ``main``: the same or None (identity);
        ``size``: (w, h) of the reference view; or ``{"blend": path}``.
    """
    n, start = len(source), source.start
    if not path.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--reference-camera {path}: not found")
    if path.suffix == ".blend":
        return {"blend": path}
    main = None
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as d:
                main = tuple(np.asarray(d[k], float) for k in ("K", "R", "t"))
                ref = tuple(np.asarray(d[k], float) for k in ("K_ref", "R_ref", "t_ref"))
                size = (int(d["width"]), int(d["height"])) if "width" in d else tuple(source.size)
        else:
            doc = json.loads(path.read_text())
            ref = tuple(np.asarray(doc[k], float) for k in ("K", "R", "t"))
            if "K_main" in doc:  # the world is the main camera's frame
                main = (np.asarray(doc["K_main"], float), np.eye(3), np.zeros(3))
            size = (int(doc.get("width", source.size[0])), int(doc.get("height", source.size[1])))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BatchError(EXIT_BAD_INPUT, f"--reference-camera {path}: cannot read K, R, t ({exc})") from None

    def per_frame(cam, what):
        out = []
        for a, rank in zip(cam, (2, 2, 1)):
            if a.ndim == rank:
                a = np.broadcast_to(a, (n,) + a.shape).copy()
            elif len(a) > n:
                a = a[start:start + n]
            if a.shape[1:] != ((3, 3) if rank == 2 else (3,)) or len(a) != n:
                raise BatchError(EXIT_BAD_INPUT, f"--reference-camera {path}: {what} K, R, t have shapes "
                                                 f"{[x.shape for x in cam]}; expected 3x3, 3x3, 3 (or per frame "
                                                 f"for the {n} frames of the video range)")
            out.append(a)
        return tuple(out)
    return {"ref": per_frame(ref, "reference"), "main": None if main is None else per_frame(main, "main"),
            "size": size}
