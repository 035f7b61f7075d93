"""The run's phases, without bpy: set-up, analyse, annotate, reconstruct, Blender steps, evaluate, report.

:func:`run` drives the engine stages in the order the panel does (analyse, annotate,
transfer, reconstruct, evaluate, report) and leaves what needs Blender (the keyed armature
in ``scene.blend``, ``motion.bvh``, the verification renders) to a ``blender_steps``
callable that :mod:`addon.batch` passes in.  Every failure the person can fix is a
:class:`BatchError` carrying one of the exit codes documented in :mod:`runner` (the
package's docstring; README, "The batch mode").

Frame numbers in the annotation file are those of the whole video (or image folder);
with ``--frames A:B`` the run works on rows ``0 .. B-A-1`` internally (result arrays are
rows of the range; ``result.npz`` holds ``first_frame = A``).
"""
from __future__ import annotations

import time
from pathlib import Path
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from ..engine import EngineError, annotations as annotations_io, results
from ..engine.fileio import atomic_write_json, remove_stale_temps
from .inputs import (annotated_mask, describe_incomplete, keyframe_parts, load_annotations, load_reference_camera,
                     load_truth, open_video, save_template, shift_frames, template)
from .outputs import check_output_folder, clear_outputs, write_run_file
from .settings import (EXIT_ANNOTATE, EXIT_BAD_INPUT, EXIT_KEYFRAMES_MISSING, EXIT_OK, BatchError, Outcome,
                       Settings, check_options)
from .summary import headline_metrics, jsonable, write_keyframe_sheet, write_report
from . import providers, stamps
from .world_run import run_world_arrays, world_arrays, world_refined as _world_refined

CHECK_VIEWS = 12
"""Frames shown from the side and from above (verify/check_*.png, in the report)."""


@dataclass
class RunState:
    """What the phases of one run hand each other (checked inputs, then the analysis)."""
    settings: Settings
    source: object
    log: Callable[[str], None]
    outcome: Outcome = field(default_factory=Outcome)
    truth: Optional[dict] = None
    ref_camera: Optional[dict] = None
    ann_file: Optional[annotations_io.Annotations] = None
    setup: Optional[dict] = None
    setup_frame: int = 0
    analysis: object = None
    parts: dict = field(default_factory=dict)
    sheet_path: object = None
    annotations: object = None        # the reconstruction's, in the run's numbering

    @property
    def start(self) -> int:
        return self.source.start

    def timed(self, name, fn, *args, **kw):
        """``fn(*args, **kw)``, its seconds added to ``outcome.timings[name]``."""
        t0 = time.monotonic()
        try:
            return fn(*args, **kw)
        finally:
            timings = self.outcome.timings
            timings[name] = timings.get(name, 0.0) + time.monotonic() - t0


def run(settings: Settings, progress=None, log: Callable[[str], None] = print,
        blender_steps: Optional[Callable] = None) -> Outcome:
    """Run the batch's phases (``settings.phase``): analyse, reconstruct, render, or all three.

    Each phase can run apart, in the same output folder: ``analyse`` writes the analysis
    cache, ``keyframes.png`` and (without a truth) the annotation template; ``reconstruct``
    writes ``result.npz``, ``metrics.json`` (with a truth) and ``report.html``; ``render``
    writes ``scene.blend``, ``motion.bvh`` and ``verify/`` from that ``result.npz``.  A phase
    whose inputs and code are unchanged since it last finished there is skipped
    (:mod:`runner.stamps`); one killed part-way is redone.

    Parameters
    ----------
    settings : Settings
    progress : ``progress(done, total, label)`` or None, handed to each stage as it is (so
        a console shows each stage's own rate and time left)
    log : where one-line notes go (the analysis' warnings; stderr in the batch)
    blender_steps : ``blender_steps(result_path, settings, source, truth, ref_camera, outcome) -> dict``
        of written paths (scene.blend, motion.bvh, verify sheet); None skips them.

    Returns
    -------
    Outcome
        ``code`` 0, or 3 / 5 when annotation is needed before reconstructing.

    Raises
    ------
    BatchError
        Bad input (2), busy output folder (4); engine.Cancelled when cancelled.
    """
    t_run = time.monotonic()
    phase, result_path = settings.phase, settings.out / "result.npz"
    if phase == "render" and not result_path.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--phase render: {result_path} does not exist; run --phase "
                                         f"reconstruct (or all) on this folder first")
    state = prepare(settings, log)
    if not set_up(state, progress):
        return state.outcome
    analyse_phase(state, progress)
    outcome = state.outcome
    if phase == "analyse":
        return _finish_analysis(state)
    if phase == "render":
        arrays = results.load(result_path)
    else:
        ann_local = annotations_phase(state)
        if ann_local is None:
            return outcome
        state.annotations = ann_local
        arrays = _reconstruct_once(state, ann_local, result_path, progress)
    outcome.paths["result"] = result_path
    if phase in ("render", "all") and settings.render:   # side and top views of the 3D: what one camera cannot show
        from ..engine.check_views import write_check_views
        checks = state.timed("verify", write_check_views, state.source, arrays["joints_2d"], arrays["joints_3d"],
                             settings.out / "verify", max(1, len(state.source) // CHECK_VIEWS), first_frame=state.start)
        outcome.paths["check_sheet"] = checks["sheet"]
    if phase in ("render", "all") and blender_steps is not None:     # armature, BVH, verification renders
        _render_once(state, result_path, blender_steps)
    per_frame = evaluate_phase(state, result_path)
    outcome.timings["total"] = time.monotonic() - t_run
    outcome.headline["wall_time_s"] = outcome.timings["total"]
    state.timed("report", write_report, settings, state.source, state.analysis, arrays, outcome, per_frame,
                state.sheet_path, state.truth)
    outcome.paths["report"] = settings.out / "report.html"
    write_run_file(settings, "done" if phase == "all" else f"{phase} done", headline=jsonable(outcome.headline),
                   timings=outcome.timings)
    return outcome


def _finish_analysis(state: RunState) -> Outcome:
    """``--phase analyse``: the keyframes to annotate listed (template or to-do), exit code 0."""
    settings, outcome = state.settings, state.outcome
    if state.truth is None:
        ann_local = annotations_phase(state)
        if ann_local is None:      # the template / to-do list is written: that is this phase's output
            outcome.code = EXIT_OK
    write_run_file(settings, "analysed", keyframes=[int(f) + state.start for f in sorted(state.parts)])
    outcome.message = outcome.message or (f"analysed: {len(state.parts)} keyframes of {len(state.source)} frames "
                                          f"(contact sheet {state.sheet_path})")
    return outcome


def _reconstruct_key(state: RunState) -> str:
    st = state.settings
    options = {"identity": st.identity(), "alpha": st.alpha, "T": st.T, "beta": st.beta,
               "shared": st.shared_keyframes, "solver": st.solver, "joints_2d": st.joints_2d, "fps": st.fps,
               "setup_frame": st.setup_frame, "truth": None if st.truth is None else str(st.truth),
               "keyframes": st.keyframes, "lift": st.lift, "contact_fit": st.contact_fit, "annotator": [st.sim_sigma, st.sim_bias, st.sim_flags],
               "person_height": st.person_height, "focal_px": st.focal_px}
    from ..engine.prior.model import DEFAULT_PATH as prior_file
    return stamps.key(options, files=(st.video, st.annotations, st.truth, prior_file))


def _reconstruct_once(state: RunState, ann_local, result_path, progress) -> dict:
    """Phase two, or the ``result.npz`` it already wrote from the same inputs and code."""
    out = state.settings.out
    # The key is worked out only when there is a stamp to compare with: a first run hashes
    # nothing it does not need.
    if stamps.has(out, "reconstruct"):
        if stamps.is_done(out, "reconstruct", _reconstruct_key(state), outputs=("result.npz",)):
            state.log(f"reconstruct: {result_path} is up to date (same annotations, options and code)")
            return results.load(result_path)
        stamps.forget(out, "reconstruct", "render")
    arrays = reconstruct_phase(state, ann_local, progress)
    state.timed("save", results.save, result_path, **arrays)
    stamps.mark_done(out, "reconstruct", _reconstruct_key(state))
    return arrays


def _render_once(state: RunState, result_path, blender_steps) -> None:
    st, outcome = state.settings, state.outcome
    options = {"render": st.render, "verify_every": st.verify_every,
               "reference_camera": None if st.reference_camera is None else str(st.reference_camera),
               "reference_video": None if st.reference_video is None else str(st.reference_video)}
    def key():
        return stamps.key(options, files=(result_path, st.reference_camera, st.reference_video, st.truth),
                          code=("engine", "runner", "addon"))
    wanted = ("scene.blend", "motion.bvh") + (("verify/contact_sheet.png",) if st.reference_camera else ())
    if st.render and stamps.has(st.out, "render") and stamps.is_done(st.out, "render", key(), outputs=wanted):
        state.log("render: scene.blend, motion.bvh and verify/ are up to date")
        outcome.paths.update({"verify": st.out / "verify", "bvh": (st.out / "motion.bvh").resolve(),
                              "blend": (st.out / "scene.blend").resolve()})
        if (st.out / "verify" / "contact_sheet.png").exists():
            outcome.paths["verify_sheet"] = st.out / "verify" / "contact_sheet.png"
        return
    stamps.forget(st.out, "render")
    outcome.paths.update(blender_steps(result_path, st, state.source, state.truth, state.ref_camera, outcome) or {})
    if st.render:
        stamps.mark_done(st.out, "render", key())


def prepare(settings: Settings, log: Callable[[str], None] = print) -> RunState:
    """Check every input before anything in the output folder changes, then claim the folder."""
    check_options(settings)
    source = open_video(settings)
    clear = check_output_folder(settings)
    state = RunState(settings, source, log)
    truth = state.truth = load_truth(settings.truth, source) if settings.truth is not None else None
    if truth is not None and "fps" in truth and settings.fps is None \
            and abs(float(truth["fps"]) - source.fps) > 1e-3 * source.fps:
        log(f"{settings.truth} was filmed at {float(truth['fps']):g} fps, the video is read at "
            f"{source.fps:g} fps (pass --fps {float(truth['fps']):g} to match it)")
    if settings.reference_camera:
        state.ref_camera = load_reference_camera(settings.reference_camera, source)
    state.ann_file = load_annotations(settings, source) if truth is None else None
    for folder in {settings.out, settings.annotations.parent}:
        remove_stale_temps(folder)  # temporary files of killed runs (a live run's are locked)
    if clear:
        clear_outputs(settings.out, keep=settings.annotations)
    settings.out.mkdir(parents=True, exist_ok=True)
    write_run_file(settings, "started")
    return state


def set_up(state: RunState, progress=None) -> bool:
    """The set-up marks (video numbering in the file, local rows inside); False: template written (code 3)."""
    settings, source, start, ann_file = state.settings, state.source, state.start, state.ann_file
    setup_frame = state.setup_frame = start if settings.setup_frame is None else int(settings.setup_frame)
    if not start <= setup_frame < start + len(source):
        raise BatchError(EXIT_BAD_INPUT, f"--setup-frame {setup_frame} is outside the video range "
                                         f"{start}..{start + len(source) - 1}")
    if state.truth is not None:
        from ..engine import annotate_sim
        local_setup = annotate_sim.setup_marks(state.truth, setup_frame - start)
        state.setup = dict(local_setup, frame=int(local_setup.get("frame", setup_frame - start)))
    elif ann_file is not None and ann_file.setup is not None:
        state.setup = dict(ann_file.setup, frame=int(ann_file.setup["frame"]) - start)
        if not 0 <= state.setup["frame"] < len(source):
            raise BatchError(EXIT_BAD_INPUT, f"{settings.annotations}: set-up frame {ann_file.setup['frame']} "
                                             f"is outside the video range {start}..{start + len(source) - 1}")
    else:
        from .setup_proposal import propose
        setup_frame, proposed = propose(source, settings, setup_frame, progress)
        save_template(template(source, ann_file, setup_frame, None), settings.annotations, setup_frame)
        write_run_file(settings, "annotate-setup")
        state.outcome.code = EXIT_ANNOTATE
        state.outcome.message = (f"Set-up needed: mark the head and both feet on frame {setup_frame} in "
                                 f"{settings.annotations} (template written){proposed}, then run the same "
                                 f"command again.")
        return False
    return True


def analyse_video(video, setup: dict, *, cache_dir, alpha: float = 0.95, T=None, beta=None, shared: bool = False,
                  fps=None, progress=None, annotated=None, keyframes: str = "select"):
    """:func:`engine.analyse.analyse` as both the panel and the batch call it (phase one).

    ``annotated``: frames the person already annotated, always keyframes; ``keyframes``:
    ``"select"`` (those plus what the selection needs) or ``"annotated"`` (only those).
    """
    from ..engine.analyse import analyse
    return analyse(video, setup, cache_dir=cache_dir, alpha=alpha, T=T, beta=beta, shared=shared,
                   fps=fps, progress=progress, annotated=annotated, keyframes=keyframes)


def analyse_phase(state: RunState, progress=None) -> None:
    """Analysis and keyframes; the contact sheet of the keyframes to annotate."""
    settings, source, outcome = state.settings, state.source, state.outcome
    kept = None   # frames the person annotated: keyframes whatever the selection says
    if state.ann_file is not None and state.truth is None:
        marked_ann = shift_frames(state.ann_file, -state.start)
        kept = [int(f) for f in np.asarray(marked_ann.frames)[annotated_mask(marked_ann)]] or None
    if settings.keyframes == "annotated" and not kept:
        raise BatchError(EXIT_BAD_INPUT, f"--keyframes annotated: {settings.annotations} has no annotated keyframe")
    try:
        analysis = state.timed("analyse", analyse_video, source, state.setup, cache_dir=settings.out / "cache",
                               alpha=settings.alpha, T=settings.T, beta=settings.beta,
                               shared=settings.shared_keyframes, progress=progress,
                               annotated=kept, keyframes=settings.keyframes)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"analysis: {exc}") from None
    for warning in getattr(analysis, "warnings", None) or []:
        state.log(f"analysis: {warning}")
    state.analysis, state.parts = analysis, keyframe_parts(analysis)
    outcome.headline.update(frames=len(source), keyframes=len(state.parts),
                            keyframes_upper=len(analysis.upper.own_frames),
                            keyframes_lower=len(analysis.lower.own_frames))
    state.sheet_path = settings.out / "keyframes.png"
    state.timed("report", write_keyframe_sheet, source, analysis, state.parts, state.sheet_path)
    outcome.paths["keyframes"] = state.sheet_path


def annotations_phase(state: RunState) -> Optional[annotations_io.Annotations]:
    """The keyframes' annotations in local rows (simulated from a truth, or the file's).

    Returns None with ``outcome.code`` 3 (none marked: template written) or 5 (some missing:
    ``annotations.todo.json`` written) when the file does not cover this run's keyframes.
    """
    settings, source, start, outcome = state.settings, state.source, state.start, state.outcome
    parts = state.parts
    needed = np.array(sorted(parts), np.int64)
    if state.truth is not None:
        from ..engine import annotate_sim
        ann_local = state.timed("annotate", annotate_sim.simulate, state.truth, needed,
                                parts=[parts[int(f)] for f in needed], video=str(settings.video),
                                sigma_px=settings.sim_sigma, bias=settings.sim_bias, flags=settings.sim_flags)
        ann_local.setup = state.setup
        ann_local.image_size = tuple(source.size)
        ann_local.video = str(settings.video)
        annotations_io.save(shift_frames(ann_local, start), settings.annotations)
    else:
        ann_local = annotations_io.subset(
            shift_frames(state.ann_file if state.ann_file is not None else annotations_io.Annotations(), -start),
            0, len(source))
        complete = set(int(f) for f in np.asarray(ann_local.frames)[annotated_mask(ann_local, complete=True)])
        missing = [int(f) for f in needed if int(f) not in complete]
        if missing:
            _ask_for_keyframes(state, ann_local, needed, missing)
            return None
        if ann_local.setup is None:
            ann_local.setup = state.setup
    outcome.headline["annotated_share"] = len(needed) / len(source)
    return ann_local


def _ask_for_keyframes(state: RunState, ann_local, needed, missing) -> None:
    """Write the template (code 3, nothing marked yet) or the to-do list (code 5) of ``missing``."""
    settings, source, start, outcome = state.settings, state.source, state.start, state.outcome
    marked = set(int(f) for f in np.asarray(ann_local.frames)[annotated_mask(ann_local)])
    todo = {f + start: state.parts[f] for f in missing}
    shown = ", ".join(str(f) for f in list(todo)[:30]) + (" ..." if len(todo) > 30 else "")
    sheet_path = state.sheet_path
    if not marked:
        save_template(template(source, state.ann_file, state.setup_frame, todo), settings.annotations,
                      state.setup_frame)
        write_run_file(settings, "annotate-keyframes", keyframes=[int(f) for f in todo])
        outcome.code = EXIT_ANNOTATE
        outcome.message = (f"Phase one done: {len(needed)} keyframes of {len(source)} frames to annotate "
                           f"(frames {shown}); contact sheet {sheet_path}; mark their joints and depth "
                           f"flags in {settings.annotations} (template written), then run the same "
                           f"command again.")
        return
    todo_path = settings.out / "annotations.todo.json"
    save_template(template(source, state.ann_file, state.setup_frame, todo), todo_path, state.setup_frame)
    write_run_file(settings, "annotate-keyframes", keyframes=[int(f) for f in todo])
    outcome.code = EXIT_KEYFRAMES_MISSING
    partial = [f for f in missing if f in marked]
    detail = (f" Partly annotated: {describe_incomplete(ann_local, partial, start)}." if partial else "")
    outcome.message = (f"{settings.annotations} does not fully annotate {len(missing)} of the {len(needed)} "
                       f"keyframes this run chose: frames {shown}.{detail} Nothing was reconstructed. "
                       f"{todo_path} lists them beside your annotations (contact sheet {sheet_path}).")


def reconstruct_arrays(source, analysis, annotations, *, solver: str = "lsq", joints_2d: str = "transfer",
                       lift: str = "map", progress=None, spans=None, timed=None) -> dict:
    """Phase two, as both the panel and the batch run it: 2D joints on every frame, then 3D.

    Parameters
    ----------
    source : FrameSource of the run (``source.start`` is written as ``first_frame``)
    analysis : engine.analyse.Analysis of the same source
    annotations : Annotations in the run's rows (keyframes complete)
    solver : refinement solver of :func:`engine.reconstruct.reconstruct`
    joints_2d : name of the 2D-joint provider (:mod:`runner.providers`)
    lift : key poses by the MAP lift under the pose prior ("map") or Taylor's rule ("taylor")
    progress : ``progress(done, total, label)`` or None
    spans : ``((a, b), (c, d))``: the share of ``progress`` given to the 2D joints and to the
        3D (the panel's single bar), or None to hand ``progress`` to each as it is
    timed : ``timed(name, fn, *args, **kw)`` (the batch's per-stage seconds) or None

    Returns
    -------
    dict of the ``result.npz`` arrays (:mod:`engine.results`), with ``joints_2d``,
    ``confidence``, ``annotated_frames``, ``limb_lengths``, ``fps``, ``first_frame``,
    ``keyframes_upper``/``lower`` and ``assign_upper``/``lower``.

    Raises
    ------
    EngineError
        Bad annotations or an unknown provider, naming what is wrong.
    """
    from ..engine import progress as prog
    from ..engine.reconstruct import reconstruct
    provide = providers.get(joints_2d)
    timed = timed or (lambda name, fn, *args, **kw: fn(*args, **kw))
    p2d, p3d = (progress, progress) if spans is None else (prog.scaled(progress, *spans[0]),
                                                             prog.scaled(progress, *spans[1]))
    points, confidence = timed("transfer", provide, source, analysis, annotations, progress=p2d)
    result = timed("reconstruct", reconstruct, points, confidence, {"upper": analysis.upper, "lower": analysis.lower},
                   annotations, solver=solver, fps=source.fps, progress=p3d, lift=lift)
    arrays = dict(result)
    arrays.setdefault("joints_2d", points)
    arrays.setdefault("confidence", confidence)
    arrays.setdefault("annotated_frames", np.asarray(annotations.frames, np.int64))
    arrays.setdefault("limb_lengths", annotations.lengths())
    arrays["fps"] = np.float64(source.fps)
    arrays["first_frame"] = np.int64(source.start)
    for part in ("upper", "lower"):
        ks = getattr(analysis, part)
        arrays.setdefault(f"keyframes_{part}", np.asarray(ks.frames, np.int64))
        arrays.setdefault(f"assign_{part}", np.asarray(ks.assign, np.int64))
    return arrays


def reconstruct_video(inputs: dict, annotations, result_path, *, solver: str = "lsq", joints_2d: str = "transfer",
                      person_height: float = 1.75, progress=None) -> dict:
    """The panel's Reconstruct, on one progress bar: analysis (cached), 2D joints, 3D, the world
    arrays, ``result.npz``.

    ``inputs`` are :func:`analyse_video`'s keywords (``video``, ``setup``, ``cache_dir``,
    ``alpha``, ``T``, ``beta``, ``shared``, ``fps``); returns the saved result arrays.
    """
    from ..engine import progress as prog
    from ..engine.frames import open_frames
    analysis = analyse_video(progress=prog.scaled(progress, 0.0, 0.2), **inputs)
    source = open_frames(inputs["video"], fps=inputs.get("fps"))
    arrays = reconstruct_arrays(source, analysis, annotations, solver=solver, joints_2d=joints_2d,
                                progress=progress, spans=((0.2, 0.5), (0.5, 0.8)))
    world, _notes = world_arrays(source, analysis, arrays, height_m=person_height, focal_px=None,
                                 cache=Path(inputs["cache_dir"]) / "camera-motion.npz",
                                 progress=prog.scaled(progress, 0.8, 1.0), solver=solver)
    arrays.update(world)
    results.save(result_path, **arrays)
    return arrays



def reconstruct_phase(state: RunState, ann_local, progress=None) -> dict:
    """:func:`reconstruct_arrays` for the batch: engine errors become exit code 2."""
    try:
        arrays = reconstruct_arrays(state.source, state.analysis, ann_local, solver=state.settings.solver,
                                    joints_2d=state.settings.joints_2d, lift=state.settings.lift,
                                    progress=progress, timed=state.timed)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"reconstruction: {exc}") from None
    _report_lift(state, arrays)
    arrays.update(state.timed("world", world_phase, state, arrays, progress))
    return arrays


def world_phase(state: RunState, arrays: dict, progress=None) -> dict:
    """:func:`world_arrays` for the batch: notes go to the log, engine errors become exit code 2."""
    try:
        world, notes = run_world_arrays(state, arrays, progress)
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, f"world placement: {exc}") from None
    for note in notes:
        state.log(f"camera: {note}")
    return world


def _report_lift(state: RunState, arrays: dict) -> None:
    """The lift's fallback warning and the person's depth flags the pose prior strongly doubts."""
    if "lift_warning" in arrays:
        state.log(f"warning: {arrays['lift_warning']}")
    if len(arrays.get("check_flags", ())):
        checks = ", ".join(f"frame {int(str(c).split()[0]) + state.start} {str(c).split()[1]}"
                           for c in arrays["check_flags"])
        state.log(f"check these depth flags (the pose prior strongly disagrees; yours were kept): {checks}")
        state.outcome.headline["check these depth flags"] = checks


def evaluate_phase(state: RunState, result_path) -> dict:
    """Score ``result.npz`` against the truth (``metrics.json``); per-frame PA-MPJPE for the report."""
    per_frame = {}
    truth, outcome = state.truth, state.outcome
    if truth is None:
        return per_frame
    from ..engine import evaluate as evaluate_mod, metrics
    loaded = results.load(result_path)
    outcome.metrics = state.timed("evaluate", evaluate_mod.evaluate, truth, loaded)
    atomic_write_json(state.settings.out / "metrics.json", jsonable(outcome.metrics))
    outcome.paths["metrics"] = state.settings.out / "metrics.json"
    per_frame["refined"] = np.nanmean(metrics.pa_mpjpe(loaded["joints_3d"], truth["joints_cam"]), axis=1)
    if "initial_joints_3d" in loaded:
        per_frame["keyframe interpolation only"] = np.nanmean(
            metrics.pa_mpjpe(loaded["initial_joints_3d"], truth["joints_cam"]), axis=1)
    if state.settings.lift == "map" and state.annotations is not None:   # the old lift beside the new
        from .lift_compare import cached_taylor_per_frame
        per_frame.update(state.timed("evaluate", cached_taylor_per_frame, state.settings.out / "cache" / "lift_compare.npz",
                                     result_path, loaded, state.analysis, state.annotations, truth,
                                     solver=state.settings.solver, fps=state.source.fps,
                                     finish=lambda arrays: _world_refined(state, arrays),
                                     finish_key=f"contact_fit={state.settings.contact_fit}"))
    outcome.headline.update(headline_metrics(outcome.metrics, per_frame))
    return per_frame
