"""What the operators share: the scene's settings, poll checks, the analysis inputs."""
from __future__ import annotations

from pathlib import Path

import bpy

from . import armature, tracks
from ..engine import EngineError
from ..engine.annotations import SETUP_MARKS


# ----------------------------------------------------------------------------- helpers
def settings_of(context):
    return context.scene.keypose


def _need_clip(cls, context) -> bool:
    s = getattr(context.scene, "keypose", None)
    if s is None or s.clip is None:
        cls.poll_message_set("pick the video clip first (Keypose > Clip)")
        return False
    return True


def _need_setup(cls, context) -> bool:
    if not _need_clip(cls, context):
        return False
    clip = settings_of(context).clip
    names = [tracks.setup_track_name(m) for m in SETUP_MARKS]
    if any(tracks._tracks(clip).get(n) is None for n in names):
        cls.poll_message_set("place the set-up marks first (Set-up > Create set-up tracks)")
        return False
    return True


def _need_keyframes(cls, context) -> bool:
    if not _need_clip(cls, context):
        return False
    if not len(settings_of(context).keyframes):
        cls.poll_message_set("find the keyframes first (Analyse > Find keyframes)")
        return False
    return True


def _need_armature(cls) -> bool:
    if bpy.data.objects.get(armature.ARMATURE_NAME) is None:
        cls.poll_message_set("reconstruct or load a result first")
        return False
    return True


def current_frame(context) -> int:
    """Engine frame shown now (the scene frame mapped through the clip)."""
    s = settings_of(context)
    return tracks.scene_to_engine_frame(s.clip, context.scene.frame_current)


def abspath(path: str) -> Path:
    """A setting's path; ``//`` of an unsaved file goes to a temporary folder (addon/paths.py)."""
    from . import paths
    return paths.resolve(path)


def _setup_or_error(clip, settings) -> dict:
    setup = tracks.read_setup(clip, settings)
    if setup is None:
        raise EngineError(f"the set-up marks (head, l_foot, r_foot) must all be placed on frame {settings.setup_frame}")
    return setup


def analysis_inputs(context) -> dict:
    """Keyword arguments of ``engine.analyse.analyse`` from the settings (main thread only)."""
    s = settings_of(context)
    tracks.clip_size(s.clip)
    return dict(video=str(tracks.video_path(s.clip)), setup=_setup_or_error(s.clip, s),
                cache_dir=str(abspath(s.cache_dir)), alpha=s.alpha, shared=s.shared_keyframes,
                T=None if s.use_auto_T else s.T, beta=None if s.use_auto_beta else s.beta,
                fps=tracks.clip_fps(s.clip, context.scene),
                annotated=annotated_keyframes(s) or None)   # annotated frames stay keyframes


def annotated_keyframes(s) -> list:
    """Frames of the keyframe list with a joint marked (a track's own first marker elsewhere is not one)."""
    marked = set(tracks.annotated_frames(s.clip))
    return sorted(it.frame for it in s.keyframes if it.frame in marked)


def run_analyse(inputs: dict, progress=None):
    from ..runner.phases import analyse_video
    return analyse_video(progress=progress, **inputs)
