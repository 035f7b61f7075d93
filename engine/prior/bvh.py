"""A small BVH reader (numpy + scipy.spatial.transform, no bpy) and the canonical-joint tables.

Only what the prior's build step needs: the hierarchy, every frame's global joint positions
(the "head" of each bone, as Blender's importer places it), and the mapping of the three
skeletons of ``../shared/data/prior`` (cgspeed 43-joint, CMU ASF names, CC_Base) onto
:data:`engine.skeleton.JOINT_NAMES`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import EngineError
from ..skeleton import JOINT_INDEX, J

# Canonical joint -> bone whose head is the joint; "pelvis" is the mid-point of both hips and
# "head" a point past the head bone's head along the neck (see :func:`canonical_joints`).
_SIDES = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
TABLES = {
    "cgspeed": {"neck": "neck", "head_bone": "head",
                **{f"{s}_{j}": f"{s}{b}" for s in "rl" for j, b in zip(
                    _SIDES, ("Shldr", "ForeArm", "Hand", "Thigh", "Shin", "Foot"))}},
    "cmu_asf": {"neck": "upperneck", "head_bone": "head",
                **{f"{s}_{j}": f"{s}{b}" for s in "rl" for j, b in zip(
                    _SIDES, ("humerus", "radius", "wrist", "femur", "tibia", "foot"))}},
    "cc_base": {"neck": "CC_Base_NeckTwist01", "head_bone": "CC_Base_Head",
                **{f"{s}_{j}": f"CC_Base_{s.upper()}_{b}" for s in "rl" for j, b in zip(
                    _SIDES, ("Upperarm", "Forearm", "Hand", "Thigh", "Calf", "Foot"))}},
}
HEAD_PAST_BONE = 0.045
"""The head centre lies this share of the height beyond the head bone's head, along the neck
(as in :mod:`scenes.mannequin`)."""


def parse_bvh(text: str, source: str = "BVH"):
    """Hierarchy and motion of a BVH file.

    Returns
    -------
    names : list of str
    parents : ndarray of shape (B,), int (-1 for the root)
    offsets : ndarray of shape (B, 3)
    channels : list of B lists of str
    motion : ndarray of shape (F, C)
    frame_time : float

    Raises
    ------
    EngineError
        Malformed text (names the source and line).
    """
    words = text.split()
    names, parents, offsets, channels = [], [], [], []
    stack, i, n = [], 0, len(words)
    pending = None
    try:
        if not words or words[0].upper() != "HIERARCHY":
            raise EngineError(f"{source}: not a BVH file (no HIERARCHY)")
        i = 1
        while i < n:
            w = words[i].upper()
            if w in ("ROOT", "JOINT"):
                pending = words[i + 1]
                i += 2
            elif w == "END":           # End Site: a leaf with an offset and no channels
                pending = None
                depth = 0
                i += 2
                while True:
                    if words[i] == "{":
                        depth += 1
                    elif words[i] == "}":
                        depth -= 1
                        if depth == 0:
                            break
                    i += 1
                i += 1
            elif w == "{":
                if pending is not None:
                    names.append(pending)
                    parents.append(stack[-1] if stack else -1)
                    offsets.append(np.zeros(3))
                    channels.append([])
                    stack.append(len(names) - 1)
                    pending = None
                i += 1
            elif w == "}":
                stack.pop()
                i += 1
            elif w == "OFFSET":
                offsets[stack[-1]] = np.array([float(v) for v in words[i + 1:i + 4]])
                i += 4
            elif w == "CHANNELS":
                c = int(words[i + 1])
                channels[stack[-1]] = words[i + 2:i + 2 + c]
                i += 2 + c
            elif w == "MOTION":
                break
            else:
                raise EngineError(f"{source}: unexpected word {words[i]!r} in the hierarchy")
        if i >= n or not names:
            raise EngineError(f"{source}: no MOTION section or no joint")
        frames = int(words[i + 2])
        frame_time = float(words[i + 5])
        values = np.array(words[i + 6:], dtype=np.float64)
    except (IndexError, ValueError) as exc:
        raise EngineError(f"{source}: malformed BVH ({exc})") from None
    width = sum(len(c) for c in channels)
    if frames < 1 or values.size != frames * width:
        raise EngineError(f"{source}: {values.size} motion values, header says {frames} frames "
                          f"of {width} channels")
    return names, np.array(parents, np.intp), np.array(offsets), channels, \
        values.reshape(frames, width), frame_time


def global_positions(parents, offsets, channels, motion) -> np.ndarray:
    """Every bone head's position on every frame, in the file's units and axes.

    Parameters
    ----------
    parents : ndarray of shape (B,)
        Parents before children (as a BVH lists them).
    offsets : ndarray of shape (B, 3)
    channels : list of B lists of str
    motion : ndarray of shape (F, C)

    Returns
    -------
    ndarray of shape (F, B, 3)
    """
    f, b = motion.shape[0], len(parents)
    pos = np.zeros((f, b, 3))
    rot = [None] * b
    col = 0
    for k in range(b):
        chans = channels[k]
        vals = motion[:, col:col + len(chans)]
        col += len(chans)
        local_t = np.broadcast_to(offsets[k], (f, 3)).copy()
        axes, angles = "", []
        for c, name in enumerate(chans):
            if name.lower().endswith("position"):
                local_t[:, "xyz".index(name[0].lower())] += vals[:, c]
            else:
                axes += name[0].upper()        # intrinsic, in the listed order (BVH)
                angles.append(vals[:, c])
        local_r = (Rotation.from_euler(axes, np.stack(angles, -1), degrees=True) if axes
                   else Rotation.identity(f))
        p = parents[k]
        if p < 0:
            pos[:, k] = local_t
            rot[k] = local_r
        else:
            pos[:, k] = pos[:, p] + rot[p].apply(local_t)
            rot[k] = rot[p] * local_r
    return pos


def choose_table(names, source="BVH") -> dict:
    """The table of :data:`TABLES` whose bones all exist in ``names``."""
    have = set(names)
    for table in TABLES.values():
        if all(b in have for b in table.values()):
            return table
    raise EngineError(f"{source}: unknown skeleton (none of {sorted(TABLES)} fits its bones)")


def canonical_joints(bone_pos: np.ndarray, names, table: dict) -> np.ndarray:
    """The 15 canonical joints from bone heads.

    Parameters
    ----------
    bone_pos : ndarray of shape (F, B, 3)
    names : list of B str
    table : dict
        One of :data:`TABLES`.

    Returns
    -------
    ndarray of shape (F, J, 3)
    """
    idx = {n: k for k, n in enumerate(names)}
    out = np.empty(bone_pos.shape[:1] + (J, 3))
    for joint, bone in table.items():
        if joint in JOINT_INDEX:
            out[:, JOINT_INDEX[joint]] = bone_pos[:, idx[bone]]
    out[:, JOINT_INDEX["pelvis"]] = 0.5 * (out[:, JOINT_INDEX["l_hip"]] + out[:, JOINT_INDEX["r_hip"]])
    head_bone = bone_pos[:, idx[table["head_bone"]]]
    neck = out[:, JOINT_INDEX["neck"]]
    along = head_bone - neck
    along /= np.maximum(np.linalg.norm(along, axis=-1, keepdims=True), 1e-12)
    height = _rough_height(out)
    out[:, JOINT_INDEX["head"]] = head_bone + HEAD_PAST_BONE * height[:, None] * along
    return out


def _rough_height(joints):
    """Sum of the spine, thigh and shank lengths plus the neck (a standing height proxy)."""
    from ..skeleton import LINK_INDEX, bone_lengths
    lens = bone_lengths(joints)
    h = sum(lens[:, LINK_INDEX[n]] for n in ("pelvis-neck", "r_hip-r_knee", "r_knee-r_ankle"))
    return np.median(h) / 0.80 * np.ones(len(joints))


def read_bvh(path) -> np.ndarray:
    """Canonical joints of every frame of a BVH file (its units and axes).

    A CC_Base file's first frame (a T-pose) is dropped.

    Returns
    -------
    ndarray of shape (F, J, 3)

    Raises
    ------
    EngineError
        Unreadable or malformed file, or an unknown skeleton (names the file).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise EngineError(f"cannot read BVH file {path}: {exc}") from None
    names, parents, offsets, channels, motion, _ = parse_bvh(text, str(path))
    table = choose_table(names, str(path))
    if table is TABLES["cc_base"] and len(motion) > 1:
        motion = motion[1:]
    return canonical_joints(global_positions(parents, offsets, channels, motion), names, table)
