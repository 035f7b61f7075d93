"""Retargeting a result onto someone else's humanoid armature: the maths, without Blender.

A :class:`BoneMap` says, for each of the 15 canonical joints, where the joint sits on the
target rig (a bone and an *anchor*: its head, tail or middle) and which bone *drives* the
link that ends at the joint (the bone whose rotation points that link; for the pelvis the
root bone, which also carries the location).  Several links may share a driver (a rigid
hips bone carries the spine and both hip links); the anchor bones of leaf joints that drive
nothing (hands, feet, a head bone) *follow* the driver of their incoming link rigidly.

The add-on reads the rig's rest pose (bone rest matrices in armature space), then per frame
poses each driver in turn (:func:`levels`) with rotations from here:

* :func:`placement`: the similarity ``y = s R x + t`` from the result's camera frame into
  the rig's armature space: ``R`` turns the result's up and left onto the rig's (and takes
  out the tilt of the ground the feet walk on), ``s`` is the rig's leg length over the
  result's, ``t`` puts the feet on the rig's floor and the first pelvis over the rig's.
* :func:`rest_offsets` / :func:`link_rotations`: per link the rotation between the target
  bone's rest direction and the source's rest direction, and per frame the rotation
  ``G = R dR R^T O`` (``dR`` the source link's rotation from its own rest) that points the
  target's rest link along the result's link, twist included.
* :func:`aim`: the rotation about a driver's actual pivot that lands its anchors on the
  wanted points (the pivot of a clavicle or a neck bone is not the canonical joint).

Quaternions are (w, x, y, z) at the boundaries.
"""
from __future__ import annotations

import json
import types
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from . import EngineError
from .skeleton import JOINT_INDEX, JOINT_NAMES, LINK_OF_CHILD, LINKS, PARENT, ROOT, J, L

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


def anchor_points(matrices: np.ndarray, lengths: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points on bones: head + fraction * length along the bone's y axis.

    Parameters
    ----------
    matrices : ndarray of shape (..., 4, 4)
        Bone matrices in armature space (rest or pose).
    lengths, fractions : ndarray of shape (...)
    """
    m = np.asarray(matrices, float)
    y = m[..., :3, 1] / np.maximum(np.linalg.norm(m[..., :3, 1], axis=-1, keepdims=True), 1e-12)
    return m[..., :3, 3] + (np.asarray(lengths) * np.asarray(fractions))[..., None] * y


def _unit(v):
    v = np.asarray(v, float)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def rig_frame(joints: np.ndarray) -> tuple:
    """(up, left) unit vectors of a standing skeleton (J, 3): ankles -> neck (the nearest axis
    when within 15 degrees of one), right -> left."""
    ank = joints[[JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]].mean(0)
    up = _unit(joints[JOINT_INDEX["neck"]] - ank)
    axis = np.argmax(np.abs(up))
    if abs(up[axis]) > np.cos(np.radians(15.0)):  # rigs stand along an axis of their own space
        up = np.sign(up[axis]) * np.eye(3)[axis]
    left = (joints[JOINT_INDEX["l_hip"]] - joints[JOINT_INDEX["r_hip"]]
            + joints[JOINT_INDEX["l_shoulder"]] - joints[JOINT_INDEX["r_shoulder"]])
    return up, _unit(left - np.dot(left, up) * up)


def leg_length(joints: np.ndarray) -> float:
    """Mean over sides (and over frames, as a median) of hip-knee plus knee-ankle, (..., J, 3)."""
    x = np.asarray(joints, float)
    legs = []
    for s in ("l_", "r_"):
        h, k, a = (x[..., JOINT_INDEX[s + n], :] for n in ("hip", "knee", "ankle"))
        legs.append(np.linalg.norm(k - h, axis=-1) + np.linalg.norm(a - k, axis=-1))
    return float(np.median(np.mean(legs, axis=0)))


@dataclass(frozen=True)
class Placement:
    """``y = scale * rotation @ x + offset``: result camera frame -> rig armature space."""
    rotation: np.ndarray
    scale: float
    offset: np.ndarray
    ground_tilt_deg: float

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(x, float) @ self.rotation.T + self.offset


TRAVEL_FOR_TILT = 0.25
"""Footprints must spread this share of the height (RMS) before they set the ground's tilt."""
SOURCE_UP = np.array([0.0, -1.0, 0.0])
SOURCE_LEFT = np.array([1.0, 0.0, 0.0])
"""A result's up (image up, y down) and the subject's left when facing the camera."""


def placement(joints_3d: np.ndarray, rest: np.ndarray, floor: float, max_tilt_deg: float = 30.0) -> Placement:
    """Similarity from a result into a rig's space, feet on the rig's floor.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, J, 3)
        The result, camera frame.
    rest : ndarray of shape (J, 3)
        The rig's joints in its rest pose, armature space.
    floor : float
        Height of the rig's floor along its up axis (the lowest point of its rest pose).
    max_tilt_deg : float
        Largest ground tilt to take out (the camera's pitch); more is left as it is.

    Returns
    -------
    Placement
        Scale from the leg lengths; the feet: per frame the lower ankle, a robust plane
        through them over the clip (jumps leave it) turned level and put at the rig's rest
        ankle height; the first frame's pelvis over the rig's rest pelvis.
    """
    x = np.asarray(joints_3d, float)
    rest = np.asarray(rest, float)
    up, left = rig_frame(rest)
    # The result's up: the camera's pitch tilts it off the image's, so take the body's own
    # (ankles -> neck, averaged over the clip; people in sport footage are mostly upright),
    # unless the clip has no frames standing near the image's up at all.
    body = x[:, JOINT_INDEX["neck"]] - x[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]].mean(1)
    body_up = _unit(np.mean(_unit(body), axis=0))
    src_up = body_up if body_up @ SOURCE_UP > np.cos(np.radians(max_tilt_deg)) else SOURCE_UP
    C, _ = Rotation.align_vectors(np.stack([up, left]), np.stack([src_up, SOURCE_LEFT]), weights=[10.0, 1.0])
    scale = leg_length(rest) / max(leg_length(x), 1e-12)
    y = scale * x @ C.as_matrix().T
    ankles = [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]
    e1 = left
    e2 = np.cross(up, left)
    height = float(rest[JOINT_INDEX["head"]] @ up - floor)

    def lower_ankle(y):
        h = y[:, ankles] @ up
        low = y[np.arange(len(y)), np.array(ankles)[np.argmin(h, axis=1)]]
        return low @ up, np.column_stack([low @ e1, low @ e2])
    h, p = lower_ankle(y)
    p = p - p.mean(0)
    # A clip that travels is levelled by its footprints (a plane through the lower ankles,
    # robust to jumps); one that stays near one spot (footprints spread less than a quarter
    # of the height) cannot tell a slope from its steps and keeps the body's mean up.
    if np.sqrt(np.mean(np.sum(p ** 2, axis=1))) < TRAVEL_FOR_TILT * height:
        fit = types.SimpleNamespace(x=np.zeros(3))
    else:
        ridge = np.sqrt(len(h)) * 0.03 * height     # a little damping of the slopes

        def residual(v):
            return np.concatenate([h - v[0] - p @ v[1:], ridge * v[1:]])
        A = np.vstack([np.column_stack([np.ones(len(h)), p]), np.diag([0.0, ridge, ridge])])
        start = np.linalg.lstsq(A, np.concatenate([h, [0.0, 0.0, 0.0]]), rcond=None)[0]
        fit = least_squares(residual, start, loss="soft_l1", f_scale=0.01 * height, x_scale=[height, 1.0, 1.0])
    normal = _unit(up - fit.x[1] * e1 - fit.x[2] * e2)
    tilt = float(np.degrees(np.arccos(np.clip(normal @ up, -1, 1))))
    T = Rotation.identity() if tilt > max_tilt_deg else Rotation.align_vectors(up[None], normal[None])[0]
    R = (T * C).as_matrix()
    y = scale * x @ R.T
    h, _ = lower_ankle(y)
    base = least_squares(lambda v: h - v[0], [np.median(h)], loss="soft_l1", f_scale=0.01 * height).x[0]
    ankle_height = float(np.min(rest[ankles] @ up) - floor)
    offset = (floor + ankle_height - base) * up
    pel = y[0, ROOT] + offset
    offset = offset + (rest[ROOT] - pel) - np.dot(rest[ROOT] - pel, up) * up
    return Placement(R, float(scale), offset, tilt)


def rest_offsets(rest: np.ndarray, source_rest_dirs: np.ndarray, rotation: np.ndarray) -> Rotation:
    """Per link the rotation taking the rig's rest link direction onto the source's.

    Parameters
    ----------
    rest : ndarray of shape (J, 3)
        The rig's rest joints (armature space).
    source_rest_dirs : ndarray of shape (L, 3)
        The source skeleton's rest link directions (camera frame).
    rotation : ndarray of shape (3, 3)
        :attr:`Placement.rotation`.

    Returns
    -------
    Rotation of length L
        Shortest rotations ``O_k`` with ``O_k v_k ∥ R d_k`` (armature space).
    """
    v = _unit(rest[LINKS[:, 1]] - rest[LINKS[:, 0]])
    d = _unit(np.asarray(source_rest_dirs, float) @ np.asarray(rotation).T)
    return shortest_rotation(v, d)


def shortest_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Shortest rotations taking unit vectors a (n, 3) onto b (n, 3); half turns about any normal."""
    a, b = _unit(np.atleast_2d(a)), _unit(np.atleast_2d(b))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    c = np.einsum("ij,ij->i", a, b)
    flip = s < 1e-9
    if flip.any():
        alt = np.cross(a, [1.0, 0.0, 0.0])
        alt = np.where(np.linalg.norm(alt, axis=1, keepdims=True) < 1e-6, np.cross(a, [0.0, 1.0, 0.0]), alt)
        axis = np.where(flip[:, None], _unit(alt), axis / np.maximum(s, 1e-12)[:, None])
    else:
        axis = axis / s[:, None]
    return Rotation.from_rotvec(axis * np.arctan2(s, c)[:, None])


def link_rotations(link_quats: np.ndarray, source_rest_quats: np.ndarray, rotation: np.ndarray,
                   offsets: Rotation) -> np.ndarray:
    """Per frame and link the armature-space rotation of the rig's link from its rest.

    ``G = R dR R^T O``, with ``dR = Q Q_rest^-1`` the source link's rotation from its rest
    pose: the rig's rest link ends along the result's link, twisting as the source does.

    Parameters
    ----------
    link_quats : ndarray of shape (N, L, 4)
        (w, x, y, z) of the result (``results.REST_DIRECTION`` onto each link).
    source_rest_quats : ndarray of shape (L, 4)
        (w, x, y, z) of the source skeleton's rest pose in the same convention.
    rotation : ndarray of shape (3, 3)
    offsets : Rotation of length L
        From :func:`rest_offsets`.

    Returns
    -------
    ndarray of shape (N, L, 3, 3)
    """
    q = np.asarray(link_quats, float)
    n = q.shape[0]
    Q = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    Q0 = Rotation.from_quat(np.tile(np.asarray(source_rest_quats, float), (n, 1)), scalar_first=True)
    R = Rotation.from_matrix(rotation)
    O = Rotation.concatenate([offsets] * n) if n else offsets
    G = R * Q * Q0.inv() * R.inv() * O
    return G.as_matrix().reshape(n, L, 3, 3)


def aim(pivot: np.ndarray, points: np.ndarray, wanted: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
    """Rotation about ``pivot`` taking ``points`` (k, 3) as near ``wanted`` (k, 3) as it can.

    One point: the shortest rotation after ``guess`` (3, 3) (which carries the twist);
    more: the least-squares rotation (Kabsch, weighted by distance from the pivot).

    Returns
    -------
    ndarray of shape (3, 3)
        The rotation to apply after ``guess`` (identity guess when None).
    """
    G = np.eye(3) if guess is None else np.asarray(guess, float)
    a = (np.asarray(points, float) - pivot) @ G.T
    b = np.asarray(wanted, float) - pivot
    if len(a) == 1:
        return shortest_rotation(a, b)[0].as_matrix() @ G
    w = np.linalg.norm(a, axis=1)
    R, _ = Rotation.align_vectors(b, a, weights=w)
    return R.as_matrix() @ G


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
