"""Headless batch run: the whole method in one command.

::

    blender -b -P addon/batch.py -- --video PATH --annotations ann.json --out DIR [options]
    python -m addon.batch --video PATH --annotations ann.json --out DIR [options]   # pip bpy, repo root

``PATH`` is a video file or a folder of numbered PNG frames (a scene's ``main/``).  Without
``--simulate-annotator`` a run has two phases: the first writes the keyframes to annotate
(``DIR/keyframes.png`` and a template in the annotation file) and exits with code 3; the
person annotates (in the panel, or any tool writing the annotation JSON); the same command
run again reconstructs.  Exit codes: see :mod:`addon.pipeline` (0 ok, 1 internal error,
2 bad input, 3 annotations needed, 4 output folder holds another run, 5 keyframes missing
from the annotations, 130 cancelled).

Run as a script or with ``-m``, this file is not inside the ``keypose`` package, so it first
loads the repository root as the package ``keypose`` (as Blender and ``tests/conftest.py``
do) and hands over to ``keypose.addon.batch.main``; nothing in it uses a relative import at
module level for that reason.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
import traceback
from pathlib import Path

PACKAGE = "keypose"


def _load_package():
    """Import the repository root as ``keypose`` and return ``keypose.addon.batch``."""
    root = Path(__file__).resolve().parents[1]
    if PACKAGE not in sys.modules:
        spec = importlib.util.spec_from_file_location(PACKAGE, root / "__init__.py",
                                                      submodule_search_locations=[str(root)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = module
        spec.loader.exec_module(module)
    return importlib.import_module(f"{PACKAGE}.addon.batch")


def _pipeline():
    from . import pipeline
    return pipeline


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="addon.batch",
        description="Reconstruct 3D human motion from one monocular video (Loy et al., ECCV 2004).",
        epilog="Exit codes: 0 done; 1 internal error; 2 bad input; 3 annotations needed (template written); "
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
    p.add_argument("--solver", default="lsq", help="refinement solver of engine.reconstruct (default lsq)")
    p.add_argument("--reference-camera", help="JSON of K, R, t (main camera -> reference camera), a scene's "
                                              "truth.npz, or a .blend with a camera named 'Reference'")
    p.add_argument("--reference-video", help="reference view (video or PNG folder) shown beside the renders")
    p.add_argument("--simulate-annotator", metavar="TRUTH", help="a scene's truth.npz: the simulated annotator "
                                                                 "answers for the keyframes, and the run is scored")
    p.add_argument("--frames", help="A:B, video frames A (first) to B (exclusive)")
    p.add_argument("--setup-frame", type=int, default=None, help="frame of the set-up marks (default: first)")
    p.add_argument("--verify-every", type=int, default=None, help="render every k-th frame for verification")
    p.add_argument("--no-render", action="store_true", help="skip scene.blend, motion.bvh and verify/")
    p.add_argument("--overwrite", action="store_true", help="replace another run's results in OUT "
                                                            "(annotation files are kept)")
    return p


def settings_from_args(args):
    pipeline = _pipeline()
    return pipeline.Settings(
        video=Path(args.video), out=Path(args.out),
        annotations=Path(args.annotations) if args.annotations else None,
        alpha=args.alpha, T=args.T, beta=args.beta, solver=args.solver,
        reference_camera=args.reference_camera, reference_video=args.reference_video,
        truth=args.simulate_annotator, frames=pipeline.parse_frames(args.frames) if args.frames else None,
        overwrite=args.overwrite, setup_frame=args.setup_frame, verify_every=args.verify_every,
        render=not args.no_render)


def blender_steps(result_path, settings, source, truth, ref_camera, outcome) -> dict:
    """Key the armature, save ``scene.blend``, export ``motion.bvh``, render ``verify/``.

    Everything here is the add-on's own code (:mod:`addon.armature` and the verification /
    export modules); this only sequences it for a headless run.  Seconds go into
    ``outcome.timings`` ("keying", "blend", "bvh", "verify").  A part whose add-on module
    is missing is reported on stderr and in the report, never faked.
    """
    if not settings.render:
        return {}
    import time
    import bpy
    from ..engine import results
    from . import armature

    paths = {}
    t = outcome.timings
    result = results.load(result_path)
    n = int(result["joints_3d"].shape[0])
    t0 = time.monotonic()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, n
    scene.render.fps = max(1, int(round(source.fps)))
    if "limb_lengths" in result:
        lengths = result["limb_lengths"]
    else:
        from .posemath import result_lengths
        lengths = result_lengths(result["joints_3d"])[0]
    arm = armature.build_armature(bpy.context, lengths)
    armature.key_armature(bpy.context, arm, result, frame_start=1)
    t["keying"] = time.monotonic() - t0

    t0 = time.monotonic()
    blend = settings.out / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend.resolve()), check_existing=False, compress=True)
    for stale in (settings.out / "scene.blend1",):
        stale.unlink(missing_ok=True)
    paths["blend"] = blend
    t["blend"] = time.monotonic() - t0

    missing = []
    export = _optional_module("export")
    if export is not None and hasattr(export, "export_bvh"):
        t0 = time.monotonic()
        paths["bvh"] = export.export_bvh(bpy.context, arm, settings.out / "motion.bvh")
        t["bvh"] = time.monotonic() - t0
    else:
        missing.append("motion.bvh (addon.export.export_bvh does not exist yet)")
    verify = _optional_module("verify")
    if verify is not None and hasattr(verify, "render_verification") and ref_camera is not None:
        t0 = time.monotonic()
        written = verify.render_verification(bpy.context, arm, result, settings.out / "verify", source=source,
                                             reference_camera=ref_camera, reference_video=settings.reference_video,
                                             every=settings.verify_every)
        paths.update({"verify": settings.out / "verify", "verify_sheet": written.get("sheet")})
        t["verify"] = time.monotonic() - t0
    elif ref_camera is None:
        missing.append("verify/ (no --reference-camera given)")
    else:
        missing.append("verify/ (addon.verify.render_verification does not exist yet)")
    for m in missing:
        print(f"note: not written: {m}", file=sys.stderr)
    outcome.headline.setdefault("not_written", []).extend(missing)
    return paths


def _optional_module(name: str):
    """``keypose.addon.<name>`` if the add-on has it, else None."""
    try:
        return importlib.import_module(f"{__package__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.endswith(f".{name}"):
            return None
        raise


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
        lines.append(f"{name}: {path}")
    stream.write("\n".join(lines) + ("\n" if lines else ""))
    stream.flush()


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
    from ..engine.progress import ConsoleProgress
    pipeline = _pipeline()
    try:
        settings = settings_from_args(args)
        outcome = pipeline.run(settings, progress=ConsoleProgress(), log=print, blender_steps=blender_steps)
    except pipeline.BatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except engine.EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return pipeline.EXIT_BAD_INPUT
    except (engine.Cancelled, KeyboardInterrupt):
        print("cancelled", file=sys.stderr)
        return pipeline.EXIT_CANCELLED
    except Exception:  # a bug: show it whole
        traceback.print_exc()
        return pipeline.EXIT_INTERNAL
    if outcome.code != pipeline.EXIT_OK:
        print(outcome.message, file=sys.stderr)
        return outcome.code
    print_summary(outcome)
    return pipeline.EXIT_OK


if __name__ == "__main__":
    sys.exit(_load_package().main())
