"""Annotations as Blender tracking data: one track per canonical joint, three set-up tracks.

A person marks joints with ordinary clip editing (select the joint's track, G on the
keyframe).  :func:`read_annotations` turns the tracks, plus the depth flags and limb
lengths kept in the scene settings, into :class:`engine.annotations.Annotations`;
:func:`write_annotations` does the reverse.  Frame and pixel conventions:

* engine frame ``i`` (0-based row of the video) = clip frame ``i + 1 - frame_offset -
  first``, where ``first`` is the number of the clip's first image relative to the folder's
  lowest-numbered image (0 for a movie file); scene frame = clip frame + ``frame_start`` - 1.
* engine pixel ``(x, y)``: pixel centres at integer coordinates, (0, 0) the centre of the
  top-left pixel, as image arrays index them (and the scenes' truth, ``cx = (W - 1) / 2``)
  = ``(co.x * W - 0.5, (1 - co.y) * H - 0.5)`` for a marker's normalised ``co``, whose
  origin is the image's bottom-left corner.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path

import bpy
import numpy as np

from ..engine import EngineError
from ..engine.annotations import SETUP_MARKS, Annotations
from ..engine.skeleton import JOINT_NAMES, J, L, default_limb_lengths

JOINT_PREFIX = "kp."
SETUP_PREFIX = "kp.setup."
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def joint_track_name(joint: str) -> str:
    return JOINT_PREFIX + joint


def setup_track_name(mark: str) -> str:
    return SETUP_PREFIX + mark


def clip_size(clip) -> tuple:
    """(width, height) in pixels; EngineError if the clip's file could not be read."""
    w, h = (int(v) for v in clip.size)
    # A file Blender cannot decode still gives a clip, with no frames and a placeholder size.
    if w <= 0 or h <= 0 or clip.frame_duration <= 0:
        raise EngineError(f"{bpy.path.abspath(clip.filepath)}: the clip does not load (no frames could be read)")
    return w, h


def video_path(clip) -> Path:
    """What the engine opens for this clip: the movie file, or the image sequence's folder."""
    path = Path(bpy.path.abspath(clip.filepath))
    return path.parent if clip.source == 'SEQUENCE' else path


def clip_fps(clip, scene) -> float:
    """Frame rate of the clip: a movie's own, else (an image sequence) the scene's."""
    if clip.fps > 0:
        return float(clip.fps)
    return float(scene.render.fps) / float(scene.render.fps_base or 1.0)


def _sequence_first(clip) -> int:
    """Number of the clip's first image minus the folder's lowest image number (0 for movies)."""
    if clip.source != 'SEQUENCE':
        return 0
    path = Path(bpy.path.abspath(clip.filepath))
    try:
        stamp = path.parent.stat().st_mtime_ns
    except OSError:
        return 0
    return _first_in_folder(str(path), stamp)


@functools.lru_cache(maxsize=16)
def _first_in_folder(path: str, _folder_mtime: int) -> int:
    # Cached per folder state: panels call this on every redraw, a listing is not cheap.
    path = Path(path)
    m = _NUMBER.search(path.stem)
    if m is None:
        return 0
    numbers = [int(n.group(1)) for p in path.parent.iterdir()
               if p.suffix.lower() == path.suffix.lower() and (n := _NUMBER.search(p.stem))]
    return int(m.group(1)) - min(numbers) if numbers else 0


def frame_map(clip) -> int:
    """Offset ``o`` with engine frame = clip frame - 1 + o."""
    return clip.frame_offset + _sequence_first(clip)


def to_clip_frame(clip, frame: int) -> int:
    return int(frame) + 1 - frame_map(clip)


def to_engine_frame(clip, clip_frame: int) -> int:
    return int(clip_frame) - 1 + frame_map(clip)


def scene_to_engine_frame(clip, scene_frame: int) -> int:
    return to_engine_frame(clip, scene_frame - clip.frame_start + 1)


def engine_to_scene_frame(clip, frame: int) -> int:
    return to_clip_frame(clip, frame) + clip.frame_start - 1


def to_pixels(co, size) -> tuple:
    w, h = size
    return (co[0] * w - 0.5, (1.0 - co[1]) * h - 0.5)


def to_co(xy, size) -> tuple:
    w, h = size
    return ((xy[0] + 0.5) / w, 1.0 - (xy[1] + 0.5) / h)


def _tracks(clip):
    return clip.tracking.objects.active.tracks if clip.tracking.objects.active else clip.tracking.tracks


def ensure_track(clip, name: str):
    tracks = _tracks(clip)
    track = tracks.get(name)
    if track is None:
        track = tracks.new(name=name)
        # tracks.new() puts a marker on frame 1; ours carry markers on keyframes only.
        for frame in [m.frame for m in track.markers]:
            track.markers.delete_frame(frame)
    return track


def marker_at(track, clip_frame: int):
    """The track's own (not interpolated, not disabled) marker on ``clip_frame``, or None."""
    if track is None:
        return None
    m = track.markers.find_frame(clip_frame, exact=True)
    return None if m is None or m.mute else m


def set_marker(clip, name: str, frame: int, xy) -> None:
    """Place ``name``'s marker on engine ``frame`` at pixel ``xy`` (replacing one there)."""
    track = ensure_track(clip, name)
    cf = to_clip_frame(clip, frame)
    m = track.markers.find_frame(cf, exact=True)
    co = to_co(xy, clip_size(clip))
    if m is None:
        m = track.markers.insert_frame(cf, co=co)
    m.co = co
    m.mute = False


def joints_at(clip, frame: int) -> np.ndarray:
    """(J, 2) pixels of the joint markers on engine ``frame``; NaN where a joint has none."""
    size = clip_size(clip)
    tracks = _tracks(clip)
    out = np.full((J, 2), np.nan)
    cf = to_clip_frame(clip, frame)
    for j, name in enumerate(JOINT_NAMES):
        m = marker_at(tracks.get(joint_track_name(name)), cf)
        if m is not None:
            out[j] = to_pixels(m.co, size)
    return out


def marked_count(clip, frame: int) -> int:
    """How many of the J joints have a marker on engine ``frame`` (cheap enough for draw())."""
    tracks = _tracks(clip)
    cf = to_clip_frame(clip, frame)
    return sum(marker_at(tracks.get(joint_track_name(n)), cf) is not None for n in JOINT_NAMES)


def annotated_frames(clip) -> list:
    """Engine frames on which any joint track has a marker, sorted."""
    tracks = _tracks(clip)
    frames = set()
    for name in JOINT_NAMES:
        track = tracks.get(joint_track_name(name))
        if track is not None:
            frames.update(to_engine_frame(clip, m.frame) for m in track.markers if not m.mute)
    return sorted(f for f in frames if f >= 0)


def read_setup(clip, settings):
    """The set-up marks ``{"frame", "head", "l_foot", "r_foot"}`` or None if not all placed."""
    size = clip_size(clip)
    tracks = _tracks(clip)
    cf = to_clip_frame(clip, settings.setup_frame)
    setup = {"frame": int(settings.setup_frame)}
    for mark in SETUP_MARKS:
        m = marker_at(tracks.get(setup_track_name(mark)), cf)
        if m is None:
            return None
        setup[mark] = to_pixels(m.co, size)
    return setup


def _depth_of(settings, frame: int) -> np.ndarray:
    for item in settings.keyframes:
        if item.frame == frame:
            return np.array(item.depth, dtype=np.int8)
    return np.zeros(L, np.int8)


def _parts_of(settings, frame: int) -> list:
    for item in settings.keyframes:
        if item.frame == frame:
            parts = [p for p, on in (("upper", item.upper), ("lower", item.lower)) if on]
            return parts or ["upper", "lower"]
    return ["upper", "lower"]


def read_annotations(clip, settings) -> Annotations:
    """Annotations from the joint tracks (every frame with a joint marker) and the settings."""
    size = clip_size(clip)
    ann = Annotations(image_size=size, video=str(video_path(clip)),
                      limb_lengths=np.array(settings.limb_lengths, float) if settings.use_custom_lengths else None,
                      setup=read_setup(clip, settings))
    for frame in annotated_frames(clip):
        ann.set_keyframe(frame, joints_at(clip, frame), _depth_of(settings, frame), _parts_of(settings, frame))
    _read_proposed(settings, ann)
    return ann


def _read_proposed(settings, ann: Annotations) -> None:
    """Which flags are the prior's proposals (and their probabilities), from the keyframe list."""
    from ..engine.skeleton import LINK_NAMES
    have = set(int(f) for f in ann.frames)
    for item in settings.keyframes:
        links = [k for k in range(L) if item.proposed[k] and item.depth[k] != 0]
        if item.frame in have and links:
            ann.proposed[item.frame] = tuple(LINK_NAMES[k] for k in links)
            ann.probability[item.frame] = {LINK_NAMES[k]: float(item.probability[k]) for k in links}


def _write_proposed(item, ann: Annotations, frame: int) -> None:
    from ..engine.skeleton import LINK_NAMES
    names = set(ann.proposed.get(frame, ()))
    prob = ann.probability.get(frame, {})
    item.proposed = [n in names for n in LINK_NAMES]
    item.probability = [float(prob.get(n, 1.0)) for n in LINK_NAMES]


def write_annotations(clip, settings, ann: Annotations) -> None:
    """Put ``ann`` into the clip's tracks and the settings (keyframe list, depth, lengths).

    Existing markers on frames ``ann`` does not mention are left alone; keyframe entries
    are added for annotated frames missing from the list, never removed.
    """
    from ..engine.annotations import check_against_video
    # Image size, keyframes and set-up frame inside the clip (engine frame i = clip frame i + 1).
    check_against_video(ann, int(clip.frame_duration), clip_size(clip), "annotations")
    for k, frame in enumerate(ann.frames):
        for j, name in enumerate(JOINT_NAMES):
            if np.isfinite(ann.joints[k, j]).all():
                set_marker(clip, joint_track_name(name), int(frame), ann.joints[k, j])
        item = ensure_keyframe_item(settings, int(frame))
        item.depth = [int(v) for v in ann.depth[k]]
        _write_proposed(item, ann, int(frame))
        item.upper = "upper" in ann.parts[k]
        item.lower = "lower" in ann.parts[k]
    if ann.setup is not None:
        settings.setup_frame = int(ann.setup["frame"])
        for mark in SETUP_MARKS:
            set_marker(clip, setup_track_name(mark), int(ann.setup["frame"]), ann.setup[mark])
    if ann.limb_lengths is not None:
        settings.use_custom_lengths = True
        settings.limb_lengths = [float(v) for v in ann.limb_lengths]
    else:
        settings.use_custom_lengths = False
        settings.limb_lengths = [float(v) for v in default_limb_lengths()]


def ensure_keyframe_item(settings, frame: int):
    """The keyframe list entry for ``frame``, inserted in frame order if missing."""
    for item in settings.keyframes:
        if item.frame == frame:
            return item
    item = settings.keyframes.add()
    item.frame = frame
    item.name = str(frame)
    # keep the list sorted: move the new entry to its place
    frames = [it.frame for it in settings.keyframes]
    target = int(np.searchsorted(sorted(frames[:-1]), frame))
    settings.keyframes.move(len(frames) - 1, target)
    return settings.keyframes[target]
