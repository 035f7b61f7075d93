"""A run's inputs, checked: the video, the scene truth, the annotation file, the reference camera.

Frame numbers in the annotation file are those of the whole video (or image folder); with
``frames=(A, B)`` the run works on rows ``0 .. B-A-1`` (:func:`shift_frames` converts).
Every failure is a :class:`runner.settings.BatchError` with exit code 2.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

from ..engine import EngineError, annotations as annotations_io
from ..engine.fileio import atomic_write_json, backup
from .settings import EXIT_BAD_INPUT, BatchError, Settings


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
    try:  # frame range, image size, marks inside the picture: before any work
        annotations_io.check_against_video(ann, getattr(source, "total", source.start + len(source)),
                                           source.size, str(path))
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, str(exc)) from None
    return ann


def shift_frames(ann: annotations_io.Annotations, offset: int) -> annotations_io.Annotations:
    """A copy with every frame number (keyframes and set-up) moved by ``offset``."""
    out = copy.deepcopy(ann)
    out.frames = np.asarray(ann.frames, np.int64) + offset
    out.proposed = {int(f) + offset: v for f, v in ann.proposed.items()}
    out.probability = {int(f) + offset: v for f, v in ann.probability.items()}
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
    if not path.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--reference-camera {path}: not found")
    if path.suffix == ".blend":
        return {"blend": path}
    from ..engine.camera_file import load_reference_camera as read_camera
    try:  # every value checked there (engine/camera_file.py)
        return read_camera(path, len(source), source.start, tuple(source.size))
    except EngineError as exc:
        raise BatchError(EXIT_BAD_INPUT, str(exc)) from None
