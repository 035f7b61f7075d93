"""BVH validation and the bone tables that map a BVH skeleton onto the 15 canonical joints.

Plain Python (no bpy), so it is checked before Blender is touched and tested without it.

A table names, for each canonical joint, the bone whose *head* is the joint, except
``pelvis`` (midpoint of the two hip joints: the hip bones are rigid with each other, so
pelvis-hip lengths stay constant) and ``head`` (the centre of the modelled head sphere, a
point fixed in the head bone's frame; see :mod:`scenes.mannequin`).  It also names the
bones the mannequin's body parts ride on and a few extra points (toes, chest) the
mannequin is shaped from.  Left/right are the subject's own.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path


class SceneError(Exception):
    """A scene cannot be built; the message names the file, option or joint."""


def _side(table: dict, left: str, right: str) -> dict:
    """Expand ``{"%s_knee": "CC_Base_%s_Calf"}``-style entries for both sides."""
    out = {}
    for key, bone in table.items():
        out[key % "l"] = bone % left
        out[key % "r"] = bone % right
    return out


# Keys: canonical joints whose position is a bone head, plus "hip_bone" (the bone the
# thighs hang from), "chest", "abdomen", "neck_bone", "head_bone" (bones parts ride on),
# "l_toe"/"r_toe" (toe joint, gives the foot's direction), "l_hand_bone" etc.
_CC_BASE = {
    "neck": "CC_Base_NeckTwist01",
    "head_bone": "CC_Base_Head",
    "neck_bone": "CC_Base_NeckTwist01",
    "chest": "CC_Base_Spine02",
    "abdomen": "CC_Base_Spine01",
    "hip_bone": "CC_Base_Pelvis",
    **_side({
        "%s_shoulder": "CC_Base_%s_Upperarm",
        "%s_elbow": "CC_Base_%s_Forearm",
        "%s_wrist": "CC_Base_%s_Hand",
        "%s_hip": "CC_Base_%s_Thigh",
        "%s_knee": "CC_Base_%s_Calf",
        "%s_ankle": "CC_Base_%s_Foot",
        "%s_toe": "CC_Base_%s_ToeBase",
    }, "L", "R"),
}

# The original CMU skeleton (cgspeed / ASF names).
_CMU = {
    "neck": "Neck",
    "head_bone": "Head",
    "neck_bone": "Neck",
    "chest": "Spine1",
    "abdomen": "Spine",
    "hip_bone": "Hips",
    **_side({
        "%s_shoulder": "%sArm",
        "%s_elbow": "%sForeArm",
        "%s_wrist": "%sHand",
        "%s_hip": "%sUpLeg",
        "%s_knee": "%sLeg",
        "%s_ankle": "%sFoot",
        "%s_toe": "%sToeBase",
    }, "Left", "Right"),
}

TABLES = {"cc_base": _CC_BASE, "cmu": _CMU}
"""Skeleton name -> {key: bone name}."""

# Which table key each canonical joint needs (pelvis from both hips, head from the head
# bone and the neck), so a missing bone is reported by the joint it breaks.
JOINT_KEYS = {
    "head": ("head_bone", "neck"), "neck": ("neck",),
    "pelvis": ("l_hip", "r_hip"),
    **{f"{s}_{j}": (f"{s}_{j}",) for s in "lr"
       for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")},
}


@dataclass(frozen=True)
class BvhInfo:
    """What the header says: bone names, channel count, frame count, frame time (s)."""
    path: Path
    bones: tuple
    channels: int
    frames: int
    frame_time: float

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


def read_bvh_info(path) -> BvhInfo:
    """Check a BVH file well enough that Blender's importer will not choke, and summarise it.

    Raises
    ------
    SceneError
        Missing/unreadable file, no HIERARCHY/MOTION, bad frame count or time, or a motion
        line with the wrong number of values (the message gives the line number).
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"BVH file not found: {path}")
    try:
        lines = path.read_text(errors="strict").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"cannot read BVH file {path}: {exc}") from None
    if not lines or lines[0].strip().upper() != "HIERARCHY":
        raise SceneError(f"malformed BVH {path}: line 1 is not 'HIERARCHY'")
    bones, channels, motion_at = [], 0, None
    for n, line in enumerate(lines, 1):
        words = line.split()
        if not words:
            continue
        key = words[0].upper()
        if key in ("ROOT", "JOINT"):
            if len(words) < 2:
                raise SceneError(f"malformed BVH {path}: line {n}: {key} without a name")
            bones.append(words[1])
        elif key == "CHANNELS":
            try:
                channels += int(words[1])
            except (IndexError, ValueError):
                raise SceneError(f"malformed BVH {path}: line {n}: bad CHANNELS") from None
        elif key == "MOTION":
            motion_at = n
            break
    if not bones or motion_at is None:
        raise SceneError(f"malformed BVH {path}: no ROOT joint or no MOTION section")
    try:
        frames = int(lines[motion_at].split(":")[1])
        frame_time = float(lines[motion_at + 1].split(":")[1])
    except (IndexError, ValueError):
        raise SceneError(f"malformed BVH {path}: line {motion_at + 1}-{motion_at + 2}: "
                         "expected 'Frames: n' and 'Frame Time: t'") from None
    if frames < 2 or not frame_time > 0:
        raise SceneError(f"malformed BVH {path}: needs >= 2 frames (frame 1 is the T-pose) "
                         f"and a positive frame time, got {frames} frames, time {frame_time}")
    body = lines[motion_at + 2:]
    if len(body) < frames:
        raise SceneError(f"malformed BVH {path}: header says {frames} frames, "
                         f"file has {len(body)} motion lines")
    for k, line in enumerate(body[:frames]):
        values = line.split()
        if len(values) != channels:
            raise SceneError(f"malformed BVH {path}: line {motion_at + 3 + k} (frame {k + 1}) "
                             f"has {len(values)} values, the hierarchy has {channels} channels")
    return BvhInfo(path, tuple(bones), channels, frames, frame_time)


def choose_table(bones, source="BVH") -> tuple[str, dict]:
    """Pick the bone table that covers every canonical joint.

    Parameters
    ----------
    bones : iterable of str
        Bone names of the skeleton.
    source : str
        Named in the error message (the BVH path).

    Returns
    -------
    name, table : str, dict

    Raises
    ------
    SceneError
        No table covers all joints; names the missing joints of the closest table.
    """
    bones = set(bones)
    best = None
    for name, table in TABLES.items():
        missing_keys = [k for k, b in table.items() if b not in bones]
        if not missing_keys:
            return name, table
        if best is None or len(missing_keys) < len(best[2]):
            best = (name, table, missing_keys)
    name, table, missing_keys = best
    joints = [j for j, keys in JOINT_KEYS.items() if any(k in missing_keys for k in keys)]
    other = [k for k in missing_keys if not any(k in keys for keys in JOINT_KEYS.values())]
    what = ", ".join(f"{j} ({' + '.join(table[k] for k in JOINT_KEYS[j])})" for j in joints)
    if other:
        what += (", " if what else "") + ", ".join(f"{k} ({table[k]})" for k in other)
    known = " or ".join(TABLES)
    raise SceneError(f"unknown skeleton in {source}: no bone for {what} "
                     f"(closest known skeleton: {name}; known: {known})")


def sha1_of(path) -> str:
    """Hex SHA-1 of a file's bytes (names the exact BVH in scene.json)."""
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
