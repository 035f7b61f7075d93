"""Arms raised above the head for seconds: a scene from the prior's motion, localisation and the method on it.

Usage::

    python -m bench.raised [--clip 13/13_10] [--frames 0:600] [--whole] [--build-only]

1. The clip (CMU subject 13 trial 10 by default: reaching up on tiptoe, both wrists above
   the head for up to 4.8 s at a time, 68% of its 599 frames) is read from
   ``../shared/data/prior/Przestr_motion-capture/data/``: training data, so tuning on it is
   allowed.  Its cgspeed skeleton (``hip``, ``lShldr``, ``lThigh``, ...) is not one the scene
   builder knows, so :func:`convert` writes a copy with the CMU bone names of
   :mod:`scenes.bvh_map`, a toe joint at each foot's end site and the rest pose (a T-pose)
   prepended as the build frame the builder skips.  Nothing else changes: the motion is the
   file's.
2. ``scenes.build`` renders it (the converted copy is kept as ``motion.bvh`` in the scene folder) (640x360, 30 fps, broadcast camera, both views) into
   ``out/bench/scenes/raised_<name>``, the same options as the bench's CMU clips.
3. :func:`bench.localise.run` scores head and feet against the truth; the share of frames
   not flagged lost is the issue's figure (>= 95%).
4. ``--whole``: the batch with the simulated annotator (:func:`bench.run.run_clip`):
   keyframes, PCK and PA-MPJPE.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)

PRIOR = ROOT.parent / "shared" / "data" / "prior" / "Przestr_motion-capture" / "data"
if not PRIOR.is_dir():  # a worktree under /work/wt/<branch>
    PRIOR = Path("/work/shared/data/prior/Przestr_motion-capture/data")
SCENES = ROOT / "out" / "bench" / "scenes"

# cgspeed bone -> the CMU name scenes.bvh_map's "cmu" table expects.
RENAME = {"hip": "Hips", "abdomen": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head",
          **{f"{s}{a}": f"{side}{b}" for s, side in (("l", "Left"), ("r", "Right"))
             for a, b in (("Shldr", "Arm"), ("ForeArm", "ForeArm"), ("Hand", "Hand"),
                          ("Thigh", "UpLeg"), ("Shin", "Leg"), ("Foot", "Foot"))}}


def convert(src: Path, dst: Path) -> Path:
    """Write ``src`` (cgspeed BVH) as a BVH the scene builder reads: CMU names, toes, a T-pose frame 1.

    Each ``lFoot``/``rFoot`` end site becomes a ``LeftToeBase``/``RightToeBase`` joint (three
    rotation channels, always 0) with the same offset, so the mannequin's shoe has a toe to
    point at.  Frame 1 is the rest pose (every rotation 0: cgspeed's rest is a T-pose) at the
    first frame's root position.
    """
    lines = Path(src).read_text().splitlines()
    out, toe_after, cols, current, i = [], [], 0, None, 0
    while not lines[i].strip().upper().startswith("MOTION"):
        words = lines[i].split()
        indent = lines[i][:len(lines[i]) - len(lines[i].lstrip())]
        if words and words[0] in ("ROOT", "JOINT"):
            current = words[1]
            out.append(f"{indent}{words[0]} {RENAME.get(current, current)}")
        elif words and words[0] == "CHANNELS":
            cols += int(words[1])
            out.append(lines[i])
        elif words[:2] == ["End", "Site"] and current in ("lFoot", "rFoot"):
            offset = lines[i + 2].strip()                  # "{", "OFFSET x y z", "}"
            name = ("Left" if current == "lFoot" else "Right") + "ToeBase"
            out += [f"{indent}JOINT {name}", f"{indent}{{", f"{indent}  {offset}",
                    f"{indent}  CHANNELS 3 Zrotation Xrotation Yrotation",
                    f"{indent}  End Site", f"{indent}  {{", f"{indent}    OFFSET 0 0 1", f"{indent}  }}",
                    f"{indent}}}"]
            toe_after.append(cols)
            i += 4
            continue
        else:
            out.append(lines[i])
        i += 1
    frames = int(lines[i + 1].split(":")[1])
    frame_time = lines[i + 2].split(":")[1].strip()
    motion = [ln.split() for ln in lines[i + 3:i + 3 + frames]]
    rest = ["0"] * cols
    rest[:3] = motion[0][:3]                                # root position of frame 1
    body = []
    for values in [rest] + motion:
        row, prev = [], 0
        for at in toe_after:
            row += values[prev:at] + ["0", "0", "0"]
            prev = at
        body.append(" ".join(row + values[prev:]))
    out += ["MOTION", f"Frames: {frames + 1}", f"Frame Time: {frame_time}"] + body
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    from keypose.engine.fileio import atomic_write_bytes
    atomic_write_bytes(dst, ("\n".join(out) + "\n").encode())
    return dst


def build(clip: str = "13/13_10", frames: str = "0:599", size: str = "640x360", log=print) -> Path:
    """Convert the prior clip and render its scene (reused while unchanged); the scene folder."""
    from keypose.addon import demo
    name = Path(clip).name
    scene = (SCENES / f"raised_{name}").resolve()   # the same path from main and from a worktree
    bvh = convert(PRIOR / f"{clip}.bvh", scene / "motion.bvh")
    scene, seconds, built = demo.ensure_scene(bvh, scene, ["--fps", "30", "--frames", frames, "--size", size],
                                              log=log, nice=True)
    if built:
        log(f"scene {scene} built in {seconds:.0f} s")
    return scene


def run(scene=None, log=print) -> dict:
    """Localisation figures of the raised-arms scene (built first when absent)."""
    from bench import localise
    scene = Path(scene) if scene is not None else build(log=log)
    fig = localise.run(scene, log=log)
    fig["found share"] = 1.0 - fig["lost frames"] / fig["frames"]
    log(f"found on {fig['found share']:.3f} of frames (target >= 0.95)")
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.raised", description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", default="13/13_10", help="prior clip under Przestr_motion-capture/data")
    ap.add_argument("--frames", default="0:599")
    ap.add_argument("--build-only", action="store_true")
    ap.add_argument("--whole", action="store_true", help="also the batch with the simulated annotator")
    args = ap.parse_args(argv)
    scene = build(args.clip, args.frames)
    if args.build_only:
        return 0
    run(scene)
    if args.whole:
        from bench.run import run_clip
        fig = run_clip(scene.name, scene / "motion.bvh", ["--fps", "30", "--frames", args.frames],
                       "640x360")
        h, m = fig["headline"], fig["metrics"]
        print(f"keyframes {h.get('keyframes_upper')} / {h.get('keyframes_lower')} / {h.get('keyframes')};"
              f" PCK@10% {m.get('pck_10'):.3f}; PA-MPJPE {m.get('pa_mpjpe_mm'):.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
