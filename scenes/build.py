"""Build a synthetic ground-truth scene: BVH motion -> mannequin on a tennis court, filmed by
a panning broadcast camera and a reference camera, rendered to PNGs, with exact truth.

Usage (cwd = repo root)::

    python -m scenes.build --bvh scenes/motion/cmu_002_07.bvh --out out/scenes/x [options]
    blender -b -P scenes/build.py -- --bvh ... --out ...

Frame numbering: line 1 of a BVH's MOTION section (BVH frame 1) is a prepended T-pose and
is skipped (it is only the mannequin's build pose).  Output frame ``i`` (0-based) shows the
motion at time ``i / fps`` seconds after BVH frame 2, linearly interpolated between BVH
frames (Blender's F-curves are linear for imported BVH).  ``--frames A:B`` keeps output
frames ``A <= i < B`` (Python slice; ``A:`` runs to the end); file ``main/00000.png`` and
row 0 of the truth are output frame ``A``.

Outputs in ``--out DIR``: ``main/%05d.png``, ``reference/%05d.png`` (unless
``--no-render``), ``main.mp4`` (``--mp4``), ``truth.npz`` (see ARCHITECTURE.md, "Scene
truth"), ``scene.json`` (every option; ``--from-json`` rebuilds the same scene), and an
empty ``COMPLETE`` written last.  Exit status 2 with one ``error:`` line on bad input.

Layout: one bpy program Blender runs as a script (``blender -P``); its steps share the scene being built.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # run as ``blender -P scenes/build.py``
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import scenes  # noqa: E402,F401  (loads the repository as ``keypose``: one engine per process)
from keypose.engine import fileio, skeleton  # noqa: E402
from keypose.engine.progress import ConsoleProgress, report  # noqa: E402
from scenes import cameras  # noqa: E402
from scenes.bvh_map import SceneError, choose_table, read_bvh_info, sha1_of  # noqa: E402

FORMAT, VERSION = "keypose-scene", 1
SENSOR_WIDTH_MM = 36.0
DEFAULTS = {"fps": 30.0, "frames": None, "size": "640x360", "engine": "workbench",
            "camera": "broadcast", "racket": False, "noise": 0.0, "motion_blur": False,
            "mp4": False, "seed": 0, "preset": "easy"}
PNG = "%05d.png"
HARD_OPTIONS = {"engine": "cycles", "motion_blur": True, "mp4": True}
"""Options ``--preset hard`` implies (one given on the command line wins); the rest of the
preset (clutter, clothes, lights, the re-read H.264) is scenes/hard.py."""


# ----------------------------------------------------------------------------- options
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m scenes.build", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bvh", help="BVH motion file (CC_Base_* or CMU bone names)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--fps", type=float, help="output frame rate (default 30)")
    ap.add_argument("--frames", help="A:B output frames after resampling, 0-based, B excluded "
                                     "(default: all)")
    ap.add_argument("--size", help="WxH pixels (default 640x360)")
    ap.add_argument("--engine", choices=("workbench", "cycles"))
    ap.add_argument("--camera", choices=("broadcast", "static"), help="main camera (default broadcast)")
    ap.add_argument("--racket", action="store_true", default=None, help="racket in the right hand")
    ap.add_argument("--noise", type=float, help="Gaussian image noise, sigma in 8-bit levels (seeded)")
    ap.add_argument("--motion-blur", action="store_true", default=None, help="motion blur (Cycles only)")
    ap.add_argument("--mp4", action="store_true", default=None, help="also write DIR/main.mp4 (H.264)")
    ap.add_argument("--seed", type=int, help="seed of the camera shake and the noise (default 0)")
    ap.add_argument("--preset", choices=("easy", "hard"),
                    help="hard: clutter, dark clothes, Cycles, motion blur, H.264 (scenes/hard.py)")
    ap.add_argument("--no-render", action="store_true", help="write truth.npz and scene.json only")
    ap.add_argument("--from-json", help="take every option from a scene.json")
    return ap


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise SceneError(f"bad --size {text!r}: expected WxH, e.g. 640x360") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise SceneError(f"bad --size {text!r}: width and height must be 16..8192 px")
    return w, h


def available_frames(n_bvh: int, bvh_fps: float, fps: float) -> int:
    """Output frames that fit in the clip: BVH frames 2..n span ``(n - 2) / bvh_fps`` s."""
    return int(np.floor((n_bvh - 2) / bvh_fps * fps + 1e-6)) + 1


def parse_frames(text, n_avail: int) -> tuple[int, int]:
    if text is None:
        return 0, n_avail
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a = int(parts[0]) if parts[0].strip() else 0
        b = int(parts[1]) if parts[1].strip() else n_avail
    except ValueError:
        raise SceneError(f"bad --frames {text!r}: expected A:B (0-based, B excluded)") from None
    if not 0 <= a < b <= n_avail:
        raise SceneError(f"bad --frames {text!r}: the clip has {n_avail} output frames "
                         f"(0:{n_avail}) at this fps")
    return a, b


def resolve_options(argv) -> tuple[dict, Path, bool]:
    """Command line -> (options recorded in scene.json, out dir, render?)."""
    args = _parser().parse_args(argv)
    given = {k: getattr(args, k) for k in DEFAULTS if getattr(args, k) is not None}
    if args.from_json:
        try:
            saved = json.loads(Path(args.from_json).read_text())
        except (OSError, ValueError) as exc:
            raise SceneError(f"cannot read --from-json {args.from_json}: {exc}") from None
        if saved.get("format") != FORMAT:
            raise SceneError(f"{args.from_json} is not a {FORMAT} file")
        if given or args.bvh:
            raise SceneError("--from-json takes every option from the file; give only --out "
                             f"(and --no-render), not {', '.join(sorted(given) or ['--bvh'])}")
        opts = {**DEFAULTS, **saved["options"]}   # older scene.json files lack newer keys
        # a relative path in scene.json is relative to the repository root
        opts["bvh"] = str(ROOT / saved["bvh"]["path"])
        opts["bvh_sha1"] = saved["bvh"]["sha1"]
    else:
        if not args.bvh:
            raise SceneError("--bvh FILE is required (or --from-json scene.json)")
        opts = {**DEFAULTS, **given, "bvh": args.bvh}
        if opts["preset"] == "hard":
            opts.update({k: v for k, v in HARD_OPTIONS.items() if k not in given})
    opts["bvh"] = str(Path(opts["bvh"]).resolve())
    opts["fps"] = float(opts["fps"])
    if not 1 <= opts["fps"] <= 240:
        raise SceneError(f"bad --fps {opts['fps']}: must be 1..240")
    if opts["noise"] < 0:
        raise SceneError(f"bad --noise {opts['noise']}: sigma must be >= 0")
    if opts["motion_blur"] and opts["engine"] != "cycles":
        raise SceneError("--motion-blur needs --engine cycles (Workbench has no motion blur)")
    w, h = parse_size(opts["size"])
    if opts["mp4"] and (w % 2 or h % 2):
        raise SceneError(f"bad --size {opts['size']}: H.264 needs even width and height")
    opts["size"] = f"{w}x{h}"
    return opts, Path(args.out), not args.no_render


def prepare_out(out: Path) -> None:
    """Make the folder writable and not complete-looking: drop COMPLETE and stale outputs."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise SceneError(f"output folder {out} is not writable: {exc.strerror or exc}") from None
    (out / "COMPLETE").unlink(missing_ok=True)
    # truth.npz / scene.json are replaced atomically at the end; without COMPLETE an old
    # pair does not count as a finished scene.
    (out / "main.mp4").unlink(missing_ok=True)
    for view in ("main", "reference"):
        for f in (out / view).glob("[0-9][0-9][0-9][0-9][0-9].png"):
            f.unlink()


# ------------------------------------------------------------------------------- bpy
@contextlib.contextmanager
def quiet():
    """Silence Blender's chatter on stdout (C-level too): progress goes to stderr."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _import_bvh(bpy, path: Path):
    """Blender's bundled importer, called as its operator would (metres, Z up), but
    directly so a failure is one exception rather than an operator traceback on stderr."""
    import addon_utils
    from bpy_extras.io_utils import axis_conversion
    with quiet():
        addon_utils.enable("io_anim_bvh", default_set=True)
        from io_anim_bvh import import_bvh
        before = set(bpy.data.objects)
        try:
            import_bvh.load(bpy.context, str(path), global_scale=0.01, rotate_mode="NATIVE",
                            frame_start=1, use_fps_scale=False, update_scene_fps=False,
                            update_scene_duration=False, report=lambda *a: None,
                            global_matrix=axis_conversion(from_forward="-Z", from_up="Y").to_4x4())
        except Exception as exc:    # the importer raises bare Exceptions on bad files
            raise SceneError(f"Blender's BVH importer failed on {path}: "
                             f"{type(exc).__name__}: {exc}") from None
    arms = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
    if len(arms) != 1:
        raise SceneError(f"Blender's BVH importer made no armature from {path}")
    return arms[0]


def _set_render(bpy, scene, opts, w, h, bvh_fps):
    from scenes.palette import COLOURS, srgb_to_linear
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.color_depth = "8"
    r.dither_intensity = 0.0          # dither would break the homogeneous colours
    r.film_transparent = False
    scene.display_settings.display_device = "sRGB"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = bpy.data.worlds.new("kp_world")
    bg = tuple(srgb_to_linear(COLOURS["world"]))
    world.color = bg
    scene.world = world
    if opts["engine"] == "workbench":
        r.engine = "BLENDER_WORKBENCH"
        sh = scene.display.shading
        sh.light = "FLAT"
        sh.color_type = "MATERIAL"
        sh.show_object_outline = False
        sh.show_cavity = False
        sh.show_shadows = False
        sh.show_specular_highlight = False
        scene.display.render_aa = "8"
    else:
        r.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 32
        scene.cycles.use_denoising = True
        if world.node_tree is None:
            world.use_nodes = True
        node = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
        node.inputs["Color"].default_value = bg + (1.0,)
        node.inputs["Strength"].default_value = 1.0
        sun = bpy.data.objects.new("kp_sun", bpy.data.lights.new("kp_sun", "SUN"))
        sun.data.energy = 3.0
        sun.rotation_euler = (np.radians(40), 0.0, np.radians(30))
        scene.collection.objects.link(sun)
        if opts["motion_blur"]:
            r.use_motion_blur = True
            # 180-degree shutter: half an output frame, in Blender (BVH) frames.
            r.motion_blur_shutter = 0.5 * bvh_fps / opts["fps"]


def _add_camera(bpy, scene, name, loc, quat, f_px, times, w):
    cam = bpy.data.cameras.new(name)
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = SENSOR_WIDTH_MM
    cam.clip_start, cam.clip_end = 0.5, 250.0
    obj = bpy.data.objects.new(name, cam)
    obj.rotation_mode = "QUATERNION"
    scene.collection.objects.link(obj)
    for i, fb in enumerate(times):
        obj.location = loc[i]
        obj.rotation_quaternion = quat[i]
        cam.lens = f_px[i] * SENSOR_WIDTH_MM / w
        obj.keyframe_insert("location", frame=fb)
        obj.keyframe_insert("rotation_quaternion", frame=fb)
        cam.keyframe_insert("lens", frame=fb)
    return obj


def _check_camera(obj, dg, w, h, K, R, t, i):
    """The camera Blender renders with is the truth's, up to float32 (else a bug here)."""
    ev = obj.evaluated_get(dg)
    Rb, tb = cameras.from_blender(np.array(ev.matrix_world)[None])
    fb = ev.data.lens / SENSOR_WIDTH_MM * w
    if (np.abs(Rb[0] - R).max() > 1e-5 or np.abs(tb[0] - t).max() > 1e-4 * (1 + np.abs(t).max())
            or abs(fb - K[0, 0]) > 1e-5 * K[0, 0]):
        raise SceneError(f"internal: Blender's camera {obj.name} at output frame {i} is not "
                         "the one recorded in the truth")


def _set_frame(scene, fb):
    whole = int(np.floor(fb + 1e-9))
    scene.frame_set(whole, subframe=float(max(fb - whole, 0.0)))


def _points(arm_ev, spec_list, M):
    """World positions of [(bone, local point)] averaged; ``M`` the armature's world matrix."""
    acc = np.zeros(3)
    for bone, p in spec_list:
        acc += (np.array(arm_ev.pose.bones[bone].matrix) @ np.append(p, 1.0))[:3]
    return (M @ np.append(acc / len(spec_list), 1.0))[:3]


def _encode_mp4(bpy, out: Path, n: int, fps: float, w: int, h: int, quality: str = "HIGH"):
    """main/*.png -> main.mp4 (H.264) through Blender's FFmpeg output and its sequencer."""
    enc = bpy.data.scenes.new("kp_encode")
    enc.render.resolution_x, enc.render.resolution_y = w, h
    enc.render.resolution_percentage = 100
    rate = round(fps)
    enc.render.fps, enc.render.fps_base = rate, rate / fps
    enc.frame_start, enc.frame_end = 1, n
    se = enc.sequence_editor_create()
    strip = se.strips.new_image("main", str(out / "main" / (PNG % 0)), channel=1, frame_start=1)
    for i in range(1, n):
        strip.elements.append(PNG % i)
    enc.view_settings.view_transform = "Standard"
    ims = enc.render.image_settings
    if hasattr(ims, "media_type"):
        ims.media_type = "VIDEO"
    ims.file_format = "FFMPEG"
    ff = enc.render.ffmpeg
    ff.format, ff.codec = "MPEG4", "H264"
    ff.constant_rate_factor = quality
    ff.gopsize = max(1, rate)
    tmp = out / ".main_encoding_"
    enc.render.filepath = str(tmp)
    enc.render.use_file_extension = True
    with quiet():
        bpy.ops.render.render(animation=True, scene=enc.name)
    made = sorted(out.glob(".main_encoding_*"))
    if not made:
        raise SceneError(f"FFmpeg output wrote no video in {out}")
    os.replace(made[-1], out / "main.mp4")
    bpy.data.scenes.remove(enc)


def _add_noise(path: Path, sigma: float, seed: int, view: int, i: int):
    import cv2
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    rng = np.random.default_rng([seed, view, i])
    noisy = img.astype(np.float32) + rng.normal(0.0, sigma, img.shape).astype(np.float32)
    cv2.imwrite(str(path), np.clip(np.rint(noisy), 0, 255).astype(np.uint8))


def build(opts: dict, out: Path, render: bool = True, progress=None) -> Path:
    """Build the scene described by ``opts`` (as recorded in scene.json) into ``out``.

    Returns
    -------
    Path of the written truth.npz.

    Raises
    ------
    SceneError
        Bad BVH, unknown skeleton, bad option, unwritable folder, BVH changed since the
        scene.json was written.
    """
    bvh = Path(opts["bvh"])
    info = read_bvh_info(bvh)
    table_name, table = choose_table(info.bones, bvh)
    sha1 = sha1_of(bvh)
    if opts.get("bvh_sha1") and opts["bvh_sha1"] != sha1:
        raise SceneError(f"{bvh} has changed since the scene.json was written "
                         f"(sha1 {sha1}, expected {opts['bvh_sha1']})")
    opts = {**opts, "bvh_sha1": sha1}
    fps = opts["fps"]
    n_avail = available_frames(info.frames, info.fps, fps)
    a, b = parse_frames(opts["frames"], n_avail)
    opts["frames"] = f"{a}:{b}"
    w, h = parse_size(opts["size"])
    prepare_out(out)

    import bpy
    from mathutils import Matrix
    from scenes import mannequin

    with quiet():
        bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    arm = _import_bvh(bpy, bvh)
    coll = scene.collection
    n = b - a
    out_times = (a + np.arange(n)) / fps                     # s after BVH frame 2
    blender_frames = 2.0 + out_times * info.fps              # BVH frame k at Blender frame k

    # Dress the build pose (BVH frame 1, the T-pose) with the armature at the origin.
    arm.matrix_world = Matrix.Identity(4)
    scene.frame_set(1)
    mats = mannequin.make_materials()
    man = mannequin.build(arm, table, bool(opts["racket"]), coll, mats)
    body = [p.obj for p in man.parts]
    local_verts = []
    for obj in body:
        v = np.empty(len(obj.data.vertices) * 3)
        obj.data.vertices.foreach_get("co", v)
        local_verts.append(np.c_[v.reshape(-1, 3), np.ones(len(v) // 3)])

    # Pass 1 over the whole clip (so any --fps or --frames sees the same world): which
    # way the player faces, where they stand, how low the body gets.
    dg = bpy.context.evaluated_depsgraph_get()

    def hips(world):
        arm_ev = arm.evaluated_get(dg)
        return (_points(arm_ev, man.joint_spec["l_hip"], world),
                _points(arm_ev, man.joint_spec["r_hip"], world))

    # BVH frames 2, 2 + stride, ...: about 30 samples per second of motion, a set fixed in
    # BVH frames so it does not depend on the options.
    stride = max(1, int(round(info.fps / 30.0)))
    clip_frames = range(2, info.frames + 1, stride)
    n_clip = len(clip_frames)
    pelvis, lateral, lowest = np.zeros((n_clip, 3)), np.zeros((n_clip, 3)), np.inf
    for i, frame in enumerate(clip_frames):
        scene.frame_set(frame)
        lh, rh = hips(np.eye(4))
        pelvis[i], lateral[i] = 0.5 * (lh + rh), lh - rh
        for obj, v in zip(body, local_verts):
            lowest = min(lowest, float((np.array(obj.evaluated_get(dg).matrix_world) @ v.T)[2].min()))
        report(progress, i + 1, n_clip, "scene: sampling the clip")
    fwd = np.cross(lateral, [0.0, 0.0, 1.0])
    fwd = (fwd[:, :2] / np.linalg.norm(fwd[:, :2], axis=1, keepdims=True)).mean(axis=0)
    # Normalise the world: the player faces +y on average, stands round the origin, the
    # lowest point of the body touches the ground z = 0.
    yaw = np.pi / 2 - np.arctan2(fwd[1], fwd[0])
    c, s = np.cos(yaw), np.sin(yaw)
    M = np.eye(4)
    M[:2, :2] = [[c, -s], [s, c]]
    centre = (M[:3, :3] @ pelvis.mean(axis=0))
    M[:3, 3] = [-centre[0], -centre[1], -lowest]
    arm.matrix_world = Matrix(M.tolist())      # mathutils.Matrix takes rows
    # The pelvis track of the output frames, for the camera operators.
    pelvis_w = np.zeros((n, 3))
    for i, fb in enumerate(blender_frames):
        _set_frame(scene, fb)
        pelvis_w[i] = np.mean(hips(M), axis=0)
    mannequin.build_court(coll, mats)
    if opts["preset"] == "hard":
        from scenes import hard
        hard.dress(man, mats, coll, pelvis_w, opts["seed"])
    forward = np.array([0.0, 1.0, 0.0])

    # Cameras, keyframed at the output times so motion blur sees them move.
    # The truth keeps these exact (float64) cameras; each frame checks that Blender's
    # evaluated camera (float32) is the same one.
    rigs = (cameras.broadcast_rig(pelvis_w, forward, man.height, out_times, fps, h,
                                  opts["seed"], static=opts["camera"] == "static"),
            cameras.reference_rig(pelvis_w, forward, man.height, fps, h))
    cams = [_add_camera(bpy, scene, name, *cameras.to_blender(R, t), f, blender_frames, w)
            for name, (R, t, f) in zip(("kp_main", "kp_reference"), rigs)]
    cam_main, cam_ref = cams
    _set_render(bpy, scene, opts, w, h, info.fps)
    if opts["preset"] == "hard":
        hard.light(scene)
    scene.frame_start, scene.frame_end = int(blender_frames[0]), int(np.ceil(blender_frames[-1]))

    J = skeleton.J
    jw = np.zeros((n, J, 3))
    Ks = np.stack([cameras.intrinsics(f, w, h) for _, _, f in rigs])
    Rs = np.stack([R for R, _, _ in rigs])
    ts = np.stack([t for _, t, _ in rigs])
    feet_w = np.zeros((n, 2, 3))
    visible = np.zeros((n, J), dtype=bool)
    height_px = np.zeros(n)
    own = [[k for k, p in enumerate(man.parts) if name in p.joints] for name in skeleton.JOINT_NAMES]
    body_names = {o.name: k for k, o in enumerate(body)}
    main_dir, ref_dir = out / "main", out / "reference"
    if render:
        main_dir.mkdir(exist_ok=True)
        ref_dir.mkdir(exist_ok=True)
    label = "scene: rendering" if render else "scene: truth"
    for i, fb in enumerate(blender_frames):
        _set_frame(scene, fb)
        dg = bpy.context.evaluated_depsgraph_get()
        arm_ev = arm.evaluated_get(dg)
        Mw = np.array(arm_ev.matrix_world)
        for j, name in enumerate(skeleton.JOINT_NAMES):
            jw[i, j] = _points(arm_ev, man.joint_spec[name], Mw)
        for k, spec in enumerate(man.shoe_spec):
            feet_w[i, k] = _points(arm_ev, [spec], Mw)
        for v, cam in enumerate(cams):
            _check_camera(cam, dg, w, h, Ks[v, i], Rs[v, i], ts[v, i], i)
        verts = np.concatenate([(np.array(o.evaluated_get(dg).matrix_world) @ lv.T).T[:, :3]
                                for o, lv in zip(body, local_verts)])
        _, px = cameras.project(verts[None], Ks[0, i:i + 1], Rs[0, i:i + 1], ts[0, i:i + 1])
        height_px[i] = px[0, :, 1].max() - px[0, :, 1].min()
        visible[i] = _visibility(bpy, scene, dg, Rs[0, i], ts[0, i], jw[i],
                                 man.joint_radius, own, body_names)
        if render:
            for v, (cam, d) in enumerate(((cam_main, main_dir), (cam_ref, ref_dir))):
                scene.camera = cam
                if opts["preset"] == "hard":
                    scene.render.engine = hard.ENGINES[v]
                scene.render.filepath = str(d / (PNG % i))
                with quiet():
                    bpy.ops.render.render(write_still=True)
                if opts["noise"] > 0:
                    _add_noise(d / (PNG % i), opts["noise"], opts["seed"], v, i)
        report(progress, i + 1, n, label)

    if render and opts["mp4"]:
        hard_preset = opts["preset"] == "hard"
        _encode_mp4(bpy, out, n, fps, w, h, hard.MP4_QUALITY if hard_preset else "HIGH")
        if hard_preset:
            hard.reread_mp4(out, n)

    cam_pts, px = cameras.project(jw, Ks[0], Rs[0], ts[0])
    cam_ref_pts, px_ref = cameras.project(jw, Ks[1], Rs[1], ts[1])
    _, feet_px = cameras.project(feet_w, Ks[0], Rs[0], ts[0])
    truth = dict(
        joint_names=np.array(skeleton.JOINT_NAMES), joints_world=jw,
        joints_cam=cam_pts, joints_cam_ref=cam_ref_pts, joints_2d=px, joints_2d_ref=px_ref,
        visible=visible, K=Ks[0], R=Rs[0], t=ts[0], K_ref=Ks[1], R_ref=Rs[1], t_ref=ts[1],
        feet_2d=feet_px, height_px=height_px, fps=np.float64(fps), width=np.int64(w),
        height=np.int64(h), frames=np.arange(a, b), person_height=np.float64(man.height))
    bad = [k for k, v in truth.items() if v.dtype.kind == "f" and not np.all(np.isfinite(v))]
    if bad:
        raise SceneError(f"non-finite truth in {', '.join(bad)} (camera behind the player?)")
    record = {
        "format": FORMAT, "version": VERSION,
        "bvh": {"path": _portable(bvh), "name": bvh.name, "sha1": sha1, "skeleton": table_name,
                "frames": info.frames, "fps": info.fps},
        "frames": {"first": a, "stop": b, "count": n,
                   "note": "output frame i is BVH time i/fps after BVH frame 2 (frame 1, "
                           "the T-pose, is skipped); row r of truth = output frame first + r"},
        "rendered": bool(render),
        "options": {k: opts[k] for k in DEFAULTS},
        "blender": bpy.app.version_string,
    }
    fileio.atomic_savez(out / "truth.npz", **truth)
    fileio.atomic_write_json(out / "scene.json", record)
    fileio.atomic_write_bytes(out / "COMPLETE", b"")
    return out / "truth.npz"


def _portable(path: Path) -> str:
    """The BVH path for scene.json: relative to the repository root when inside it."""
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(path.resolve())


def _visibility(bpy, scene, dg, R, t, joints, radius, own, body_names):
    """(J,) bool: seen from the main camera, the first body surface on the ray to the joint
    is the joint's own part, no deeper than ``radius`` above it (so a limb pointing at the
    camera hides its far end).  The racket and the court do not hide joints."""
    from mathutils import Vector
    centre = -R.T @ t
    vis = np.ones(len(joints), dtype=bool)
    for j, p in enumerate(joints):
        d = p - centre
        dist = float(np.linalg.norm(d))
        d /= dist
        origin, travelled = centre.copy(), 0.0
        for _ in range(16):
            hit, loc, _n, _i, obj, _m = scene.ray_cast(dg, Vector(origin), Vector(d),
                                                       distance=dist - travelled)
            if not hit:
                break
            loc = np.array(loc)
            k = body_names.get(obj.name)
            if k is not None:
                vis[j] = k in own[j] and np.linalg.norm(loc - p) <= radius[j]
                break
            step = float(np.dot(loc - origin, d)) + 1e-4     # racket or court: look past
            origin, travelled = origin + step * d, travelled + step
            if travelled >= dist:
                break
    return vis


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    try:
        opts, out, render = resolve_options(argv)
        t0 = time.monotonic()
        build(opts, out, render, ConsoleProgress())
        print(f"scene written to {out} in {time.monotonic() - t0:.1f} s", file=sys.stderr)
        return 0
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
