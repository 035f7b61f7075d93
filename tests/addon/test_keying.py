"""The armature reproduces a result: joint positions, unit shortest-path quaternion keys."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

bpy = pytest.importorskip("bpy")

from keypose.addon import anim_compat, armature, operators  # noqa: E402
from keypose.runner import posemath  # noqa: E402
from keypose.engine import skeleton  # noqa: E402
from keypose.engine.results import REST_DIRECTION  # noqa: E402


def constructed_result(n=60, seed=0, with_quats=False):
    """Joints by forward kinematics from smoothly turning link rotations (a known answer)."""
    rng = np.random.default_rng(seed)  # fixed seed: the motion is arbitrary but reproducible
    lengths = skeleton.default_limb_lengths() * rng.uniform(0.9, 1.1)
    rotvec = rng.normal(size=(skeleton.L, 3)) * 1.2
    t = np.linspace(0, 2 * np.pi, n)[:, None, None]
    rot = Rotation.from_rotvec((rotvec[None] * np.sin(t)).reshape(-1, 3))
    # Start from the standing directions so limbs point every way over the clip.
    rest = np.tile(posemath.REST_POSE_DIRECTIONS, (n, 1))
    dirs = rot.apply(rest).reshape(n, skeleton.L, 3)
    x = np.zeros((n, skeleton.J, 3))
    x[:, skeleton.ROOT] = np.column_stack([np.sin(t[:, 0, 0]), 0.1 * t[:, 0, 0], 4.0 + np.cos(t[:, 0, 0])])
    for k, (p, c) in enumerate(skeleton.LINKS):
        x[:, c] = x[:, p] + lengths[k] * dirs[:, k]
    result = {"joints_3d": x, "joints_2d": x[..., :2] * 100, "annotated_frames": np.array(sorted({0, min(17, n - 1), min(35, n - 1), n - 1})),
              "confidence": rng.uniform(0.2, 1.0, size=(n, skeleton.J))}
    if with_quats:
        # Any twist is allowed: the positions must not depend on it.
        from keypose.runner.posemath import _swing
        swing = _swing(np.tile(REST_DIRECTION, (n * skeleton.L, 1)), dirs.reshape(-1, 3), np.array([0, 0, 1.0]))
        twist = Rotation.from_rotvec(REST_DIRECTION[None] * rng.uniform(-3, 3, size=(n * skeleton.L, 1)))
        result["link_quats"] = (swing * twist).as_quat(scalar_first=True).reshape(n, skeleton.L, 4)
    return result


def world_joints(result, frames, M):
    x = result["joints_3d"][np.asarray(frames)]
    return x @ M[:3, :3].T + M[:3, 3]


def check_positions(obj, result, M, frame_start=1, step=7):
    n = len(result["joints_3d"])
    scale = np.abs(result["joints_3d"]).max()
    worst = 0.0
    for row in list(range(0, n, step)) + [n - 1]:
        bpy.context.scene.frame_set(frame_start + row)
        got = armature.joint_world_positions(obj)
        want = world_joints(result, row, M)
        worst = max(worst, np.abs(got - want).max() / scale)
    assert worst < 1e-4, worst
    return worst


def _quat_curves(obj, action):
    curves = anim_compat.fcurves_for(action, obj)
    out = {}
    for bone in skeleton.LINK_NAMES:
        path = f'pose.bones["{bone}"].rotation_quaternion'
        comps = []
        for i in range(4):
            fc = curves.find(path, i)
            assert fc is not None, (bone, i)
            co = np.zeros(2 * len(fc.keyframe_points), np.float32)
            fc.keyframe_points.foreach_get("co", co)
            comps.append(co[1::2])
            frames = co[0::2]
        out[bone] = (frames, np.stack(comps, 1))
    return out


@pytest.mark.parametrize("with_quats", [False, True])
def test_dense_keys_reproduce_the_joints(kp, with_quats):
    result = constructed_result(with_quats=with_quats)
    n = len(result["joints_3d"])
    obj = operators.key_result(bpy.context, result, mode="DENSE")
    assert obj.name == armature.ARMATURE_NAME
    assert all(pb.rotation_mode == 'QUATERNION' for pb in obj.pose.bones)
    body = bpy.data.objects[armature.BODY_NAME]
    assert body.parent == obj and body.modifiers[0].object == obj
    check_positions(obj, result, armature.fixed_transform())
    for bone, (frames, q) in _quat_curves(obj, obj.animation_data.action).items():
        assert len(frames) == n and np.all(np.diff(frames) == 1)
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5), bone
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0), bone   # shortest path between keys


def test_rebuilding_replaces_the_motion(kp):
    first = constructed_result(seed=1)
    second = constructed_result(seed=2, n=40)
    operators.key_result(bpy.context, first)
    obj = operators.key_result(bpy.context, second)
    assert len([o for o in bpy.data.objects if o.type == 'ARMATURE']) == 1
    check_positions(obj, second, armature.fixed_transform())


def test_sparse_keys_on_control_points_plus_refinement_layer(kp):
    result = constructed_result(n=80, seed=3)
    obj = operators.key_result(bpy.context, result, mode="SPARSE")
    tracks = {t.name: t for t in obj.animation_data.nla_tracks}
    assert set(tracks) == {armature.SPARSE_ACTION, armature.REFINE_ACTION}
    base = tracks[armature.SPARSE_ACTION].strips[0].action
    control = np.unique(np.r_[0, result["annotated_frames"], 79])
    curves = _quat_curves(obj, base)
    for bone in skeleton.LINK_NAMES:              # key poses kept, extra keys only between them
        assert set(control + 1) <= set(curves[bone][0])
    assert tracks[armature.REFINE_ACTION].strips[0].blend_type == 'COMBINE'
    check_positions(obj, result, armature.fixed_transform(), step=3)
    # The key-pose track alone is slerp between the key poses (scipy), within 0.1 degrees.
    local_q = posemath.local_bone_quats(armature.result_link_quats(result))
    tracks[armature.REFINE_ACTION].mute = True
    worst = 0.0
    for frame in range(1, 81):
        bpy.context.scene.frame_set(frame)
        for k, bone in enumerate(skeleton.LINK_NAMES):
            slerp = Slerp(control + 1.0, Rotation.from_quat(local_q[control, k], scalar_first=True))
            got = Rotation.from_quat(np.array(obj.pose.bones[bone].rotation_quaternion).reshape(1, 4),
                                     scalar_first=True)
            worst = max(worst, np.degrees((slerp([frame]).inv() * got).magnitude()[0]))
    assert worst < 0.1 + 1e-3, worst      # + float32 keys
    # Confidence curves in this mode too.
    paths = {fc.data_path for fc in anim_compat.fcurves_for(base, obj)}
    assert f'pose.bones["l_elbow-l_wrist"]["{armature.CONFIDENCE_PROP}"]' in paths


def test_other_mode_leaves_no_orphan_actions(kp):
    result = constructed_result(n=30, seed=2)
    for mode in ("SPARSE", "DENSE", "SPARSE", "DENSE"):
        operators.key_result(bpy.context, result, mode=mode)
        assert all(a.users > 0 for a in bpy.data.actions), [(a.name, a.users) for a in bpy.data.actions]
    assert {a.name for a in bpy.data.actions} == {armature.DENSE_ACTION}


def test_low_confidence_is_shown_on_bones(kp):
    result = constructed_result(seed=4)
    result["confidence"][:, skeleton.JOINT_INDEX["l_wrist"]] = 0.1
    result["confidence"][:, skeleton.JOINT_INDEX["r_wrist"]] = 0.95
    obj = operators.key_result(bpy.context, result)
    low = obj.pose.bones["l_elbow-l_wrist"]
    high = obj.pose.bones["r_elbow-r_wrist"]
    assert low.color.palette == 'THEME01' and high.color.palette != 'THEME01'
    bpy.context.scene.frame_set(5)
    assert low[armature.CONFIDENCE_PROP] == pytest.approx(0.1, abs=1e-6)


def test_hemisphere_continuity_flips_signs_only():
    rng = np.random.default_rng(5)
    q = Rotation.random(50, random_state=6).as_quat(scalar_first=True)
    q = q * rng.choice([-1.0, 1.0], size=(50, 1))
    out = posemath.hemisphere_continuous(q)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", out, q)), 1.0)        # same rotations
    assert np.all(np.einsum("ij,ij->i", out[1:], out[:-1]) >= 0)


def test_bad_lengths_are_refused(kp):
    with pytest.raises(Exception, match="positive"):
        armature.build_armature(bpy.context, -np.ones(skeleton.L))
