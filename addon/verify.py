"""Cameras from known parameters and the verification render (the paper's Fig. 11).

:func:`camera_from_krt` builds a Blender camera (animated if the parameters are per frame)
from OpenCV ``K, R, t``; :func:`render_verification` renders the armature from the
reference camera every k-th frame and writes ``verify/frame_XXXXX.png`` (reference frame |
render | input frame with 2D joints) plus ``verify/contact_sheet.png``.
"""
from __future__ import annotations

from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Matrix

from ..engine import EngineError
from ..runner import compose, posemath
from . import anim_compat, armature, jobs, tracks


def camera_from_krt(context, name: str, K, R, t, width: int, height: int, frame_start: int = 1,
                    collection=None):
    """Create or update camera ``name`` matching OpenCV cameras.

    Parameters
    ----------
    K : ndarray of shape (3, 3) or (N, 3, 3)
        Intrinsics; a per-frame focal length (zoom) is keyed as the lens, the principal
        point must stay put.
    R, t : ndarray of shape (3, 3), (3,) or (N, 3, 3), (N, 3)
        World -> camera (``x_cam = R @ x_world + t``).  Per-frame values animate the camera
        from scene frame ``frame_start`` on.
    width, height : int
        Image size; stored on the camera (``keypose_width``/``keypose_height``) for renders.
    collection : bpy.types.Collection, optional
        Where a new camera is linked (default the scene's master collection).
    """
    K, R, t = (np.asarray(a, float) for a in (K, R, t))
    if R.ndim == 2:
        K, R, t = K[None] if K.ndim == 2 else K, R[None], t[None]
    if K.ndim == 2:
        K = np.broadcast_to(K, (len(R), 3, 3))
    if not (len(K) == len(R) == len(t)) or R.shape[1:] != (3, 3) or t.shape[1:] != (3,):
        raise EngineError(f"camera {name}: K, R, t have shapes {K.shape}, {R.shape}, {t.shape}")
    if np.ptp(K[:, :2, 2], axis=0).max() > 1e-6 * width:
        raise EngineError(f"camera {name}: the principal point moves over the frames; that is not supported")
    first = posemath.blender_camera_from_krt(K[0], R[0], t[0], width, height)
    data = bpy.data.cameras.get(name) or bpy.data.cameras.new(name)
    data.sensor_fit, data.sensor_width, data.lens = first["sensor_fit"], first["sensor_width"], first["lens"]
    data.shift_x, data.shift_y = first["shift_x"], first["shift_y"]
    data.clip_start, data.clip_end = 0.01, 1000.0
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = bpy.data.objects.new(name, data)
    coll = collection if collection is not None else context.scene.collection
    if obj.name not in coll.objects:
        coll.objects.link(obj)
    obj.rotation_mode = 'QUATERNION'
    obj["keypose_width"], obj["keypose_height"] = int(width), int(height)
    obj.matrix_world = Matrix(first["matrix_world"].tolist())
    if len(R) > 1:
        from scipy.spatial.transform import Rotation
        world_rot = np.swapaxes(R, 1, 2) @ posemath.CV_TO_BLENDER_CAMERA
        loc = -np.einsum("nji,nj->ni", R, t)                      # -R^T t
        quat = posemath.hemisphere_continuous(Rotation.from_matrix(world_rot).as_quat(scalar_first=True))
        action = anim_compat.new_action(f"{name} motion")
        anim_compat.assign(obj, action)
        curves = anim_compat.fcurves_for(action, obj)
        frames = frame_start + np.arange(len(R), dtype=np.float64)
        for i in range(3):
            anim_compat.key_curve(curves, "location", i, "Object Transforms", frames, loc[:, i])
        for i in range(4):
            anim_compat.key_curve(curves, "rotation_quaternion", i, "Object Transforms", frames, quat[:, i])
        if np.ptp(K[:, 0, 0]) > 1e-9 * K[0, 0, 0]:      # zoom: key the lens of the camera data
            lens = K[:, 0, 0] * first["sensor_width"] / width
            action = anim_compat.new_action(f"{name} lens")
            anim_compat.assign(data, action)
            anim_compat.key_curve(anim_compat.fcurves_for(action, data), "lens", 0, "Lens", frames, lens)
    return obj


def camera_from_file(context, path, reference: bool = True, frame: int = 0):
    """A camera from an .npz holding ``K, R, t`` (``K_ref, R_ref, t_ref`` for the reference).

    Per-frame arrays (N, ...) animate the camera over all frames (``frame`` is ignored);
    the image size comes from ``width``/``height`` in the file.
    """
    path = Path(bpy.path.abspath(str(path)))
    suffix = "_ref" if reference else ""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in (f"K{suffix}", f"R{suffix}", f"t{suffix}", "width", "height") if k in data}
    except (OSError, ValueError) as exc:
        raise EngineError(f"{path}: cannot read camera parameters: {exc}") from None
    missing = [k for k in (f"K{suffix}", f"R{suffix}", f"t{suffix}", "width", "height") if k not in arrays]
    if missing:
        raise EngineError(f"{path}: missing {missing}")
    s = context.scene.keypose
    start = tracks.engine_to_scene_frame(s.clip, 0) if s.clip is not None else context.scene.frame_start
    name = "Keypose Reference Camera" if reference else "Keypose Main Camera"
    from . import safety
    try:
        with safety.undo_on_error(context):
            return camera_from_krt(context, name, arrays[f"K{suffix}"], arrays[f"R{suffix}"], arrays[f"t{suffix}"],
                                   int(arrays["width"]), int(arrays["height"]), frame_start=start)
    except (EngineError, ValueError, TypeError) as exc:
        raise EngineError(f"{path}: {exc}") from None


def _render_size(camera, clip) -> tuple:
    if "keypose_width" in camera:
        return int(camera["keypose_width"]), int(camera["keypose_height"])
    if clip is not None:
        return tracks.clip_size(clip)
    raise EngineError(f"camera {camera.name}: unknown image size; build it from parameters or pick a reference clip")


def _read_frame(source, i):
    if source is None or not (0 <= i < len(source)):
        return None
    return source.read(i)


def render_verification(context, *, every: int = 10, out_dir=None, engine: str = "BLENDER_WORKBENCH",
                        result=None, max_height: int = 360):
    """Generator: render and compose every ``every``-th frame; yields ``(done, total, label)``.

    Writes ``<out_dir>/verify/frame_XXXXX.png`` per frame (and the raw
    ``render_XXXXX.png``) plus ``contact_sheet.png``; the generator returns the written
    paths (``StopIteration.value``).  Row ``i`` of ``result`` is scene frame
    ``engine_to_scene_frame(clip, i)``.
    """
    from ..engine.frames import open_frames
    s = context.scene.keypose
    cam = s.ref_camera
    if cam is None:
        raise EngineError("no reference camera: pick one or build it from parameters")
    arm = bpy.data.objects.get(armature.ARMATURE_NAME)
    if arm is None:
        raise EngineError("no 'Keypose Skeleton' armature: reconstruct or load a result first")
    width, height = _render_size(cam, s.ref_clip)
    from . import paths
    out = paths.resolve(str(out_dir if out_dir is not None else s.output_dir)) / "verify"
    out.mkdir(parents=True, exist_ok=True)
    scene = context.scene
    main_src = open_frames(tracks.video_path(s.clip)) if s.clip is not None else None
    ref_src = open_frames(tracks.video_path(s.ref_clip)) if s.ref_clip is not None else None
    j2d = None if result is None else np.asarray(result.get("joints_2d"), float)
    conf = None if result is None or "confidence" not in result else np.asarray(result["confidence"], float)
    first = tracks.engine_to_scene_frame(s.clip, 0) if s.clip is not None else scene.frame_start
    n = int(len(j2d)) if j2d is not None else scene.frame_end - first + 1
    rows = list(range(0, n, max(1, every)))

    # The render happens in a scene of its own holding only the armature, its body and the
    # cameras (linked, not copied): the user's scene, its objects, render, Workbench and
    # Cycles settings are never touched, and the scene is removed afterwards.
    # A modal run resumes this generator on later timer ticks, after which bpy references
    # may be stale (undo, edits): keep names and look the data up again at every step.
    cam_name = cam.name
    render_scene = _verification_scene(scene, arm, cam, width, height, engine)
    render_name = render_scene.name
    written, tiles = [], []
    try:
        for done, row in enumerate(rows):
            yield done, len(rows), f"Render verification: frame {row}"
            render_scene = bpy.data.scenes.get(render_name)
            if render_scene is None or bpy.data.objects.get(cam_name) is None:
                raise EngineError("the reference camera was removed during the verification render")
            raw = out / f"render_{row:05d}.png"
            render_scene.render.filepath = str(raw)
            _render_still(render_scene, first + row)
            render = cv2.imread(str(raw), cv2.IMREAD_UNCHANGED)
            if render is None:
                raise EngineError(f"{raw}: the render was not written")
            panels, labels = [], []
            ref = _read_frame(ref_src, row)
            if ref is not None:
                panels.append(ref)
                labels.append("reference video")
            panels.append(compose.over_background(render))
            labels.append("reconstruction (reference camera)")
            frame = _read_frame(main_src, row)
            if frame is not None:
                if j2d is not None:
                    frame = compose.draw_joints(frame, j2d[row], None if conf is None else conf[row])
                panels.append(frame)
                labels.append(f"input frame {row}")
            tile = compose.side_by_side(panels, min(max_height, height), labels)
            path = out / f"frame_{row:05d}.png"
            cv2.imwrite(str(path), tile)
            written.append(path)
            tiles.append(tile)
        sheet = out / "contact_sheet.png"
        cv2.imwrite(str(sheet), compose.contact_sheet(tiles, columns=2 if len(panels) > 2 else 3))
        written.append(sheet)
        yield len(rows), len(rows), "Render verification: contact sheet"
    finally:
        render_scene = bpy.data.scenes.get(render_name)
        if render_scene is not None:
            bpy.data.scenes.remove(render_scene)
    return written


RENDER_SCENE = "Keypose Verification"


def _render_still(render_scene, frame: int) -> None:
    """Render ``render_scene`` at ``frame`` to its filepath, as if it were the active scene
    (the render operator's ``scene=`` argument alone keeps the active scene's frame)."""
    view_layer = render_scene.view_layers[0]
    with bpy.context.temp_override(scene=render_scene, view_layer=view_layer):
        render_scene.frame_set(frame)
        bpy.ops.render.render(write_still=True)


def _verification_scene(scene, arm, cam, width: int, height: int, engine: str):
    """A new scene with the armature, its children and the cameras it needs linked in."""
    render_scene = bpy.data.scenes.new(RENDER_SCENE)
    objects = {arm, cam, *arm.children}
    for obj in list(objects):          # what the armature and the camera follow (a moving main camera)
        parent = obj.parent
        while parent is not None:
            objects.add(parent)
            parent = parent.parent
    for obj in objects:
        render_scene.collection.objects.link(obj)
    render_scene.camera = cam
    render_scene.frame_start, render_scene.frame_end = scene.frame_start, scene.frame_end
    render_scene.render.fps, render_scene.render.fps_base = scene.render.fps, scene.render.fps_base
    r = render_scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    r.film_transparent = True
    r.image_settings.file_format = 'PNG'
    r.image_settings.color_mode = 'RGBA'
    r.engine = engine
    if engine == 'CYCLES':
        render_scene.cycles.device = 'CPU'
        render_scene.cycles.samples = 8
        render_scene.cycles.use_denoising = False
    else:
        render_scene.display.shading.light = 'STUDIO'
        render_scene.display.shading.color_type = 'MATERIAL'
    return render_scene


def verification_job(context) -> jobs.Job:
    """The job of ``keypose.render_verification``: everything happens on the main thread."""
    from ..engine import results
    s = context.scene.keypose
    from . import paths
    result_file = paths.resolve(s.result_path)
    result = results.load(result_file) if result_file.exists() else None
    every, out_dir, engine = s.verify_every, s.output_dir, s.verify_engine

    def apply(context, _value):
        return render_verification(context, every=every, out_dir=out_dir, engine=engine, result=result)
    return jobs.Job("Render verification", None, apply)
