"""Key the "Keypose Skeleton" from a result in three parts, so no part blocks the UI.

::

    target = gather(context, mode="DENSE")       # main thread: a few bpy reads (cameras, frames)
    keys = prepare(target, result)               # numpy only, any thread: placement, every F-curve
    steps = key_steps(context, keys)             # main thread, a generator: one step writes about
                                                 # KEYS_PER_STEP keys; StopIteration.value is (armature, info)
    armature = key_now(context, result)          # the three in a row (batch, scripts, tests)

The panel's jobs (Load Result, Reconstruct) run ``prepare`` in their compute part and hand
``key_steps`` to :mod:`.jobs` as their apply generator: one step per timer tick, with
progress, and Esc closes the generator.  The curves are written into new actions under
temporary names and nothing the person had is touched before the last step, which builds
(or rebuilds) the armature and hands it the actions; so a step that is cancelled, or one
that fails, leaves the file as it was (:func:`.safety.undo_on_error` removes what was made).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable, Optional

import bpy
import numpy as np

from ..engine import EngineError
from ..engine.skeleton import LINK_NAMES
from ..runner import keyplan, posemath, worldmath
from . import anim_compat, armature as _armature, safety, tracks, world_scene

KEYS_PER_STEP = 20_000
"""Keys written per step at most (whole curves): ~15 ms here; BENCHMARKS.md has the longest tick."""
SECONDS_PER_STEP = 0.04
"""A step also ends once it has taken this long (a loaded machine writes fewer keys per step)."""
STAGING = " (keying)"
"""Suffix of the actions' names while they are written, before they replace the old ones."""


@dataclass
class Target:
    """Where and how a result is keyed (read from the scene on the main thread).

    ``matrix (4, 4)``: camera frame -> the armature's parent space (world without a
    parent); ``parent``: the name of the object the armature follows (the main camera);
    ``frame_start``: scene frame of row 0; ``height``, ``K (M, 3, 3)``: when placing, the
    subject height (m) and the main camera's intrinsics per frame from ``frame_start``
    (rows past ``M`` hold the last, as an F-curve extrapolates).
    """
    mode: str = "DENSE"
    matrix: Optional[np.ndarray] = None
    parent: Optional[str] = None
    frame_start: int = 1
    height: Optional[float] = None
    K: Optional[np.ndarray] = None
    world: bool = False
    """Key a result that has world arrays in the world, over the ground (issue 13)."""


@dataclass
class Prepared:
    """A plan ready to write: the armature's ``lengths (L,)``, the :class:`runner.keyplan.KeyPlan`, notes."""
    target: Target
    lengths: np.ndarray
    plan: keyplan.KeyPlan
    notes: list
    world: Optional[dict] = None
    """The loaded result, when it is keyed in the world (:mod:`.world_scene` builds the rest)."""


def cv_axes() -> np.ndarray:
    """(4, 4) OpenCV camera axes -> a Blender camera's (the matrix under a main camera)."""
    m = np.eye(4)
    m[:3, :3] = posemath.CV_TO_BLENDER_CAMERA
    return m


def gather(context, *, mode: str = "DENSE", matrix=None, place: bool = True, rows: Optional[int] = None) -> Target:
    """Read what keying needs from the scene (cheap; main thread).

    Parameters
    ----------
    mode : {'DENSE', 'SPARSE'}
    matrix : ndarray of shape (4, 4), optional
        Fixed transform camera frame -> world.  By default, when the scene names a main
        camera, the armature is parented to it with :func:`cv_axes`; otherwise it is
        :data:`runner.posemath.CAM_TO_BLENDER`.
    place : bool
        With a main camera (and a result with ``scale``), stand the motion at the depth
        that camera implies for the subject height (``Scene.keypose.subject_height``).
    rows : int, optional
        The result's length, when known; else the camera is sampled over the clip (or the
        scene's frame range).
    """
    if mode not in keyplan.MODES:
        raise EngineError(f"unknown keying mode {mode!r}; use 'DENSE' or 'SPARSE'")
    s = getattr(context.scene, "keypose", None)
    clip = s.clip if s is not None else None
    start = tracks.engine_to_scene_frame(clip, 0) if clip is not None else context.scene.frame_start
    world = place and matrix is None and world_scene.wants_world(context)
    target = Target(mode=mode, matrix=matrix, frame_start=int(start), world=world)
    camera = s.main_camera if s is not None else None
    if matrix is None and camera is not None:
        target.parent, target.matrix = camera.name, cv_axes()
        if place:
            if rows is None:
                rows = max(clip.frame_duration if clip is not None else 0, context.scene.frame_end - start + 1, 1)
            target.height = float(s.subject_height)
            target.K = camera_intrinsics(context, camera, start, int(rows))
    return target


def camera_intrinsics(context, camera, start: int, rows: int) -> np.ndarray:
    """(rows, 3, 3) intrinsics of ``camera`` from scene frame ``start``, over the clip's pixels.

    The lens is read per frame (a zoom keyed on the camera data); the pixel size is the
    clip's, else the one the camera was built for, never the scene's render size.
    """
    cam = camera.data
    frames = start + np.arange(rows)
    lens = np.full(rows, cam.lens)
    anim = cam.animation_data
    curve = None
    if anim is not None and anim.action is not None:
        curve = anim_compat.fcurves_for(anim.action, cam).find("lens", 0)
    if curve is not None:
        lens = np.array([curve.evaluate(float(f)) for f in frames])
    width, height = _image_size(context, camera)
    return posemath.camera_intrinsics(lens, cam.sensor_width, cam.sensor_height, cam.sensor_fit,
                                      cam.shift_x, cam.shift_y, width, height)


def _image_size(context, camera) -> tuple:
    """Pixel size of the main camera's images: the clip's, else the one the camera was built for."""
    s = getattr(context.scene, "keypose", None)
    if s is not None and s.clip is not None:
        return tracks.clip_size(s.clip)
    if "keypose_width" in camera:
        return int(camera["keypose_width"]), int(camera["keypose_height"])
    raise EngineError(f"camera {camera.name}: unknown image size; pick the clip first (Keypose > Clip)")


def prepare(target: Target, result: dict) -> Prepared:
    """Place the result (when the target says so) and plan every curve; numpy only.

    The result's depth is only relative: at the subject's metric height it is stood where
    the main camera sees the person (:func:`engine.placement.to_subject_height`,
    :func:`engine.placement.place_in_camera`), so a reference camera sees the armature too.
    """
    notes = []
    loaded = None
    if target.world and worldmath.has_world(result):
        # Keyed over the ground in the world, not in the (moving) camera's frame.
        loaded, (result, matrix) = result, world_scene.prepare(result)
        target = replace(target, matrix=matrix, parent=None, K=None)
    if target.K is not None and "scale" in result:
        from ..engine.placement import place_in_camera, to_subject_height
        result = to_subject_height(result, target.height)
        n = len(result["joints_3d"])
        K = np.asarray(target.K)[np.minimum(np.arange(n), len(target.K) - 1)]
        result = dict(result, joints_3d=place_in_camera(result, K))
    lengths, worst = posemath.result_lengths(np.asarray(result["joints_3d"], float))
    if worst > 1e-6:
        notes.append(f"the result's limb lengths vary by up to {100 * worst:.2f}% over the frames; "
                     "bones are stretched per frame to follow them")
    plan = keyplan.plan_keys(result, lengths, target.frame_start, target.mode)
    return Prepared(target, lengths, plan, notes, loaded)


def build_for(prepared: Prepared) -> Callable:
    """``build(context) -> armature``: (re)build "Keypose Skeleton" for a prepared result."""
    def build(context):
        t = prepared.target
        parent = None
        if t.parent is not None:
            parent = bpy.data.objects.get(t.parent)
            if parent is None:
                raise EngineError(f"the main camera {t.parent!r} was removed while keying")
        return _armature.build_armature(context, prepared.lengths, matrix=t.matrix, parent=parent)
    return build


def key_steps(context, prepared: Prepared, build: Optional[Callable] = None, *, report=print,
              keys_per_step: int = KEYS_PER_STEP, seconds_per_step: float = SECONDS_PER_STEP):
    """Write a prepared result in steps; a generator of ``(done, total, label)``.

    Each step writes whole curves until ``keys_per_step`` keys are written or it has taken
    ``seconds_per_step`` (a curve is written at once: ``foreach_set`` takes whole arrays, and
    appending a chunk of frames to every curve would rewrite each one per step).  Where the
    steps end changes no key.  The last step builds the
    armature (``build(context)``, default :func:`build_for`) and gives it the actions;
    ``StopIteration.value`` is ``(armature, info)``, ``info`` as :func:`attach` returns.
    Closed early (Esc) or failing, it removes what it made and changes nothing else.
    """
    plan = prepared.plan
    build = build or build_for(prepared)
    with safety.undo_on_error(context):
        for note in prepared.notes:
            report({'INFO'}, note)
        staged = {name: bpy.data.actions.new(name + STAGING) for name in plan.actions}
        curves = {name: anim_compat.fcurves_for(act, None) for name, act in staged.items()}
        done, total, since, t0 = 0, max(plan.total_keys, 1), 0, time.perf_counter()
        for c in plan.curves:
            anim_compat.key_curve(curves[c.action], c.path, c.index, c.group, c.frames, c.values, c.interpolation)
            done += len(c.frames)
            since += len(c.frames)
            if since >= keys_per_step or time.perf_counter() - t0 >= seconds_per_step:
                yield done, total, f"Keying {len(plan.frames)} frames"
                since, t0 = 0, time.perf_counter()
        if since:       # the armature in a tick of its own
            yield done, total, f"Keying {len(plan.frames)} frames"
        obj = build(context)
        info = attach(context, obj, plan, staged, report=report)
        if prepared.world is not None:
            world_scene.build_world(context, obj, prepared.world, prepared.target.frame_start, report=report)
    return obj, info


def run(steps):
    """Run a generator of steps to its end; its return value."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def key_now(context, result: dict, *, mode: str = "DENSE", matrix=None, place: bool = True, report=print):
    """Build (or rebuild) "Keypose Skeleton" for a result and key it, blocking; the armature."""
    target = gather(context, mode=mode, matrix=matrix, place=place, rows=len(result["joints_3d"]))
    obj, _info = run(key_steps(context, prepare(target, result), report=report))
    return obj


def key_armature(context, armature, result: dict, *, frame_start: int = 1, mode: str = "DENSE",
                 report=print) -> dict:
    """Key ``armature`` so its pose at every frame is the result's (blocking).

    Parameters
    ----------
    context : bpy.types.Context
    armature : bpy.types.Object
        Built by :func:`.armature.build_armature` with the result's lengths.
    result : dict
        Arrays of ``result.npz`` (:mod:`engine.results`).
    frame_start : int
        Scene frame of result row 0.
    mode : {'DENSE', 'SPARSE'}
        ``DENSE``: one action with a key on every frame (the engine's slerped rotations).
        ``SPARSE``: an NLA track of keys on the control points (editable key poses, plus
        the fewest rotation keys between them that make Blender's interpolation slerp
        within 0.1 degrees, :mod:`engine.slerp_keys`) under a ``COMBINE`` track holding the
        per-frame refinement, so the two together give the same pose as the dense keys.
        Confidence curves go in the key-pose action.  The other mode's actions are removed.
        The curves are :func:`runner.keyplan.plan_keys`'s.

    Returns
    -------
    dict
        ``frames`` (first, last), ``keys`` written, ``low_confidence`` joint names.
    """
    rest = np.array([armature.data.bones[name].length for name in LINK_NAMES])
    plan = keyplan.plan_keys(result, rest, frame_start, mode)
    prepared = Prepared(Target(mode=mode, frame_start=frame_start), rest, plan, [])
    _obj, info = run(key_steps(context, prepared, lambda _context: armature, report=report))
    return info


def attach(context, obj, plan: keyplan.KeyPlan, staged: dict, *, report=print) -> dict:
    """Give ``obj`` the written actions: the old Keypose actions and tracks go, the staged
    ones take their names; the bones' confidence; the scene's frame range.

    Returns
    -------
    dict
        ``frames`` (first, last), ``keys`` written, ``low_confidence`` joint names.
    """
    ad = obj.animation_data or obj.animation_data_create()
    for track in list(ad.nla_tracks):
        if track.name.startswith("Keypose"):
            ad.nla_tracks.remove(track)
    anim_compat.assign(obj, None)
    for name in keyplan.ACTIONS:          # both modes' old actions: replaced or left unused
        old = bpy.data.actions.get(name)
        if old is not None:
            bpy.data.actions.remove(old)
    for name, act in staged.items():
        act.name = name
    frames = plan.frames
    if plan.mode == "DENSE":
        anim_compat.assign(obj, staged[keyplan.DENSE_ACTION])
    else:
        for name, blend in ((keyplan.SPARSE_ACTION, 'REPLACE'), (keyplan.REFINE_ACTION, 'COMBINE')):
            act = staged[name]
            track = ad.nla_tracks.new()
            track.name = name
            strip = track.strips.new(name, int(frames[0]), act)
            anim_compat.strip_action(strip, act, obj)
            strip.blend_type = blend
            strip.extrapolation = 'HOLD' if blend == 'REPLACE' else 'NOTHING'
    _show_confidence(obj, plan)
    scene = context.scene
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    report({'INFO'}, f"keyed {obj.name}: {len(frames)} frames, {plan.keys} keys ({plan.mode.lower()})")
    return {"frames": (int(frames[0]), int(frames[-1])), "keys": plan.keys, "low_confidence": plan.low_joints}


def _show_confidence(obj, plan: keyplan.KeyPlan) -> None:
    """Each bone's mean confidence as its ``keypose_confidence`` property (the curve keys it
    per frame), and low bones coloured red (green otherwise)."""
    if plan.confidence is None:
        return
    for k, bone in enumerate(LINK_NAMES):
        pb = obj.pose.bones[bone]
        pb[keyplan.CONFIDENCE_PROP] = float(plan.confidence[k])
        if hasattr(pb, "color"):  # bone colours exist from Blender 4.0 on
            pb.color.palette = 'THEME01' if plan.low[k] else 'THEME03'
