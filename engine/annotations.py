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
         "proposed": ["neck-head", ...],      # optional: flags the pose prior proposed and
                                              # the person left; absent = every flag set
         "probability": {"neck-head": 0.97, ...}}  # optional: the prior's probability of
      ]                                       # each proposed flag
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
from . import schema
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
    probability : dict
        ``{frame: {link name: p}}``: the prior's probability of each proposed flag.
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
    probability: dict = field(default_factory=dict)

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


MAX_KEYFRAMES = 1_000_000
"""More keyframes than any video this tool reads has frames: a file claiming more is not one."""
COORD_MARGIN = 1.0
"""Marks may lie outside the picture (a hidden foot is still guessed), by at most this many
image widths/heights; without an image size, |x|, |y| <= :data:`MAX_COORD`."""
MAX_COORD = 1e6
MAX_IMAGE_SIDE = 65536
LIMB_RATIO = 3.0
"""Anatomical check of given limb lengths: each link's length over the table's must be within
this factor of the median of those ratios (a forearm three times the table's proportion to the
rest is no human; units are free, so only ratios are checked)."""
MAX_FRAME = 10 ** 9
"""Frame numbers above this are no video's (about a year at 30 fps)."""
LIMB_RANGE = (1e-6, 1e6)
"""Any unit is accepted, within these bounds (far from float under/overflow)."""


_PLAIN = (int, float)  # exact types: bool is a subclass of int and must not pass


def _point(value, where: str, size=None):
    """A mark ``[x, y]`` (pixels) or None (not marked) -> (x, y), NaN when not marked."""
    if value is None:
        return (np.nan, np.nan)
    if type(value) is list and len(value) == 2:  # the common case, checked inline (40,000 keyframes)
        x, y = value
        if type(x) in _PLAIN and type(y) in _PLAIN and -MAX_COORD <= x <= MAX_COORD and -MAX_COORD <= y <= MAX_COORD:
            x, y = float(x), float(y)
            w, h = size if size is not None else (MAX_COORD / (1 + COORD_MARGIN),) * 2
            if -COORD_MARGIN * w <= x <= (1 + COORD_MARGIN) * w and -COORD_MARGIN * h <= y <= (1 + COORD_MARGIN) * h:
                return (x, y)  # (NaN fails the comparisons and takes the checked path)
    if size is None:
        low, high = (-MAX_COORD,) * 2, (MAX_COORD,) * 2
    else:
        w, h = size
        low, high = (-COORD_MARGIN * w, -COORD_MARGIN * h), ((1 + COORD_MARGIN) * w, (1 + COORD_MARGIN) * h)
    return schema.pair(value, where, low, high)


def _index(value, where: str) -> int:
    """A frame index: a whole number >= 0 (3.7 or "3" are mistakes, not frame 3)."""
    n = schema.whole(value, where, low=-MAX_FRAME, high=MAX_FRAME, what="frame")
    if n < 0:
        raise EngineError(f"{where}: frame index must be >= 0, got {n}")
    return n


def _version(doc, source):
    v = doc.get("version")
    if type(v) is not int or v != VERSION:  # True == 1 and 1.0 == 1: neither is the version
        raise EngineError(f"{source}: version {schema.show(v)} is not supported (expected {VERSION})")


def _joint_names(doc, source):
    names = doc.get("joint_names", list(JOINT_NAMES))
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise EngineError(f"{source}: joint_names must be the list of the {J} canonical joint names")
    unknown = [n for n in names if n not in JOINT_INDEX]
    if unknown:
        raise EngineError(f"{source}: unknown joint name(s) {unknown[:5]}; expected {list(JOINT_NAMES)}")
    if names != list(JOINT_NAMES):
        raise EngineError(f"{source}: joint_names must be the canonical {J} joints in order")


def _image_size(doc, source):
    size = doc.get("image_size")
    if size is None:
        return None
    if not isinstance(size, (list, tuple)) or len(size) != 2:
        raise EngineError(f"{source}: image_size must be [width, height] > 0, got {schema.show(size)}")
    # 320.7 is no size: refused, never truncated to 320.
    w, h = (schema.whole(v, f"{source}: image_size must be [width, height] > 0; {name}", 1, MAX_IMAGE_SIDE,
                         what="it") for v, name in zip(size, ("width", "height")))
    return (w, h)


def _limb_lengths(doc, source):
    lengths = doc.get("limb_lengths")
    if lengths is None:
        return None
    if not isinstance(lengths, dict):
        raise EngineError(f"{source}: limb_lengths must map link names to lengths, got {type(lengths).__name__}")
    bad = [n for n in lengths if n not in LINK_INDEX]
    if bad:
        raise EngineError(f"{source}: limb_lengths names unknown link(s) {bad[:5]}")
    if not lengths:
        return None
    table = default_limb_lengths()
    given = {}
    for name, value in lengths.items():
        if not schema.is_number(value):
            raise EngineError(f"{source}: limb length of {name} must be a positive number, got {schema.show(value)}")
        given[LINK_INDEX[name]] = schema.real(value, f"{source}: limb length of {name} must be a positive number "
                                                     f"in {LIMB_RANGE[0]:g}..{LIMB_RANGE[1]:g}", *LIMB_RANGE)
    ratios = {i: v / table[i] for i, v in given.items()}
    scale = float(np.median(list(ratios.values())))
    for i, r in ratios.items():
        if not 1 / LIMB_RATIO <= r / scale <= LIMB_RATIO:
            raise EngineError(f"{source}: limb length of {LINK_NAMES[i]} ({given[i]:g}) is {r / scale:.3g} times "
                              f"its anatomical proportion to the other given lengths (allowed 1/{LIMB_RATIO:g} to "
                              f"{LIMB_RATIO:g})")
    # Lengths not given keep the table's proportion to the given ones.
    out = table * scale
    for i, v in given.items():
        out[i] = v
    return out


def _setup(doc, source, size):
    setup = doc.get("setup")
    if setup is None:
        return None
    if not isinstance(setup, dict):
        raise EngineError(f"{source}: setup must be an object with frame, head, l_foot, r_foot")
    missing = [m for m in ("frame",) + SETUP_MARKS if m not in setup]
    if missing:
        raise EngineError(f"{source}: setup lacks {missing}")
    out = {"frame": _index(setup["frame"], f"{source}: setup"),
           **{m: _point(setup[m], f"{source}: setup mark {m}", size) for m in SETUP_MARKS}}
    if any(np.isnan(out[m][0]) for m in SETUP_MARKS):
        raise EngineError(f"{source}: every setup mark (head, l_foot, r_foot) must be placed")
    return out


def _parts(value, where):
    parts = ["upper", "lower"] if value is None else [value] if isinstance(value, str) else value
    if (not isinstance(parts, list) or not parts or len(parts) > 2
            or any(not isinstance(p, str) or p not in ("upper", "lower") for p in parts) or len(set(parts)) != len(parts)):
        raise EngineError(f"{where}: parts must be 'upper' and/or 'lower' (not empty), got {schema.show(value)}")
    return list(parts)


def _keyframe(row, source, size):
    """One keyframe entry -> (frame, joints (J, 2), depth (L,), parts). Unknown keys are ignored."""
    if not isinstance(row, dict) or "frame" not in row:
        raise EngineError(f"{source}: a keyframe entry has no 'frame'")
    frame = _index(row["frame"], f"{source}: keyframe {schema.show(row['frame'])}")
    where = f"{source}: keyframe {frame}"
    joints_in, depth_in = row.get("joints"), row.get("depth")
    if not isinstance(joints_in if joints_in is not None else {}, dict) or \
            not isinstance(depth_in if depth_in is not None else {}, dict):
        raise EngineError(f"{where}: 'joints' and 'depth' must map names to values")
    # Plain lists, made arrays once for all keyframes (an item assignment per joint is slow).
    joints = [(np.nan, np.nan)] * J
    for name, value in (joints_in or {}).items():
        if name not in JOINT_INDEX:
            raise EngineError(f"{where}: unknown joint {schema.show(name)}")
        joints[JOINT_INDEX[name]] = _point(value, f"{where}, joint {name}", size)
    depth = [0] * L
    for name, flag in (depth_in or {}).items():
        if name not in LINK_INDEX:
            raise EngineError(f"{where}: depth flag for unknown link {schema.show(name)}; links are {list(LINK_NAMES)}")
        if not isinstance(flag, str) or flag not in _DEPTH_WORDS:
            raise EngineError(f"{where}, link {name}: depth must be 'toward' or 'away', got {schema.show(flag)}")
        depth[LINK_INDEX[name]] = _DEPTH_WORDS[flag]
    return frame, joints, depth, _parts(row.get("parts"), where)


def from_dict(doc: dict, source: str = "annotations") -> Annotations:
    """Validate a parsed annotation document and turn it into :class:`Annotations`.

    Every field is checked for type, range and length before it is used; keys this version
    does not know (at the top or in a keyframe entry) are ignored, so a later writer can add
    optional fields.  Loading is linear in the number of keyframes.

    Raises
    ------
    EngineError
        Naming ``source``, the keyframe and the joint or link at fault.
    """
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise EngineError(f"{source}: not a {FORMAT} file (missing or wrong 'format')")
    _version(doc, source)
    _joint_names(doc, source)
    image_size = _image_size(doc, source)
    video = doc.get("video", "")
    if not isinstance(video, str) and video is not None:
        raise EngineError(f"{source}: video must be a string (a path or name), got {type(video).__name__}")
    rows = doc.get("keyframes")
    rows = [] if rows is None else rows
    if not isinstance(rows, list):
        raise EngineError(f"{source}: keyframes must be a list")
    if len(rows) > MAX_KEYFRAMES:
        raise EngineError(f"{source}: {len(rows)} keyframes, more than the {MAX_KEYFRAMES} accepted")
    ann = Annotations(limb_lengths=_limb_lengths(doc, source), setup=_setup(doc, source, image_size),
                      image_size=image_size, video=video or "")
    parsed, seen = [], set()
    for row in rows:
        entry = _keyframe(row, source, image_size)
        if entry[0] in seen:
            raise EngineError(f"{source}: keyframe {entry[0]} appears twice")
        seen.add(entry[0])
        parsed.append(entry)
        proposed = row.get("proposed")
        if proposed is not None:
            if not isinstance(proposed, list) or len(proposed) > L or \
                    any(not isinstance(n, str) or n not in LINK_INDEX for n in proposed):
                raise EngineError(f"{source}: keyframe {entry[0]}: 'proposed' must list link names; "
                                  f"links are {list(LINK_NAMES)}")
            ann.proposed[entry[0]] = tuple(proposed)
        probability = _probability(row.get("probability"), source, entry[0])
        if probability:
            ann.probability[entry[0]] = probability
    parsed.sort(key=lambda e: e[0])  # one sort, not an insertion per keyframe
    K = len(parsed)
    ann.frames = np.array([e[0] for e in parsed], np.int64).reshape(K)
    ann.joints = np.array([e[1] for e in parsed], float).reshape(K, J, 2)
    ann.depth = np.array([e[2] for e in parsed], np.int8).reshape(K, L)
    ann.parts = [e[3] for e in parsed]
    return ann


def _probability(value, source, frame) -> dict:
    """A keyframe's optional ``probability`` field: link name -> a number in [0, 1]."""
    if value is None:
        return {}
    if not isinstance(value, dict) or len(value) > L:
        raise EngineError(f"{source}: keyframe {frame}: 'probability' must map link names to numbers in [0, 1]")
    out = {}
    for name, p in value.items():
        if name not in LINK_INDEX:
            raise EngineError(f"{source}: keyframe {frame}: 'probability' names an unknown link {name!r}; "
                              f"links are {list(LINK_NAMES)}")
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise EngineError(f"{source}: keyframe {frame}, link {name}: probability must be a number in "
                              f"[0, 1], got {p!r}")
        out[name] = float(p)
    return out


def check_against_video(ann: Annotations, n_frames: int, size, source: str = "annotations") -> None:
    """Check annotations against the video they are for, before any work.

    Parameters
    ----------
    ann : Annotations
        In the video's own numbering.
    n_frames : int
        Frames in the whole video (file or folder), not only the run's range.
    size : (int, int)
        The video's (width, height) in pixels.
    source : str
        The file, for messages.

    Raises
    ------
    EngineError
        Another image size, a keyframe or the set-up frame outside the video, marks far
        outside the picture; naming the file, keyframe and joint.
    """
    size = (int(size[0]), int(size[1]))
    if ann.image_size is not None and tuple(ann.image_size) != size:
        raise EngineError(f"{source}: image_size {list(ann.image_size)} does not match the video's {list(size)}")
    if ann.setup is not None and not 0 <= int(ann.setup["frame"]) < n_frames:
        raise EngineError(f"{source}: set-up frame {int(ann.setup['frame'])} is outside the video (frames "
                          f"0..{n_frames - 1})")
    outside = np.flatnonzero((ann.frames < 0) | (ann.frames >= n_frames))
    if outside.size:
        raise EngineError(f"{source}: keyframe {int(ann.frames[outside[0]])} is outside the video (frames "
                          f"0..{n_frames - 1}; {outside.size} keyframe(s) outside)")
    w, h = size
    low = np.array([-COORD_MARGIN * w, -COORD_MARGIN * h])
    high = np.array([(1 + COORD_MARGIN) * w, (1 + COORD_MARGIN) * h])
    far = np.isfinite(ann.joints).all(axis=2) & ((ann.joints < low) | (ann.joints > high)).any(axis=2)
    if far.any():
        k, j = np.argwhere(far)[0]
        raise EngineError(f"{source}: keyframe {int(ann.frames[k])}, joint {JOINT_NAMES[j]}: "
                          f"{ann.joints[k, j].tolist()} is far outside the {w}x{h} picture")


def subset(ann: Annotations, first: int, stop: int) -> Annotations:
    """A copy with only the keyframes ``first <= frame < stop`` (a run on part of the video)."""
    import copy
    keep = (ann.frames >= first) & (ann.frames < stop)
    out = copy.copy(ann)
    out.frames, out.joints, out.depth = ann.frames[keep].copy(), ann.joints[keep].copy(), ann.depth[keep].copy()
    out.parts = [list(p) for p, k in zip(ann.parts, keep) if k]
    out.proposed = {f: v for f, v in ann.proposed.items() if first <= f < stop}
    out.probability = {f: dict(v) for f, v in ann.probability.items() if first <= f < stop}
    return out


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
        if ann.probability.get(int(frame)):
            keyframes[-1]["probability"] = {n: round(float(p), 4) for n, p in ann.probability[int(frame)].items()}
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
    if not path.exists():
        raise EngineError(f"{path}: annotation file not found")
    return from_dict(schema.read_json_file(path, "annotations"), source=str(path))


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
