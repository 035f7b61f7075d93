"""Every F-curve the "Keypose Skeleton" gets from a result, as arrays (no bpy).

:func:`plan_keys` computes, once and on any thread, the curves of the two keying modes
(``DENSE``: one action with a key on every frame; ``SPARSE``: key poses with the fewest
extra rotation keys that make Blender's channel-wise interpolation slerp, plus a per-frame
``COMBINE`` layer), each as a :class:`Curve` of frames and values.  :mod:`addon.keying`
writes a plan into Blender a few curves per step, so the panel's jobs and the blocking
path (batch, scripts) share every number.

Examples
--------
>>> import numpy as np
>>> from keypose.engine.skeleton import J, L
>>> x = np.zeros((3, J, 3)); x[:, :, 1] = -np.arange(J)           # any joints
>>> plan = plan_keys({"joints_3d": x, "annotated_frames": np.array([0])},
...                  np.linalg.norm(x[0, LINKS[:, 1]] - x[0, LINKS[:, 0]], axis=1), 1, "DENSE")
>>> plan.actions, plan.total_keys == len(plan.curves) * 3
(('Keypose Motion',), True)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..engine import EngineError, slerp_keys
from ..engine.results import STATUS_NAMES
from ..engine.skeleton import JOINT_NAMES, LINK_NAMES, LINKS, ROOT, L
from . import posemath

ROOT_BONE = "pelvis"
DENSE_ACTION = "Keypose Motion"
SPARSE_ACTION = "Keypose Key Poses"
REFINE_ACTION = "Keypose Refinement"
ACTIONS = (DENSE_ACTION, SPARSE_ACTION, REFINE_ACTION)
MODES = ("DENSE", "SPARSE")
CONFIDENCE_PROP = "keypose_confidence"
LOW_CONFIDENCE = 0.5
"""Joints below this transfer confidence count as low (confidence is in [0, 1])."""


@dataclass(frozen=True)
class Curve:
    """One F-curve: ``action`` (its final name), ``path[index]``, ``group``, and its keys.

    ``frames`` and ``values`` are ndarrays of shape (n,), scene frames increasing.
    """
    action: str
    path: str
    index: int
    group: str
    frames: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"


@dataclass
class KeyPlan:
    """What :mod:`addon.keying` writes: curves in creation order and the bones' confidence.

    ``actions`` lists the actions in creation order (``SPARSE``: the key poses, then the
    layer); ``frames (N,)`` are the scene frames of the result's rows; ``keys`` counts the
    motion's keys (the confidence curves not included); ``confidence (L,)`` is each bone's
    mean end-joint confidence (None without one) and ``low (L,)`` the bones shown as low.
    """
    mode: str
    frames: np.ndarray
    actions: tuple
    curves: list = field(default_factory=list)
    keys: int = 0
    confidence: np.ndarray = None
    low: np.ndarray = None

    @property
    def total_keys(self) -> int:
        """Every key of every curve (what the steps count)."""
        return int(sum(len(c.frames) for c in self.curves))

    @property
    def low_joints(self) -> list:
        return [] if self.low is None else [JOINT_NAMES[LINKS[k, 1]] for k in np.flatnonzero(self.low)]


def bone_path(bone: str, prop: str) -> str:
    """``pose.bones["bone"].prop`` (``prop`` may be ``["name"]``), the name escaped as Blender does."""
    name = bone.replace("\\", "\\\\").replace('"', '\\"')
    return f'pose.bones["{name}"]{prop if prop.startswith("[") else "." + prop}'


def result_link_quats(result: dict) -> np.ndarray:
    """(N, L, 4) link rotations of a result: its ``link_quats`` or ones computed from joints."""
    if "link_quats" in result:
        return np.asarray(result["link_quats"], float)
    # Joints fix each link's direction, not its twist; the engine's own choice (twist
    # transported along time, as reconstruct() uses) keeps the keys continuous.
    from ..engine.interpolate import link_quaternions
    return link_quaternions(result["joints_3d"])


def root_locations(joints_3d: np.ndarray) -> np.ndarray:
    """(N, 3) root bone ``location`` putting the pelvis bone's head on the result's pelvis.

    A pose bone's location is in its rest frame; the root rests at the origin along
    ``REST_DIRECTION`` with its z toward the camera (``addon.armature.build_armature``).
    """
    r0 = np.column_stack([np.cross(posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS),
                          posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS])
    return np.asarray(joints_3d, float)[:, ROOT] @ r0     # rows of r0.T @ p


def stretch(joints_3d: np.ndarray, rest_lengths: np.ndarray) -> dict:
    """``{link: (N,) y scale}`` for bones whose length in the result differs from the rest.

    Results of the 3D stage have fixed limb lengths and need none; other sources (e.g. a
    scene's truth mapped from a finer skeleton) are reproduced exactly by stretching.
    """
    d = np.linalg.norm(joints_3d[:, LINKS[:, 1]] - joints_3d[:, LINKS[:, 0]], axis=2)
    ratio = d / np.asarray(rest_lengths, float)
    return {k: ratio[:, k] for k in range(L) if np.max(np.abs(ratio[:, k] - 1.0)) > 1e-6}


def control_rows(result: dict, n: int) -> np.ndarray:
    """Rows keyed in the sparse variant: control points (3D key poses) plus both ends."""
    if "status" in result:
        rows = np.flatnonzero(np.asarray(result["status"]) == STATUS_NAMES.index("control_point"))
    else:
        rows = np.asarray(result["annotated_frames"], dtype=np.intp)
    rows = rows[(rows >= 0) & (rows < n)]
    return np.unique(np.concatenate([[0, n - 1], rows]))


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) wxyz arrays."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _pose_curves(action, frames, local_q, root_loc, stretch_of=None, rotations=None) -> list:
    """Every bone's rotation (and stretch), then the root's location; ``rotations`` (per
    bone ``(frames, (n, 4) quats)``) overrides the shared frames of the rotations."""
    out = []
    for k, bone in enumerate(LINK_NAMES):
        at, q = rotations[k] if rotations is not None else (frames, local_q[:, k])
        path = bone_path(bone, "rotation_quaternion")
        out += [Curve(action, path, i, bone, at, q[:, i]) for i in range(4)]
        if stretch_of is not None and k in stretch_of:
            out.append(Curve(action, bone_path(bone, "scale"), 1, bone, frames, stretch_of[k]))
    path = bone_path(ROOT_BONE, "location")
    out += [Curve(action, path, i, ROOT_BONE, frames, root_loc[:, i]) for i in range(3)]
    return out


def plan_keys(result: dict, rest_lengths: np.ndarray, frame_start: int = 1, mode: str = "DENSE") -> KeyPlan:
    """The curves that make an armature built with ``rest_lengths`` pose as ``result``.

    Parameters
    ----------
    result : dict
        Arrays of ``result.npz`` (:mod:`engine.results`), placed as they are to be keyed.
    rest_lengths : ndarray of shape (L,)
        The armature's bone lengths (bones whose length in a frame differs get a y scale).
    frame_start : int
        Scene frame of result row 0.
    mode : {'DENSE', 'SPARSE'}
        ``DENSE``: one action, every frame.  ``SPARSE``: the key poses (control points and
        both ends) with the extra keys of :mod:`engine.slerp_keys`, and a layer action
        holding, per frame, the rotation, location offset and scale ratio to what Blender
        evaluates from the key poses, so the two blended (``COMBINE``) give the dense pose.
        Confidence curves (``CONSTANT``) go in the first action.

    Returns
    -------
    KeyPlan
    """
    if mode not in MODES:
        raise EngineError(f"unknown keying mode {mode!r}; use 'DENSE' or 'SPARSE'")
    x3 = np.asarray(result["joints_3d"], float)
    n = x3.shape[0]
    if n == 0:
        raise EngineError("result has no frames to key")
    local_q = posemath.local_bone_quats(result_link_quats(result))
    root_loc = root_locations(x3)
    stretch_of = stretch(x3, rest_lengths)
    frames = frame_start + np.arange(n, dtype=np.float64)
    if mode == "DENSE":
        plan = KeyPlan(mode, frames, (DENSE_ACTION,))
        plan.curves = _pose_curves(DENSE_ACTION, frames, local_q, root_loc, stretch_of)
        plan.keys = n * (4 * L + 3 + len(stretch_of))
    else:
        control = control_rows(result, n)
        base_q = posemath.hemisphere_continuous(local_q[control])
        # Extra keys so the key poses alone interpolate as slerp (Blender's channels nlerp).
        rotations = [slerp_keys.slerp_keys(frames[control], base_q[:, k]) for k in range(L)]
        plan = KeyPlan(mode, frames, (SPARSE_ACTION, REFINE_ACTION))
        plan.curves = _pose_curves(SPARSE_ACTION, frames[control], base_q, root_loc[control],
                                   {k: v[control] for k, v in stretch_of.items()}, rotations=rotations)
        # What Blender evaluates from LINEAR per-component keys: lerp, then normalise.
        lerp_q = np.stack([slerp_keys.channel_interp(t, q, frames) for t, q in rotations], axis=1)
        lerp_loc = np.stack([np.interp(frames, frames[control], root_loc[control, i]) for i in range(3)], 1)
        delta = quat_mul(quat_conj(lerp_q), local_q)
        # COMBINE multiplies scales: the layer holds the ratio to the interpolated base.
        lerp_stretch = {k: np.interp(frames, frames[control], v[control]) for k, v in stretch_of.items()}
        plan.curves += _pose_curves(REFINE_ACTION, frames, posemath.hemisphere_continuous(delta),
                                    root_loc - lerp_loc, {k: stretch_of[k] / lerp_stretch[k] for k in stretch_of})
        plan.keys = (sum(4 * len(t) for t, _ in rotations) + (len(control) + n) * (3 + len(stretch_of))
                     + n * 4 * L)
    _confidence(plan, result, frames)
    return plan


def _confidence(plan: KeyPlan, result: dict, frames: np.ndarray) -> None:
    """Each bone's end-joint confidence per frame as a curve, its mean, and whether it is low
    (below :data:`LOW_CONFIDENCE` on more than a tenth of the frames)."""
    if "confidence" not in result:
        return
    conf = np.asarray(result["confidence"], float)
    ends = LINKS[:, 1]
    plan.confidence = np.mean(conf[:, ends], axis=0)
    plan.low = np.mean(conf[:, ends] < LOW_CONFIDENCE, axis=0) > 0.1
    for k, bone in enumerate(LINK_NAMES):
        plan.curves.append(Curve(plan.actions[0], bone_path(bone, f'["{CONFIDENCE_PROP}"]'), 0, bone, frames,
                                 conf[:, ends[k]], "CONSTANT"))
