"""The annotation file: what a person (or the simulated annotator) says about keyframes.

Format ``keypose-annotations``, version 1, JSON::

    {
      "format": "keypose-annotations",
      "version": 1,
      "video": "path/or/name",                # informational
      "image_size": [width, height],          # pixels
      "joint_names": ["head", ..., "l_ankle"],  # the 15 canonical names, in order
      "limb_lengths": {"pelvis-neck": 0.488, ...} | null,   # relative, any unit; null = table
      "setup": {"frame": 0, "head": [x, y], "l_foot": [x, y], "r_foot": [x, y]} | null,
      "keyframes": [
        {"frame": 12,                          # 0-based frame index
         "parts": ["upper", "lower"],          # which keyframe sets chose it
         "joints": {"head": [x, y], "neck": [x, y], ...},  # null or absent = not marked
         "depth": {"neck-head": "toward", "r_elbow-r_wrist": "away", ...},
         "proposed": ["neck-head", ...]}      # optional: flags the pose prior proposed and
      ]                                       # the person left; absent = every flag set
    }

Pixels are (x, y) from the top-left.  A link's ``depth`` says where its child end lies
relative to its parent end: ``"toward"`` the camera or ``"away"`` from it; internally
``+1`` = away (child deeper, larger camera z), ``-1`` = toward, ``0`` = not given.
Writes are atomic and an existing file is backed up first (:func:`save`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from . import EngineError
from .fileio import atomic_write_json, backup
from .skeleton import J, JOINT_INDEX, JOINT_NAMES, L, LINK_INDEX, LINK_NAMES, default_limb_lengths

FORMAT = "keypose-annotations"
VERSION = 1
SETUP_MARKS = ("head", "l_foot", "r_foot")
_DEPTH_WORDS = {"away": 1, "toward": -1}
_DEPTH_NAMES = {1: "away", -1: "toward"}


@dataclass
class Annotations:
    """Keyframe annotations as arrays.

    Attributes
    ----------
    frames : ndarray of shape (K,), int
        0-based keyframe indices, sorted, unique.
    joints : ndarray of shape (K, J, 2), float
        Marked joints in pixels; NaN where not marked.
    depth : ndarray of shape (K, L), int8
        +1 child away from the camera, -1 toward it, 0 not given.
    parts : list of K lists of str
        ``"upper"`` and/or ``"lower"``.
    limb_lengths : ndarray of shape (L,) or None
        Relative limb lengths; None means the anthropometric table.
    setup : dict or None
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}``.
    image_size : tuple (width, height) or None
    video : str
    proposed : dict
        ``{frame: tuple of link names}``: flags proposed by the pose prior and left by the
        person (:func:`engine.prior.propose.propose_from_clicks`); other flags were set.
    """
    frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    joints: np.ndarray = field(default_factory=lambda: np.zeros((0, J, 2)))
    depth: np.ndarray = field(default_factory=lambda: np.zeros((0, L), dtype=np.int8))
    parts: list = field(default_factory=list)
    limb_lengths: Optional[np.ndarray] = None
    setup: Optional[dict] = None
    image_size: Optional[tuple] = None
    video: str = ""
    proposed: dict = field(default_factory=dict)

    def lengths(self) -> np.ndarray:
        """(L,) limb lengths to use: the annotated ones or the anthropometric table."""
        return default_limb_lengths() if self.limb_lengths is None else np.asarray(self.limb_lengths, float)

    def index_of(self, frame: int) -> int:
        """Row of ``frame`` in the arrays; raises EngineError if it is not annotated."""
        hit = np.flatnonzero(self.frames == frame)
        if hit.size == 0:
            raise EngineError(f"frame {frame} has no annotation")
        return int(hit[0])

    def set_keyframe(self, frame: int, joints: np.ndarray, depth: np.ndarray, parts=("upper", "lower")) -> None:
        """Add or replace one keyframe's annotation, keeping frames sorted."""
        joints = np.asarray(joints, float).reshape(J, 2)
        depth = np.asarray(depth, np.int8).reshape(L)
        if frame in self.frames:
            k = self.index_of(frame)
            self.joints[k], self.depth[k], self.parts[k] = joints, depth, list(parts)
            return
        k = int(np.searchsorted(self.frames, frame))
        self.frames = np.insert(self.frames, k, frame)
        self.joints = np.insert(self.joints, k, joints, axis=0)
        self.depth = np.insert(self.depth, k, depth, axis=0)
        self.parts.insert(k, list(parts))

    def missing(self, frames) -> list:
        """Frames of ``frames`` that have no annotation, in order."""
        have = set(int(f) for f in self.frames)
        return [int(f) for f in frames if int(f) not in have]


def _point(value, where: str):
    if value is None:
        return (np.nan, np.nan)
    if isinstance(value, (str, bytes, dict)):
        # A string would otherwise unpack character by character: "12" -> (1, 2).
        raise EngineError(f"{where}: expected [x, y], got {value!r}")
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise EngineError(f"{where}: expected [x, y], got {value!r}") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise EngineError(f"{where}: coordinates must be finite, got {value!r}")
    return (x, y)


def _index(value, where: str) -> int:
    """A frame index: a whole number >= 0 (3.7 or "3" are mistakes, not frame 3)."""
    if (isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value) or value != int(value)):
        raise EngineError(f"{where}: frame must be a whole number, got {value!r}")
    if value < 0:
        raise EngineError(f"{where}: frame index must be >= 0, got {value!r}")
    return int(value)


def _positive(value) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
            and bool(np.isfinite(value)) and value > 0)


def from_dict(doc: dict, source: str = "annotations") -> Annotations:
    """Validate a parsed annotation document and turn it into :class:`Annotations`.

    Raises
    ------
    EngineError
        Naming ``source``, the keyframe and the joint or link at fault.
    """
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise EngineError(f"{source}: not a {FORMAT} file (missing or wrong 'format')")
    if doc.get("version") != VERSION:
        raise EngineError(f"{source}: version {doc.get('version')!r} is not supported (expected {VERSION})")
    names = doc.get("joint_names", list(JOINT_NAMES))
    unknown = [n for n in names if n not in JOINT_INDEX]
    if unknown:
        raise EngineError(f"{source}: unknown joint name(s) {unknown}; expected {list(JOINT_NAMES)}")
    if list(names) != list(JOINT_NAMES):
        raise EngineError(f"{source}: joint_names must be the canonical {J} joints in order")
    size = doc.get("image_size")
    image_size = None
    if size is not None:
        if not isinstance(size, (list, tuple)) or len(size) != 2 or not all(_positive(v) for v in size):
            raise EngineError(f"{source}: image_size must be [width, height] > 0, got {size!r}")
        image_size = (int(size[0]), int(size[1]))

    lengths = doc.get("limb_lengths")
    limb_lengths = None
    if lengths is not None:
        if not isinstance(lengths, dict):
            raise EngineError(f"{source}: limb_lengths must map link names to lengths, got {type(lengths).__name__}")
        bad = [n for n in lengths if n not in LINK_INDEX]
        if bad:
            raise EngineError(f"{source}: limb_lengths names unknown link(s) {bad}")
        limb_lengths = default_limb_lengths()
        scale = None
        for name, value in lengths.items():
            if not _positive(value):
                raise EngineError(f"{source}: limb length of {name} must be a positive number, got {value!r}")
        # Lengths not given keep the table's proportion to the given ones.
        given = {LINK_INDEX[n]: float(v) for n, v in lengths.items()}
        scale = np.median([v / limb_lengths[i] for i, v in given.items()])
        limb_lengths = limb_lengths * scale
        for i, v in given.items():
            limb_lengths[i] = v

    setup = doc.get("setup")
    if setup is not None:
        if not isinstance(setup, dict):
            raise EngineError(f"{source}: setup must be an object with frame, head, l_foot, r_foot")
        missing = [m for m in ("frame",) + SETUP_MARKS if m not in setup]
        if missing:
            raise EngineError(f"{source}: setup lacks {missing}")
        setup = {"frame": _index(setup["frame"], f"{source}: setup"),
                 **{m: _point(setup[m], f"{source}: setup mark {m}") for m in SETUP_MARKS}}
        if any(np.isnan(setup[m][0]) for m in SETUP_MARKS):
            raise EngineError(f"{source}: every setup mark (head, l_foot, r_foot) must be placed")

    rows = doc.get("keyframes") or []
    if not isinstance(rows, list):
        raise EngineError(f"{source}: keyframes must be a list")
    ann = Annotations(limb_lengths=limb_lengths, setup=setup, image_size=image_size,
                      video=str(doc.get("video", "")))
    seen = set()
    for row in rows:
        if not isinstance(row, dict) or "frame" not in row:
            raise EngineError(f"{source}: a keyframe entry has no 'frame'")
        frame = _index(row["frame"], f"{source}: keyframe {row['frame']!r}")
        if frame in seen:
            raise EngineError(f"{source}: keyframe {frame} appears twice")
        seen.add(frame)
        where = f"{source}: keyframe {frame}"
        joints = np.full((J, 2), np.nan)
        if not isinstance(row.get("joints") or {}, dict) or not isinstance(row.get("depth") or {}, dict):
            raise EngineError(f"{where}: 'joints' and 'depth' must map names to values")
        for name, value in (row.get("joints") or {}).items():
            if name not in JOINT_INDEX:
                raise EngineError(f"{where}: unknown joint {name!r}")
            joints[JOINT_INDEX[name]] = _point(value, f"{where}, joint {name}")
        depth = np.zeros(L, np.int8)
        for name, word in (row.get("depth") or {}).items():
            if name not in LINK_INDEX:
                raise EngineError(f"{where}: depth flag for unknown link {name!r}; links are {list(LINK_NAMES)}")
            if word not in _DEPTH_WORDS:
                raise EngineError(f"{where}, link {name}: depth must be 'toward' or 'away', got {word!r}")
            depth[LINK_INDEX[name]] = _DEPTH_WORDS[word]
        parts = row.get("parts")
        parts = ["upper", "lower"] if parts is None else [parts] if isinstance(parts, str) else parts
        if not isinstance(parts, (list, tuple)) or any(p not in ("upper", "lower") for p in parts):
            raise EngineError(f"{where}: parts must be 'upper' and/or 'lower', got {parts}")
        ann.set_keyframe(frame, joints, depth, list(parts))
        proposed = row.get("proposed")
        if proposed is not None:
            if not isinstance(proposed, list) or any(n not in LINK_INDEX for n in proposed):
                raise EngineError(f"{where}: 'proposed' must list link names; links are {list(LINK_NAMES)}")
            ann.proposed[frame] = tuple(proposed)
    return ann


def to_dict(ann: Annotations) -> dict:
    """The JSON document of :class:`Annotations` (inverse of :func:`from_dict`)."""
    keyframes = []
    for k, frame in enumerate(ann.frames):
        joints = {name: (None if np.isnan(ann.joints[k, j, 0]) else [round(float(v), 3) for v in ann.joints[k, j]])
                  for j, name in enumerate(JOINT_NAMES)}
        depth = {name: _DEPTH_NAMES[int(ann.depth[k, i])]
                 for i, name in enumerate(LINK_NAMES) if ann.depth[k, i] != 0}
        keyframes.append({"frame": int(frame), "parts": list(ann.parts[k]), "joints": joints, "depth": depth})
        if int(frame) in ann.proposed:
            keyframes[-1]["proposed"] = list(ann.proposed[int(frame)])
    setup = None
    if ann.setup is not None:
        setup = {"frame": int(ann.setup["frame"]),
                 **{m: [float(v) for v in ann.setup[m]] for m in SETUP_MARKS}}
    return {
        "format": FORMAT,
        "version": VERSION,
        "video": ann.video,
        "image_size": None if ann.image_size is None else list(ann.image_size),
        "joint_names": list(JOINT_NAMES),
        "limb_lengths": None if ann.limb_lengths is None else
        {name: float(v) for name, v in zip(LINK_NAMES, ann.limb_lengths)},
        "setup": setup,
        "keyframes": keyframes,
    }


def load(path) -> Annotations:
    """Read and validate an annotation file; errors name the file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise EngineError(f"{path}: annotation file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EngineError(f"{path}: cannot read annotations: {exc}") from None
    return from_dict(doc, source=str(path))


def save(ann: Annotations, path) -> Optional[Path]:
    """Write atomically; an existing file is first copied to a timestamped ``.bak``.

    Returns the backup's path, or None when there was nothing to back up.
    """
    path = Path(path)
    doc = to_dict(ann)
    if path.exists():
        try:
            if json.loads(path.read_text()) == doc:
                return None  # unchanged: no write, no backup clutter
        except (OSError, ValueError):
            pass
    saved = backup(path)
    atomic_write_json(path, doc)
    return saved
