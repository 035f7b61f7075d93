"""Bone maps: where the 15 canonical joints sit on someone else's rig, and which bones move them.

A :class:`BoneMap` says, for each joint, the bone it sits on and where (its head, tail or
middle: the *anchor*), and which bone *drives* the link that ends at the joint (the bone
whose rotation points that link; for the pelvis the root bone, which also carries the
location).  Several links may share a driver (a rigid hips bone carries the spine and both
hip links); the anchor bones of leaf joints that drive nothing (hands, feet, a head bone)
*follow* the driver of their incoming link rigidly.  Built-in maps (:data:`PRESETS`) cover
Rigify's generated rig, Mixamo's names and the extension's own skeleton; :func:`detect`
picks one from a rig's bone names, :func:`complete` checks a map against a rig and infers
what it leaves out.  No bpy here.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import EngineError
from .skeleton import JOINT_INDEX, JOINT_NAMES, LINKS, PARENT, ROOT, J

ANCHORS = ("HEAD", "TAIL", "MIDDLE")
ANCHOR_FRACTION = {"HEAD": 0.0, "MIDDLE": 0.5, "TAIL": 1.0}
LEAVES = tuple(j for j in range(J) if j not in set(PARENT.tolist()))
"""Joints with no child link (head, wrists, ankles)."""
DEPTH = np.zeros(J, dtype=np.intp)
for _p, _c in LINKS:                      # parents first
    DEPTH[_c] = DEPTH[_p] + 1


@dataclass(frozen=True)
class BoneMap:
    """Where the 15 joints sit on a rig and which bones drive them.

    Attributes
    ----------
    joints : dict
        ``{joint name: (bone, anchor)}``, anchor one of :data:`ANCHORS`.
    drivers : dict
        ``{joint name: bone}``: the bone rotating the link that ends at the joint; for the
        pelvis the root bone (rotation and location).
    settings : tuple
        ``((bone, custom property, value), ...)`` to set on the rig before keying (Rigify's
        FK switches).
    name : str
    """
    joints: dict
    drivers: dict
    settings: tuple = ()
    name: str = ""
    followers: dict = field(default_factory=dict, compare=False)

    def bones(self) -> set:
        return {b for b, _ in self.joints.values()} | set(self.drivers.values()) | {s[0] for s in self.settings}

    def to_json(self) -> dict:
        return {"format": "keypose-bone-map", "version": 1, "name": self.name,
                "joints": {j: {"bone": b, "anchor": a, "driver": self.drivers.get(j, "")}
                           for j, (b, a) in self.joints.items()},
                "settings": [list(s) for s in self.settings]}


def _side(table: dict, right: str, left: str) -> dict:
    """Expand ``{joint stem: name with {S}}`` to r_/l_ joints with the rig's side names."""
    out = {}
    for stem, value in table.items():
        if stem in JOINT_INDEX:                  # pelvis, neck, head: one of each
            out[stem] = value
            continue
        for prefix, s in (("r_", right), ("l_", left)):
            out[prefix + stem] = tuple(v.replace("{S}", s) if isinstance(v, str) else v for v in value) \
                if isinstance(value, tuple) else value.replace("{S}", s)
    return out


def _preset(name, joints, drivers, right, left, settings=()) -> BoneMap:
    return BoneMap(joints=_side(joints, right, left), drivers=_side(drivers, right, left),
                   settings=tuple(s for side in (right, left) for s in
                                  ((b.replace("{S}", side), p, v) for b, p, v in settings)) if settings else (),
                   name=name)


PRESETS = {
    # Rigify's generated rig, driven through its FK controls (arms and legs switched to FK).
    "RIGIFY": _preset("Rigify", {
        "pelvis": ("DEF-spine", "HEAD"), "neck": ("neck", "HEAD"), "head": ("head", "MIDDLE"),
        "shoulder": ("upper_arm_fk{S}", "HEAD"), "elbow": ("forearm_fk{S}", "HEAD"),
        "wrist": ("hand_fk{S}", "HEAD"), "hip": ("thigh_fk{S}", "HEAD"),
        "knee": ("shin_fk{S}", "HEAD"), "ankle": ("foot_fk{S}", "HEAD")},
        {"pelvis": "torso", "neck": "torso", "head": "neck", "shoulder": "shoulder{S}",
         "elbow": "upper_arm_fk{S}", "wrist": "forearm_fk{S}", "hip": "torso",
         "knee": "thigh_fk{S}", "ankle": "shin_fk{S}"},
        ".R", ".L", settings=(("upper_arm_parent{S}", "IK_FK", 1.0), ("thigh_parent{S}", "IK_FK", 1.0))),
    # Mixamo's names (the "mixamorig:" prefix of its FBX files is matched loosely).
    "MIXAMO": _preset("Mixamo", {
        "pelvis": ("Hips", "HEAD"), "neck": ("Neck", "HEAD"), "head": ("Head", "MIDDLE"),
        "shoulder": ("{S}Arm", "HEAD"), "elbow": ("{S}ForeArm", "HEAD"), "wrist": ("{S}Hand", "HEAD"),
        "hip": ("{S}UpLeg", "HEAD"), "knee": ("{S}Leg", "HEAD"), "ankle": ("{S}Foot", "HEAD")},
        {"pelvis": "Hips", "neck": "Hips", "head": "Neck", "shoulder": "{S}Shoulder",
         "elbow": "{S}Arm", "wrist": "{S}ForeArm", "hip": "Hips", "knee": "{S}UpLeg", "ankle": "{S}Leg"},
        "Right", "Left"),
    # The extension's own "Keypose Skeleton": one bone per link, the root bone at the pelvis.
    "KEYPOSE": BoneMap(
        joints={"pelvis": ("pelvis", "HEAD"),
                **{JOINT_NAMES[c]: (f"{JOINT_NAMES[p]}-{JOINT_NAMES[c]}", "TAIL") for p, c in LINKS}},
        drivers={"pelvis": "pelvis", **{JOINT_NAMES[c]: f"{JOINT_NAMES[p]}-{JOINT_NAMES[c]}" for p, c in LINKS}},
        name="Keypose Skeleton"),
}


def _loose(name: str) -> str:
    """A bone name without its namespace prefix ("mixamorig:Hips" -> "Hips"); case is kept
    (Rigify's "head" is not Mixamo's "Head")."""
    return name.rsplit(":", 1)[-1]


def resolve(bmap: BoneMap, bone_names) -> tuple:
    """Rename a map's bones to the rig's own spelling.

    Returns
    -------
    resolved : BoneMap
    missing : list of str
        Map bones the rig does not have (even loosely).
    """
    names = list(bone_names)
    exact = set(names)
    loose = {}
    for n in names:
        loose.setdefault(_loose(n), n)

    def find(b):
        return b if b in exact else loose.get(_loose(b))
    missing = sorted(b for b in bmap.bones() if b and find(b) is None)
    joints = {j: (find(b) or b, a) for j, (b, a) in bmap.joints.items()}
    drivers = {j: (find(b) or b) for j, b in bmap.drivers.items()}
    settings = tuple((find(b) or b, p, v) for b, p, v in bmap.settings)
    return BoneMap(joints, drivers, settings, bmap.name), missing


def detect(bone_names) -> tuple:
    """Which preset fits a rig best.

    Parameters
    ----------
    bone_names : iterable of str

    Returns
    -------
    key : str
        Key of :data:`PRESETS`.
    bmap : BoneMap
        The preset with the rig's own bone names.

    Raises
    ------
    EngineError
        No preset has all its bones in the rig; the message names the closest and what it lacks.

    Examples
    --------
    >>> detect(["mixamorig:" + n for n in PRESETS["MIXAMO"].bones()])[0]
    'MIXAMO'
    """
    names = list(bone_names)
    scored = []
    for key, preset in PRESETS.items():
        bmap, missing = resolve(preset, names)
        scored.append((len(missing) / max(len(preset.bones()), 1), key, bmap, missing))
    scored.sort(key=lambda s: s[0])
    share, key, bmap, missing = scored[0]
    if missing:
        total = len(PRESETS[key].bones())
        raise EngineError(f"no humanoid bones recognised: the closest preset, {PRESETS[key].name}, finds "
                          f"{total - len(missing)} of its {total} bones (missing {', '.join(missing[:6])}"
                          f"{' ...' if len(missing) > 6 else ''}); map the joints by hand")
    return key, bmap


def infer_driver(joint: str, bmap: BoneMap, parents: dict) -> str:
    """The bone that should rotate the link into ``joint``, from the rig's hierarchy.

    The shallowest ancestor (or self) of the bone that moves the joint's anchor whose
    rotation leaves the parent joint's anchor where it is: a clavicle for a shoulder, the
    hips bone for the spine and hip links.

    Parameters
    ----------
    joint : str
    bmap : BoneMap
    parents : dict
        ``{bone: parent bone or None}`` of the rig.
    """
    def chain(bone):
        out = []
        while bone is not None:
            out.append(bone)
            bone = parents.get(bone)
        return out
    j = JOINT_INDEX[joint]
    bone, anchor = bmap.joints[joint]
    if j == ROOT:
        return bone
    pbone, panchor = bmap.joints[JOINT_NAMES[PARENT[j]]]
    movers = set(chain(bone) if anchor != "HEAD" else chain(bone)[1:])
    moves_parent = set(chain(pbone) if panchor != "HEAD" else chain(pbone)[1:])
    candidates = [b for b in chain(bone) if b in movers and b not in moves_parent]
    if not candidates:
        raise EngineError(f"bone map: no bone of the rig rotates the link into {joint} "
                          f"({pbone} -> {bone}) without moving {JOINT_NAMES[PARENT[j]]}")
    return candidates[-1]


def complete(bmap: BoneMap, bone_names, parents: dict) -> BoneMap:
    """Check a map against a rig and fill its missing drivers and followers.

    Raises
    ------
    EngineError
        A joint not mapped, a bone or anchor the rig does not have (named).
    """
    names = set(bone_names)
    unmapped = [j for j in JOINT_NAMES if not bmap.joints.get(j, ("", ""))[0]]
    if unmapped:
        raise EngineError(f"bone map: joints not mapped to a bone: {', '.join(unmapped)}")
    for j in JOINT_NAMES:
        bone, anchor = bmap.joints[j]
        if bone not in names:
            raise EngineError(f"bone map: joint {j} names bone {bone!r}, which the armature does not have")
        if anchor not in ANCHORS:
            raise EngineError(f"bone map: joint {j} has anchor {anchor!r}; use one of {', '.join(ANCHORS)}")
        driver = bmap.drivers.get(j, "")
        if driver and driver not in names:
            raise EngineError(f"bone map: the driver of joint {j} is bone {driver!r}, which the armature does not have")
    for b, prop, _ in bmap.settings:
        if b not in names:
            raise EngineError(f"bone map: setting {prop!r} is on bone {b!r}, which the armature does not have")
    drivers = {j: bmap.drivers.get(j) or infer_driver(j, bmap, parents) for j in JOINT_NAMES}
    used = set(drivers.values())
    followers = {}
    for c in LEAVES:
        bone = bmap.joints[JOINT_NAMES[c]][0]
        if bone not in used:
            followers[bone] = JOINT_NAMES[c]
    return BoneMap(dict(bmap.joints), drivers, tuple(bmap.settings), bmap.name, followers)


def levels(bmap: BoneMap) -> list:
    """Order of posing: a list of levels, each ``[(bone, kind, [joint indices]), ...]``.

    ``kind`` is ``"root"``, ``"driver"`` (the joints are the child ends of its links) or
    ``"follower"`` (the joint whose incoming link it follows; listed after its driver, in
    the same level).  A level needs only bones of earlier levels posed, so the rig is
    evaluated once between levels.
    """
    groups = {}
    for j in range(J):
        if j != ROOT:
            groups.setdefault(bmap.drivers[JOINT_NAMES[j]], []).append(j)
    root = bmap.drivers["pelvis"]
    out = {0: [(root, "root", groups.get(root, []))]}
    depth_of = {root: 0}
    for bone, joints in groups.items():
        if bone == root:
            continue
        depth = 1 + max(int(DEPTH[PARENT[j]]) for j in joints)
        depth_of[bone] = depth
        out.setdefault(depth, []).append((bone, "driver", joints))
    for bone, joint in bmap.followers.items():
        depth = depth_of[bmap.drivers[joint]]
        out[depth].append((bone, "follower", [JOINT_INDEX[joint]]))
    return [out[d] for d in sorted(out)]


# ------------------------------------------------------------------- user presets (JSON)
def load_map(path) -> BoneMap:
    """Read a bone map saved by :func:`save_map`; EngineError naming the file and field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EngineError(f"{path}: cannot read the bone map ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != "keypose-bone-map":
        raise EngineError(f"{path}: not a keypose-bone-map file")
    joints, drivers = {}, {}
    for j, entry in (data.get("joints") or {}).items():
        if j not in JOINT_INDEX:
            raise EngineError(f"{path}: unknown joint {j!r}")
        if not isinstance(entry, dict) or not isinstance(entry.get("bone", ""), str):
            raise EngineError(f"{path}: joint {j}: expected {{'bone': name, 'anchor': ..., 'driver': name}}")
        joints[j] = (entry.get("bone", ""), entry.get("anchor", "HEAD"))
        if entry.get("driver"):
            drivers[j] = str(entry["driver"])
    settings = tuple((str(b), str(p), float(v)) for b, p, v in data.get("settings", []))
    return BoneMap(joints, drivers, settings, str(data.get("name", path.stem)))


def save_map(bmap: BoneMap, path) -> Path:
    """Write a bone map as JSON (atomically)."""
    from .fileio import atomic_write_json
    return atomic_write_json(path, bmap.to_json())
