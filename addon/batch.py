"""Headless batch run: the whole method in one command.

::

    blender -b -P addon/batch.py -- --video PATH --annotations ann.json --out DIR [options]
    python -m addon.batch --video PATH --annotations ann.json --out DIR [options]   # pip bpy, repo root

``PATH`` is a video file or a folder of numbered PNG frames (a scene's ``main/``).  Without
``--simulate-annotator`` a run has two phases: the first writes the keyframes to annotate
(``DIR/keyframes.png`` and a template in the annotation file) and exits with code 3; the
person annotates (in the panel, or any tool writing the annotation JSON); the same command
run again reconstructs.  Exit codes: see :mod:`runner` (0 ok, 1 internal error,
2 bad input, 3 annotations needed, 4 output folder holds another run, 5 keyframes missing
from the annotations, 130 cancelled).

Run as a script or with ``-m``, this file is not inside the ``keypose`` package, so it first
loads the repository root as the package ``keypose`` (:mod:`addon.package`, as Blender and
``tests/conftest.py`` do) and hands over to ``keypose.addon.batch.main``; nothing in it uses a relative import at
module level for that reason.
"""
from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

import numpy as np

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="addon.batch",
        description="Reconstruct 3D human motion from one monocular video (Loy et al., ECCV 2004).",
        epilog="Exit codes: 0 done; 1 internal error; 2 bad input (or a full, read-only or forbidden disk); "
               "3 annotations needed (template written); "
               "4 output folder holds another run (--overwrite); 5 annotations miss keyframes of this run; "
               "130 cancelled.")
    p.add_argument("--video", required=True, help="video file or folder of numbered PNG frames")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--annotations", help="annotation JSON (keypose-annotations v1); default OUT/annotations.json. "
                                         "Written as a template when missing")
    p.add_argument("--alpha", type=float, default=0.95, help="share of frames the keyframes must represent (0.95)")
    p.add_argument("--T", type=int, default=None, help="longest interpolated gap in frames (default: 10 at 25 fps, "
                                                       "scaled to the video's rate)")
    p.add_argument("--beta", type=float, default=None, help="same-pose distance threshold (default: from the data)")
    p.add_argument("--shared-keyframes", action="store_true",
                   help="choose one keyframe set for both body parts together: fewer frames to annotate, "
                        "fewer key poses (a less accurate 3D on short clips; BENCHMARKS.md)")
    p.add_argument("--phase", default="all", choices=("analyse", "reconstruct", "render", "all"),
                   help="run one phase (each may run apart in the same OUT, and an unchanged one is skipped): "
                        "analyse (keyframes to annotate), reconstruct (result.npz, report), render "
                        "(scene.blend, motion.bvh, verify/); default all")
    p.add_argument("--joints-2d", default="transfer", help="where every frame's 2D joints come from "
                                                          "(runner.providers; default transfer: the paper's)")
    p.add_argument("--keyframes", choices=("select", "annotated"), default="select",
                   help="select (default): the frames already annotated are keyframes and the selection adds "
                        "only those still needed; annotated: exactly the annotated frames")
    p.add_argument("--solver", default="lsq", help="refinement solver of engine.reconstruct (default lsq)")
    p.add_argument("--lift", default="map", choices=("taylor", "map"),
                   help="key poses all together as one MAP problem under the pose prior (default) or by "
                        "Taylor's rule alone (taylor, the paper's; engine.keypose_map)")
    p.add_argument("--no-contact-fit", dest="contact_fit", action="store_false",
                   help="keep the first refinement's poses: only the pelvis path is moved to hold the "
                        "contact feet (by default the poses are refined again with them held by the ground)")
    p.add_argument("--annotator-noise", type=float, default=2.0,
                   help="simulated annotator: click noise in px at 640x360 (default 2)")
    p.add_argument("--annotator-bias", type=float, default=0.0,
                   help="simulated annotator: per-joint offsets, share of the figure's height (e.g. 0.02)")
    p.add_argument("--annotator-flags", default="all", choices=("all", "doubtful"),
                   help="simulated annotator: set every depth flag, or only those the pose prior doubts")
    p.add_argument("--reference-camera", help="JSON of K, R, t (main camera -> reference camera), a scene's "
                                              "truth.npz, or a .blend with a camera named 'Reference'")
    p.add_argument("--reference-video", help="reference view (video or PNG folder) shown beside the renders")
    p.add_argument("--simulate-annotator", metavar="TRUTH", help="a scene's truth.npz: the simulated annotator "
                                                                 "answers for the keyframes, and the run is scored")
    p.add_argument("--frames", help="A:B, video frames A (first) to B (exclusive)")
    p.add_argument("--fps", type=float, default=None, help="frame rate of the video (default: its metadata; "
                                                           "image folders: 30); sets T and the smoothing")
    p.add_argument("--person-height", type=float, default=1.75,
                   help="the person's standing height in metres: the world arrays' scale (1.75)")
    p.add_argument("--focal-px", type=float, default=None,
                   help="the main camera's focal length in pixels at the first frame, when known "
                        "(default: self-calibrated from its turning, else a 30-degree view)")
    p.add_argument("--setup-frame", type=int, default=None, help="frame of the set-up marks (default: first)")
    p.add_argument("--verify-every", type=int, default=None, help="render every k-th frame for verification")
    p.add_argument("--no-render", action="store_true", help="skip scene.blend, motion.bvh and verify/")
    p.add_argument("--overwrite", action="store_true", help="replace another run's results in OUT "
                                                            "(annotation files are kept)")
    return p


def settings_from_args(args):
    from .. import runner
    return runner.Settings(
        video=Path(args.video), out=Path(args.out),
        annotations=Path(args.annotations) if args.annotations else None,
        alpha=args.alpha, T=args.T, beta=args.beta, shared_keyframes=args.shared_keyframes, solver=args.solver,
        reference_camera=args.reference_camera, reference_video=args.reference_video,
        truth=args.simulate_annotator, frames=runner.parse_frames(args.frames) if args.frames else None,
        overwrite=args.overwrite, setup_frame=args.setup_frame, verify_every=args.verify_every,
        render=not args.no_render, fps=args.fps, joints_2d=args.joints_2d,
        keyframes=args.keyframes, phase=args.phase, lift=args.lift, contact_fit=args.contact_fit, sim_sigma=args.annotator_noise,
        sim_bias=args.annotator_bias, sim_flags=args.annotator_flags,
        person_height=args.person_height, focal_px=args.focal_px)


VERIFY_TILES = 24
"""Verification renders per run by default: a contact sheet a person can take in at once."""


def blender_steps(result_path, settings, source, truth, ref_camera, outcome) -> dict:
    """Key the armature, render ``verify/``, export ``motion.bvh``, save ``scene.blend``.

    Everything is the add-on's own code (:func:`addon.operators.key_result`,
    :mod:`addon.verify`, :mod:`addon.exports`), set up as the panel would be: the video and
    the reference video as movie clips, the main and reference cameras from their
    parameters (the armature follows the main camera and stands at the depth it implies
    for ``settings.person_height``, the panel's subject height).  Seconds go into
    ``outcome.timings`` ("keying", "verify", "bvh", "blend").
    """
    if not settings.render:
        return {}
    import bpy
    from .. import register
    from ..engine import results

    result = results.load(result_path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    registered_here = not hasattr(bpy.types.Scene, "keypose")
    if registered_here:
        register()
    try:
        return _blender_outputs(result, settings, source, truth, ref_camera, outcome)
    finally:
        if registered_here:  # leave the process as found (the bench calls this in-process)
            from .. import unregister
            unregister()


def _blender_outputs(result, settings, source, truth, ref_camera, outcome) -> dict:
    import math
    import time
    import bpy
    from . import exports, operators, tracks, verify

    paths, t = {}, outcome.timings
    n = int(result["joints_3d"].shape[0])
    context = bpy.context
    scene = context.scene
    s = scene.keypose
    scene.render.fps = max(1, int(round(source.fps)))

    t0 = time.monotonic()
    clip_file = _clip_file(settings.video, source, settings.out / "cache" / "clip_main")
    if clip_file is not None:
        s.clip = bpy.data.movieclips.load(str(clip_file))
    scene.frame_start = s.clip.frame_start if s.clip is not None else 1
    scene.frame_end = scene.frame_start + n - 1
    if settings.reference_video is not None:
        from ..engine.frames import open_frames
        with open_frames(settings.reference_video, frames=settings.frames, fps=settings.fps) as ref_src:
            ref_file = _clip_file(settings.reference_video, ref_src, settings.out / "cache" / "clip_ref")
        if ref_file is not None:
            s.ref_clip = bpy.data.movieclips.load(str(ref_file))
    start = tracks.engine_to_scene_frame(s.clip, 0) if s.clip is not None else scene.frame_start
    _set_cameras(context, ref_camera, source, start)
    # The panel's placement (operators.key_result, with the scene's subject height set from
    # --person-height): at that metric height the armature stands at the depth the main
    # camera implies, and scene.blend keeps the height for the person who opens it.
    # result.npz keeps the engine's own numbers.
    s.subject_height = settings.person_height
    # The verification renders look from the reference camera, in its own world: the
    # armature is keyed in the main camera's frame for them, not over our estimated ground.
    s.placement = 'CAMERA'
    place = ref_camera is not None and ("blend" in ref_camera or ref_camera.get("main") is not None)
    operators.key_result(context, result, mode="DENSE", place=place, report=_report)
    t["keying"] = time.monotonic() - t0

    if s.ref_camera is not None:
        t0 = time.monotonic()
        every = settings.verify_every or max(1, math.ceil(n / VERIFY_TILES))
        gen = verify.render_verification(context, every=every, out_dir=settings.out, result=result)
        written = []
        try:
            while True:
                next(gen)
        except StopIteration as stop:
            written = list(stop.value or [])
        sheet = settings.out / "verify" / "contact_sheet.png"
        paths["verify"] = settings.out / "verify"
        if sheet.exists():
            paths["verify_sheet"] = sheet
        t["verify"] = time.monotonic() - t0
        outcome.headline["verify_frames"] = max(0, len(written) - 1)
    else:
        print("note: no --reference-camera: verify/ not rendered", file=sys.stderr)
        outcome.headline.setdefault("not_written", []).append("verify/ (no --reference-camera)")

    t0 = time.monotonic()
    paths["bvh"] = exports.export_bvh(context, (settings.out / "motion.bvh").resolve())
    t["bvh"] = time.monotonic() - t0
    t0 = time.monotonic()
    blend = (settings.out / "scene.blend").resolve()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False, compress=True)
    (settings.out / "scene.blend1").unlink(missing_ok=True)
    paths["blend"] = blend
    t["blend"] = time.monotonic() - t0
    return paths


def _set_cameras(context, ref_camera, source, start: int) -> None:
    """The reference and main cameras of the scene's settings from ``ref_camera`` (or none)."""
    from . import verify
    s = context.scene.keypose
    if ref_camera is not None and "blend" in ref_camera:
        s.ref_camera, s.main_camera = _cameras_from_blend(ref_camera["blend"])
    elif ref_camera is not None:
        K, R, T = ref_camera["ref"]
        w, h = ref_camera["size"]
        s.ref_camera = verify.camera_from_krt(context, "Keypose Reference Camera", K, R, T, w, h, frame_start=start)
        if ref_camera["main"] is not None:
            Km, Rm, Tm = ref_camera["main"]
        else:  # the world is the main camera's frame (its lens unknown: nothing is placed by it)
            Km, Rm, Tm = K[:1], np.eye(3)[None], np.zeros((1, 3))
        # The main camera carries the armature and, with its lens keyed per frame (a zoom),
        # places it; a principal point that moves cannot be a Blender camera's: the first
        # frame's intrinsics then stand for every frame.
        if np.ptp(Km[:, :2, 2], axis=0).max() > 1e-6 * source.size[0]:
            _note("the main camera's principal point moves: its first frame's intrinsics place the armature")
            Km = Km[:1]
        s.main_camera = verify.camera_from_krt(context, "Keypose Main Camera", Km, Rm, Tm, *source.size,
                                               frame_start=start)


def _note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)


def _report(level, message) -> None:
    print(f"{'/'.join(sorted(level))}: {message}", file=sys.stderr)


def _clip_file(video: Path, source, link_dir: Path):
    """The file to open as a movie clip so that clip frame 1 is row 0 of the run.

    A whole image folder or video opens as it is.  A sub-range (``--frames``) of an image
    folder is given as a folder of links to its frames (Blender's clips and the add-on's
    frame mapping count from a sequence's first image).  A sub-range of a video file is
    written out as a JPEG sequence, one frame at a time (a clip's frame offset would make
    every engine frame number a video frame number, not a row of the run); frames that do
    not decode are left out, so the clip holds the run's decodable prefix.
    """
    video = Path(video)
    import shutil
    if not video.is_dir():
        if source.start == 0:
            return video
        shutil.rmtree(link_dir, ignore_errors=True)
        link_dir.mkdir(parents=True)
        import cv2
        for i, image in source:
            if image is None:
                break
            target = link_dir / f"{i:05d}.jpg"
            if not cv2.imwrite(str(target), image, [cv2.IMWRITE_JPEG_QUALITY, 95]):
                raise pipeline_error(f"{target}: cannot write the clip's frame")
        return link_dir / "00000.jpg" if (link_dir / "00000.jpg").exists() else None
    files = [source.file(i) for i in range(len(source))]
    if source.start == 0:
        return files[0]
    shutil.rmtree(link_dir, ignore_errors=True)
    link_dir.mkdir(parents=True)
    for i, f in enumerate(files):
        (link_dir / f"{i:05d}{f.suffix.lower()}").symlink_to(f.resolve())
    return link_dir / f"00000{files[0].suffix.lower()}"


def _cameras_from_blend(path: Path) -> tuple:
    """(reference, main or None) camera objects appended from a .blend.

    The reference is the camera whose name contains "ref" (any case), or the only camera;
    the main camera one whose name contains "main" (a batch's own ``scene.blend`` has both,
    "Keypose Reference Camera" and "Keypose Main Camera").  Other objects are not kept.
    """
    import bpy
    from . import armature
    skip = {armature.ARMATURE_NAME, armature.BODY_NAME}
    try:
        with bpy.data.libraries.load(str(path)) as (src, dst):
            dst.objects = [name for name in src.objects if name not in skip]
    except OSError as exc:
        raise pipeline_error(f"--reference-camera {path}: cannot read the .blend ({exc})") from None
    loaded = [o for o in dst.objects if o is not None]
    cams = [o for o in loaded if o.type == 'CAMERA']
    for o in loaded:
        if o.type != 'CAMERA':
            bpy.data.objects.remove(o)
    refs = [c for c in cams if "ref" in c.name.lower()] or (cams if len(cams) == 1 else [])
    if not refs:
        raise pipeline_error(f"--reference-camera {path}: no camera named '...Reference...' (or a single camera) "
                             f"among {[c.name for c in cams]}")
    ref = refs[0]
    mains = [c for c in cams if c is not ref and "main" in c.name.lower()]
    main = mains[0] if mains else None
    for obj in (ref, main):
        if obj is not None and obj.name not in bpy.context.scene.collection.objects:
            bpy.context.scene.collection.objects.link(obj)
    return ref, main


def pipeline_error(message: str):
    from ..runner import EXIT_BAD_INPUT, BatchError
    return BatchError(EXIT_BAD_INPUT, message)


def print_summary(outcome, stream=sys.stdout) -> None:
    h = outcome.headline
    lines = []
    if "frames" in h:
        lines.append(f"frames: {h['frames']}   keyframes annotated: {h.get('keyframes')} "
                     f"(upper {h.get('keyframes_upper')}, lower {h.get('keyframes_lower')}), "
                     f"{100 * h.get('annotated_share', h.get('keyframes', 0) / max(h['frames'], 1)):.2f}% of frames")
    if "pa_mpjpe_mm" in h:
        extra = (f" (keyframe interpolation alone: {h['pa_mpjpe_interpolation_mm']:.1f} mm)"
                 if "pa_mpjpe_interpolation_mm" in h else "")
        lines.append(f"PA-MPJPE: {h['pa_mpjpe_mm']:.1f} mm{extra}")
    if "reference_view_error" in h:
        lines.append(f"reference-view error: {h['reference_view_error']:.4f} of the person's height")
    if "wall_time_s" in h:
        stages = ", ".join(f"{k} {v:.1f}s" for k, v in outcome.timings.items() if k != "total")
        lines.append(f"wall time: {h['wall_time_s']:.1f} s ({stages})")
    for name, path in outcome.paths.items():
        lines.append(f"{name}: {Path(path).resolve()}")
    stream.write("\n".join(lines) + ("\n" if lines else ""))
    stream.flush()


class StageProgress:
    """:class:`engine.progress.ConsoleProgress` per stage label, counted from where the label starts.

    Stages report sub-steps on a scaled bar (``engine.progress.scaled``), so a new label can
    start at, say, 475/1000; counting from there keeps the rate and the time left meaningful.
    """

    def __init__(self, console=None):
        from ..engine.progress import ConsoleProgress
        self.console = console or ConsoleProgress()
        self._label, self._base = None, 0

    def __call__(self, done: int, total: int, label: str):
        if label != self._label:
            self._label, self._base = label, min(done, total - 1) if total > 0 else 0
        return self.console(done - self._base, max(total - self._base, 1), label)


def main(argv=None) -> int:
    """Parse ``argv`` (default: the arguments after ``--``, else all), run, return the exit code."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    argv = list(argv)
    if argv[:1] == ["--"]:
        argv = argv[1:]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 0 for --help, 2 for usage errors
        return int(exc.code or 0)
    from .. import engine
    from .. import runner
    from ..runner.phases import run
    try:
        settings = settings_from_args(args)
        outcome = run(settings, progress=StageProgress(), log=_note, blender_steps=blender_steps)
    except runner.BatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except engine.EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return runner.EXIT_BAD_INPUT
    except (engine.Cancelled, KeyboardInterrupt):
        print("cancelled", file=sys.stderr)
        return runner.EXIT_CANCELLED
    except OSError as exc:  # a full, read-only or forbidden disk is the input's fault, not a bug
        from ..engine.fileio import DISK_ERRNOS, disk_error
        if exc.errno not in DISK_ERRNOS:
            traceback.print_exc()
            return runner.EXIT_INTERNAL
        print(f"error: {disk_error(exc, exc.filename or args.out)}", file=sys.stderr)
        return runner.EXIT_BAD_INPUT
    except Exception:  # a bug: show it whole
        traceback.print_exc()
        return runner.EXIT_INTERNAL
    if outcome.code != runner.EXIT_OK:
        print(outcome.message, file=sys.stderr)
        return outcome.code
    if outcome.message:
        print(outcome.message)
    print_summary(outcome)
    return runner.EXIT_OK


if __name__ == "__main__":
    # Under `blender -P` this is a plain script (no package, the checkout not on the path):
    # the loader beside it is taken by its path.
    import importlib.util
    _spec = importlib.util.spec_from_file_location("_keypose_package", Path(__file__).with_name("package.py"))
    _loader = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_loader)
    sys.exit(_loader.load("addon.batch").main())
