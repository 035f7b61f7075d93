"""A turntable MP4 of the armature over a frame range (issue 14 item 4), rendered by Blender.

Each frame is rendered with Workbench by an orthographic camera circling the person
(:func:`runner.viewmath.orbit`) in a scene of its own holding the armature, its body and the
ground (linked, not copied), one frame per step so a modal run shows progress and Esc stops
it; the frames are then encoded by Blender's FFmpeg writer (H.264 in MP4) from a second
scene's sequencer.  Both scenes, the camera and the frames are removed afterwards, whatever
happens: the user's scene, its camera, frame and render settings stay as they were.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..engine import EngineError
from ..runner import viewmath
from . import check_views, world_scene
from .verify import _render_still

RENDER_SCENE, ENCODE_SCENE, CAMERA = "Keypose Turntable", "Keypose Turntable Encode", "Keypose Turntable Camera"


def _linked_objects(arm) -> set:
    """The armature, what it carries and what it follows, and the ground if there is one."""
    objects = {arm, *arm.children}
    for obj in list(objects):
        parent = obj.parent
        while parent is not None:
            objects.add(parent)
            parent = parent.parent
    ground = bpy.data.objects.get(world_scene.GROUND_NAME)
    if ground is not None and ground.get(world_scene.OWNED):
        objects.add(ground)
    return objects


def _render_scene(source, arm, size: int, made: dict):
    """The render scene and its camera; their names go into ``made`` as they are created."""
    scene = bpy.data.scenes.new(RENDER_SCENE)
    made["scenes"] = scene.name
    for obj in _linked_objects(arm):
        scene.collection.objects.link(obj)
    data = bpy.data.cameras.new(CAMERA)
    made["cameras"] = data.name
    cam = bpy.data.objects.new(CAMERA, data)
    made["objects"] = cam.name
    scene.collection.objects.link(cam)
    scene.camera = cam
    r = scene.render
    r.engine = 'BLENDER_WORKBENCH'
    r.resolution_x = r.resolution_y = size
    r.resolution_percentage = 100
    r.fps, r.fps_base = source.render.fps, source.render.fps_base
    r.image_settings.file_format = 'PNG'
    scene.display.shading.light = 'STUDIO'
    scene.display.shading.color_type = 'MATERIAL'
    scene.view_settings.view_transform = 'Standard'
    return scene, cam


def _encode(frames_dir: Path, count: int, fps: tuple, size: int, out_stem: Path) -> Path:
    """The PNGs ``00000.png ...`` of ``frames_dir`` as one MP4 (Blender's FFmpeg writer)."""
    scene = bpy.data.scenes.new(ENCODE_SCENE)
    try:
        editor = scene.sequence_editor_create()
        strips = editor.strips if hasattr(editor, "strips") else editor.sequences   # 5.0 renamed it
        strip = strips.new_image("frames", str(frames_dir / "00000.png"), 1, 1)
        for i in range(1, count):
            strip.elements.append(f"{i:05d}.png")
        r = scene.render
        scene.frame_start, scene.frame_end = 1, count
        r.resolution_x = r.resolution_y = size
        r.resolution_percentage = 100
        r.fps, r.fps_base = fps
        r.use_sequencer = True
        if hasattr(r.image_settings, "media_type"):     # 5.0: a movie is its own media type
            r.image_settings.media_type = 'VIDEO'
        r.image_settings.file_format = 'FFMPEG'
        r.ffmpeg.format, r.ffmpeg.codec = 'MPEG4', 'H264'
        r.ffmpeg.constant_rate_factor = 'HIGH'
        scene.view_settings.view_transform = 'Standard'
        r.filepath = str(out_stem)
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            bpy.ops.render.render(animation=True)
    finally:
        bpy.data.scenes.remove(scene)
    movies = sorted(out_stem.parent.glob("*.mp4"))
    if not movies:
        raise EngineError("the turntable was rendered but Blender wrote no MP4 (is FFmpeg in this Blender?)")
    return movies[0]


def render_turntable(context, path, frame_start: int, frame_end: int, *, size: int = 384, turns: float = 1.0):
    """Generator: render the turntable, yielding ``(done, total, label)``; returns ``path``.

    Parameters
    ----------
    path : path of the ``.mp4`` to write (replaced atomically)
    frame_start, frame_end : int
        Scene frames, both included.
    size : int
        Square picture side in pixels (even, for H.264).
    turns : float
        Full turns over the range.
    """
    from ..engine.fileio import atomic_write_bytes
    arm = check_views.skeleton(context)
    if frame_end <= frame_start:
        raise EngineError(f"turntable: frames {frame_start}..{frame_end}: give at least two frames, first < last")
    size = max(16, int(size) // 2 * 2)
    frames = list(range(int(frame_start), int(frame_end) + 1))
    total = len(frames) + len(frames) // 10 + 1            # reading the motion costs ~ a tenth of rendering
    joints = []
    for i in range(0, len(frames), 100):
        yield i // 10, total, "Turntable: reading the motion"
        arm = check_views.skeleton(context)      # looked up again: a modal run resumes on later ticks
        joints.append(check_views.armature_joints(context, arm, frames[i:i + 100]))
    source = context.scene
    fps = (source.render.fps, source.render.fps_base)
    orbit = viewmath.orbit(np.concatenate(joints), fps[0] / fps[1], turns)
    done, arm_name = len(frames) // 10, arm.name
    work = Path(tempfile.mkdtemp(prefix="keypose-turntable-"))
    images = set(bpy.data.images)          # rendering adds a "Render Result" image: not left behind
    made = {}
    try:
        scene, cam = _render_scene(source, arm, size, made)
        names = (scene.name, cam.name)
        cam.data.type, cam.data.ortho_scale, cam.data.clip_end = 'ORTHO', orbit["ortho_scale"], orbit["clip_end"]
        for i, frame in enumerate(frames):
            yield done + i, total, f"Turntable: frame {frame}"
            scene, cam = bpy.data.scenes.get(names[0]), bpy.data.objects.get(names[1])
            if scene is None or cam is None or bpy.data.objects.get(arm_name) is None:
                raise EngineError("the turntable's scene or the armature was removed while it rendered")
            cam.matrix_world = Matrix(orbit["matrix"][i].tolist())
            scene.render.filepath = str(work / f"{i:05d}.png")
            _render_still(scene, frame)
        yield total - 1, total, "Turntable: encoding the MP4"
        movie = _encode(work, len(frames), fps, size, work / "movie" / "t")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, movie.read_bytes())
    finally:        # everything made here goes, whatever happened (the scenes before their camera)
        for kind in ("scenes", "objects", "cameras"):
            coll = getattr(bpy.data, kind)
            if made.get(kind) is not None and coll.get(made[kind]) is not None:
                coll.remove(coll[made[kind]])
        for image in [im for im in bpy.data.images if im not in images and im.type == 'RENDER_RESULT']:
            bpy.data.images.remove(image)
        shutil.rmtree(work, ignore_errors=True)
    return path
