"""DeepMimic ``humanoid3d`` motion text (arpspoof/Jump) to the 15 canonical joints.

A motion file is JSON ``{"Frames": [[duration, root xyz, root quat, joint dofs...], ...]}``;
the body is the ``humanoid3d`` character (``data/characters/humanoid3d.txt``): each joint a
parent, an attachment offset in the parent's frame and a type (spherical = a quaternion
w, x, y, z; revolute = one angle about the joint's z; fixed = none).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import EngineError
from ..skeleton import JOINT_INDEX, J

_DOFS = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}
_CANONICAL = {"right_shoulder": "r_shoulder", "right_elbow": "r_elbow", "right_wrist": "r_wrist",
              "left_shoulder": "l_shoulder", "left_elbow": "l_elbow", "left_wrist": "l_wrist",
              "right_hip": "r_hip", "right_knee": "r_knee", "right_ankle": "r_ankle",
              "left_hip": "l_hip", "left_knee": "l_knee", "left_ankle": "l_ankle", "neck": "neck"}


def read_character(path) -> dict:
    """Joints (name, type, parent, offset) and the neck body's centre (the head).

    Raises
    ------
    EngineError
        Unreadable file or missing fields (names the file).
    """
    path = Path(path)
    try:
        doc = json.loads(Path(path).read_text())
        joints = [(j["Name"], j["Type"], int(j["Parent"]),
                   np.array([j["AttachX"], j["AttachY"], j["AttachZ"]], float))
                  for j in doc["Skeleton"]["Joints"]]
        head = next(np.array([b["AttachX"], b["AttachY"], b["AttachZ"]], float)
                    for b in doc["BodyDefs"] if b["Name"] == "neck")
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as exc:
        raise EngineError(f"cannot read DeepMimic character {path}: {exc!r}") from None
    return {"joints": joints, "head": head}


def read_motion(path, character: dict) -> np.ndarray:
    """Canonical joints of every frame (metres, Y up).

    Returns
    -------
    ndarray of shape (F, J, 3)

    Raises
    ------
    EngineError
        Unreadable file or a frame of the wrong width (names the file and frame).
    """
    path = Path(path)
    try:
        frames = np.asarray(json.loads(path.read_text())["Frames"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise EngineError(f"cannot read DeepMimic motion {path}: {exc!r}") from None
    joints = character["joints"]
    width = 1 + sum(_DOFS[t] for _, t, _, _ in joints)
    if frames.ndim != 2 or frames.shape[1] != width:
        raise EngineError(f"{path}: frames have shape {frames.shape}, the character needs {width} values each")
    f = len(frames)
    pos, rot = {}, {}
    col = 1
    for k, (name, kind, parent, offset) in enumerate(joints):
        vals = frames[:, col:col + _DOFS[kind]]
        col += _DOFS[kind]
        if kind == "none":
            pos[k], local = vals[:, :3], Rotation.from_quat(vals[:, [4, 5, 6, 3]])
        else:
            pos[k] = pos[parent] + rot[parent].apply(np.tile(offset, (f, 1)))
            if kind == "spherical":
                local = Rotation.from_quat(vals[:, [1, 2, 3, 0]])    # file order w, x, y, z
            elif kind == "revolute":
                local = Rotation.from_rotvec(vals[:, :1] * np.array([0.0, 0.0, 1.0]))
            else:
                local = Rotation.identity(f)
            local = rot[parent] * local
        rot[k] = local
    names = {name: k for k, (name, _, _, _) in enumerate(joints)}
    out = np.empty((f, J, 3))
    for name, canon in _CANONICAL.items():
        out[:, JOINT_INDEX[canon]] = pos[names[name]]
    out[:, JOINT_INDEX["pelvis"]] = 0.5 * (out[:, JOINT_INDEX["l_hip"]] + out[:, JOINT_INDEX["r_hip"]])
    neck = names["neck"]
    out[:, JOINT_INDEX["head"]] = pos[neck] + rot[neck].apply(np.tile(character["head"], (f, 1)))
    return out
