"""Keying in steps (the panel's Load Result and Reconstruct jobs) equals keying at once, and a
cancelled job leaves the file exactly as it was."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

bpy = pytest.importorskip("bpy")

from keypose.addon import armature, jobs, keying, operators  # noqa: E402
from keypose.engine import skeleton  # noqa: E402
from keypose.runner import posemath  # noqa: E402

COLLECTIONS = ("objects", "armatures", "meshes", "actions", "materials", "cameras", "collections", "images")


def moving_result(n, seed, stretch=True):
    """Joints by forward kinematics from turning links; with ``stretch`` the left shin's
    length varies (bones then get scale curves, as a scene's truth does)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 4 * np.pi, n)[:, None, None]
    rot = Rotation.from_rotvec((rng.normal(size=(skeleton.L, 3))[None] * np.sin(t)).reshape(-1, 3))
    dirs = rot.apply(np.tile(posemath.REST_POSE_DIRECTIONS, (n, 1))).reshape(n, skeleton.L, 3)
    lengths = np.tile(skeleton.default_limb_lengths(), (n, 1))
    if stretch:
        lengths[:, skeleton.LINK_NAMES.index("l_knee-l_ankle")] *= 1 + 0.05 * np.sin(t[:, 0, 0])
    x = np.zeros((n, skeleton.J, 3))
    x[:, skeleton.ROOT] = np.column_stack([np.sin(t[:, 0, 0]), 0.1 * t[:, 0, 0], 4.0 + np.cos(t[:, 0, 0])])
    for k, (p, c) in enumerate(skeleton.LINKS):
        x[:, c] = x[:, p] + lengths[:, k, None] * dirs[:, k]
    return {"joints_3d": x, "joints_2d": x[..., :2] * 100, "annotated_frames": np.arange(0, n, 23),
            "confidence": rng.uniform(0.2, 1.0, size=(n, skeleton.J))}


def _fcurves(action):
    """Every F-curve of an action, without creating anything (4.2: ``action.fcurves``)."""
    if hasattr(action, "layers"):
        return [fc for layer in action.layers for strip in layer.strips
                for bag in strip.channelbags for fc in bag.fcurves]
    return list(action.fcurves)


def _points(fc):
    n = len(fc.keyframe_points)
    out = []
    for prop, size, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                              ("handle_right", 2, np.float32), ("interpolation", 1, np.int32),
                              ("handle_left_type", 1, np.int32), ("handle_right_type", 1, np.int32)):
        a = np.zeros(n * size, dtype)
        fc.keyframe_points.foreach_get(prop, a)
        out.append(a.tobytes())
    return (fc.data_path, fc.array_index, fc.group.name if fc.group else "", fc.extrapolation, tuple(out))


def snapshot():
    """Names of every data-block, every action's keys point by point, the armature's set-up."""
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)      # animated properties evaluated
    snap = {name: sorted(b.name for b in getattr(bpy.data, name)) for name in COLLECTIONS}
    snap["users"] = sorted((b.name, b.users) for name in COLLECTIONS for b in getattr(bpy.data, name))
    snap["keys"] = {a.name: sorted(_points(fc) for fc in _fcurves(a)) for a in bpy.data.actions}
    scene = bpy.context.scene
    snap["frames"] = (scene.frame_start, scene.frame_end, scene.frame_current)
    obj = bpy.data.objects.get(armature.ARMATURE_NAME)
    if obj is not None:
        ad = obj.animation_data
        snap["armature"] = (obj.data.name, obj.parent.name if obj.parent else None,
                            tuple(map(tuple, obj.matrix_world)),
                            ad.action.name if ad and ad.action else None,
                            tuple((t.name, tuple((s.action.name, s.blend_type, s.frame_start) for s in t.strips))
                                  for t in ad.nla_tracks) if ad else (),
                            tuple((b.name, tuple(b.head_local), tuple(b.tail_local)) for b in obj.data.bones),
                            tuple((pb.name, pb.get(armature.CONFIDENCE_PROP)) for pb in obj.pose.bones))
    return snap


def _job(result, mode, **kw):
    target = keying.gather(bpy.context, mode=mode)
    return operators.keying_job("Load result", target, lambda progress: result, print, **kw)


def drive(runner, cancel_after=None, timeout=60.0):
    """Poll as the modal operator's timer does; with ``cancel_after``, press Esc after that
    many apply steps.  Returns (state, apply steps run)."""
    import time
    runner.start()
    steps, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cancel_after is not None and steps >= cancel_after:
            runner.cancel_requested = True
        had_steps = runner._apply_iter is not None
        state = runner.poll(bpy.context)
        if runner._apply_iter is not None or had_steps:
            steps += 1
        if state is not None:
            return state, steps
        time.sleep(0.001)
    raise AssertionError("job did not end")


def _fresh(kp):
    kp.unregister()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    kp.register()


@pytest.mark.parametrize("mode", ["DENSE", "SPARSE"])
def test_keying_in_steps_writes_exactly_the_keys_of_keying_at_once(kp, mode):
    first, result = moving_result(90, 1, stretch=False), moving_result(300, 2)
    operators.key_result(bpy.context, first, mode="SPARSE" if mode == "DENSE" else "DENSE")  # a skeleton to replace
    operators.key_result(bpy.context, result, mode=mode)
    at_once = snapshot()

    _fresh(kp)
    operators.key_result(bpy.context, first, mode="SPARSE" if mode == "DENSE" else "DENSE")
    job = _job(result, mode)
    job.apply = lambda context, prepared: keying.key_steps(context, prepared, keys_per_step=700)
    state, steps = drive(jobs.Runner(job))
    assert state == 'FINISHED'
    total = keying.prepare(keying.gather(bpy.context, mode=mode), result).plan.total_keys
    assert steps >= total // (700 + 300) > 10           # many ticks (a step ends past 700 keys)
    stepped = snapshot()
    assert stepped.keys() == at_once.keys()
    for key in at_once:
        assert stepped[key] == at_once[key], key
    n_points = sum(len(p[4][0]) // 8 for curves in stepped["keys"].values() for p in curves)
    assert n_points >= 300 * 4 * skeleton.L                         # every keyframe point compared


@pytest.mark.parametrize("existing", ["none", "DENSE", "SPARSE"])
@pytest.mark.parametrize("cancel_after", [1, 4])
def test_a_cancelled_keying_job_leaves_the_scene_as_before(kp, existing, cancel_after):
    bpy.ops.mesh.primitive_cube_add()                               # the person's own things
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 7, 48
    bpy.context.scene.frame_set(11)
    if existing != "none":
        operators.key_result(bpy.context, moving_result(60, 3), mode=existing)
        bpy.context.scene.frame_start, bpy.context.scene.frame_end = 7, 48
        bpy.context.scene.frame_set(11)
    before = snapshot()
    job = _job(moving_result(400, 4), "SPARSE" if existing == "DENSE" else "DENSE")
    job.apply = lambda context, prepared: keying.key_steps(context, prepared, keys_per_step=1000)
    runner = jobs.Runner(job)
    state, steps = drive(runner, cancel_after=cancel_after)
    assert state == 'CANCELLED' and "cancelled" in runner.message
    assert steps == cancel_after + 1 and 0 < runner.done < runner.total    # stopped part-way
    after = snapshot()
    for key in before:
        assert after[key] == before[key], key
    assert after.keys() == before.keys()


def test_a_failure_in_the_last_step_leaves_the_scene_as_before(kp):
    bpy.ops.mesh.primitive_cube_add()
    before = snapshot()

    def broken(context):
        raise RuntimeError("no armature today")
    job = _job(moving_result(50, 5), "DENSE")
    job.apply = lambda context, prepared: keying.key_steps(context, prepared, broken)
    runner = jobs.Runner(job)
    state, _ = drive(runner)
    assert state == 'FAILED' and "no armature today" in runner.message
    assert snapshot() == before


def test_blocking_load_result_in_background_matches_the_job(kp, tmp_path):
    """``bpy.ops.keypose.load_result`` from Python (``-b``) runs the job's parts blocking."""
    from keypose.engine import results
    result = moving_result(120, 6)
    path = results.save(tmp_path / "result.npz", **result)
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    assert bpy.context.scene.keypose.result_path == str(path)
    blocking = snapshot()
    _fresh(kp)
    job = _job(results.load(path), "DENSE")
    job.apply = lambda context, prepared: keying.key_steps(context, prepared, keys_per_step=500)
    assert drive(jobs.Runner(job))[0] == 'FINISHED'
    stepped = snapshot()
    for key in blocking:
        assert stepped[key] == blocking[key], key
