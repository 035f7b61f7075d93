"""Retargeting onto other people's rigs: Rigify's generated rig and a Mixamo-named A-pose rig.

The truth is the rig's own motion: its driver bones are posed with smooth random rotations
(hands, feet and the head bone rigid with their parents, which 15 joints cannot tell
apart), the mapped joints' world positions recorded, and turned into a result in a tilted
camera's frame at another scale.  After retargeting that result back onto the rig at rest,
every joint must follow the recorded motion within 2% of the rig's height, up to the one
similarity for the whole clip that a monocular result cannot know.
"""
import numpy as np
import pytest
from mathutils import Matrix
from scipy.spatial.transform import Rotation

bpy = pytest.importorskip("bpy")

from keypose.addon import retarget as art  # noqa: E402
from keypose.engine import EngineError  # noqa: E402
from keypose.engine import retarget as rt  # noqa: E402
from keypose.engine.skeleton import JOINT_INDEX, JOINT_NAMES  # noqa: E402

from tests.addon import rigs  # noqa: E402

pytestmark = pytest.mark.bpy
N = 24


def _set_follower(rig, bmap, bone):
    driver = bmap.drivers[bmap.followers[bone]]
    delta = np.array(rig.pose.bones[driver].matrix)[:3, :3] @ np.array(rig.data.bones[driver].matrix_local)[:3, :3].T
    m = np.array(rig.pose.bones[bone].matrix)
    m[:3, :3] = delta @ np.array(rig.data.bones[bone].matrix_local)[:3, :3]
    rig.pose.bones[bone].matrix = Matrix(m.tolist())


def rig_motion(rig, bmap, n=N, seed=0):
    """(n, J, 3) world joints of the rig posed by smooth random rotations of its drivers."""
    rng = np.random.default_rng(seed)     # fixed: an arbitrary but reproducible motion
    drivers = sorted(set(bmap.drivers.values()))
    root = bmap.drivers["pelvis"]
    small = {root} | {bmap.drivers[j] for j in ("r_shoulder", "l_shoulder")}   # clavicles move little
    axes = {b: rng.normal(size=3) * (0.15 if b in small else 0.7) for b in drivers}
    followers = sorted(bmap.followers, key=lambda b: rt.DEPTH[JOINT_INDEX[bmap.followers[b]]])
    for b, prop, v in bmap.settings:
        rig.pose.bones[b][prop] = v
    out = []
    for t in np.linspace(0.0, 2 * np.pi, n):
        for b in drivers:
            pb = rig.pose.bones[b]
            pb.rotation_mode = 'QUATERNION'
            pb.rotation_quaternion = Rotation.from_rotvec(np.sin(t) * axes[b]).as_quat(scalar_first=True)
        rig.pose.bones[root].location = (0.3 * np.sin(t), 0.1 * t, 0.05 * np.cos(t))
        bpy.context.view_layer.update()
        for b in followers:
            _set_follower(rig, bmap, b)
            bpy.context.view_layer.update()
        out.append(art.joint_positions(rig, bmap))
    for pb in rig.pose.bones:
        pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        pb.matrix_basis = Matrix.Identity(4)
    bpy.context.view_layer.update()
    return np.array(out)


def as_result(world, rig):
    """The motion as a result would hold it: camera frame (y down), 10 degrees of pitch, scale 0.6."""
    mw = np.array(rig.matrix_world)
    turn = np.array(rig.matrix_world.to_quaternion().to_matrix())       # without the object's scale
    to_cam = Rotation.from_euler("x", 10, degrees=True).as_matrix() @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    return {"joints_3d": 0.6 * (world - mw[:3, 3]) @ (to_cam @ turn).T}


def similarity_residual(got, want):
    """(n, J) distances after the one best similarity taking got onto want (Umeyama)."""
    from keypose.engine.geometry import umeyama
    a, b = got.reshape(-1, 3), want.reshape(-1, 3)
    scale, r, t = umeyama(a, b)
    return np.linalg.norm(scale * a @ r.T + t - b, axis=1).reshape(got.shape[:2])


def baked_joints(rig, bmap, start, n):
    out = []
    for t in range(n):
        bpy.context.scene.frame_set(start + t)
        out.append(art.joint_positions(rig, bmap))
    return np.array(out)


@pytest.fixture(params=["mixamo", "mixamo_fbx", "rigify"])
def rig(kp, request):
    return rigs.rigify_rig() if request.param == "rigify" else rigs.mixamo_rig(fbx=request.param == "mixamo_fbx")


def test_retarget_follows_the_motion(rig):
    bmap = art.bone_map_for(rig)
    assert bmap.name == ("Mixamo" if "Mixamo" in rig.name else "Rigify")
    truth = rig_motion(rig, bmap)
    rest = art.rest_pose(rig, bmap)
    height = float(np.ptp(rest["joints"] @ rest["up"])) * rig.matrix_world.to_scale()[0]   # world units
    out = art.retarget(bpy.context, rig, as_result(truth, rig), frame_start=5)
    assert out["frames"] == (5, 5 + N - 1)
    got = baked_joints(rig, bmap, 5, N)
    err = similarity_residual(got, truth)
    assert err.max() < 0.02 * height, (err.max(0), height)
    # Baked as unit quaternion keys on the drivers, location only on the root driver.
    action = rig.animation_data.action
    paths = {fc.data_path for fc in art.anim_compat.fcurves_for(action, rig)}
    for bone in out["bones"]:
        assert f'pose.bones["{bone}"].rotation_quaternion' in paths
        assert rig.pose.bones[bone].rotation_mode == 'QUATERNION'
    assert [p for p in paths if p.endswith(".location")] == [f'pose.bones["{bmap.drivers["pelvis"]}"].location']
    # Scale from the legs: the result was 0.6 of the rig (in world units).
    assert out["placement"].scale * rig.matrix_world.to_scale()[0] == pytest.approx(1 / 0.6, rel=0.01)


def test_feet_stay_on_the_floor(kp):
    rig = rigs.mixamo_rig()
    bmap = art.bone_map_for(rig)
    rest = art.rest_pose(rig, bmap)
    # A standing rest pose walking forward on a ground tilted by the camera's pitch.
    world = np.repeat(art.joint_positions(rig, bmap)[None], N, axis=0)
    world += np.linspace(0, 1.5, N)[:, None, None] * np.array(rig.matrix_world.col[1][:3])
    out = art.retarget(bpy.context, rig, as_result(world, rig), frame_start=1)
    got = baked_joints(rig, bmap, 1, N)
    mw = np.array(rig.matrix_world)
    local = (got - mw[:3, 3]) @ mw[:3, :3]          # back to armature space (rotation only)
    ankles = local[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2].min(axis=1)
    rest_ankle = rest["joints"][[JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2].min()
    assert np.abs(ankles - rest_ankle).max() < 0.005, ankles
    # The camera's 10 degrees of pitch are gone: the world's up in the result lands on the rig's up.
    to_cam = Rotation.from_euler("x", 10, degrees=True).as_matrix() @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    up = out["placement"].rotation @ to_cam @ mw[:3, :3] @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(up[2] / np.linalg.norm(up))) < 0.5


def test_unrecognised_rig_leaves_the_scene_alone(kp):
    arm = bpy.data.armatures.new("Tentacle")
    rig = bpy.data.objects.new("Tentacle", arm)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    for i in range(4):
        b = arm.edit_bones.new(f"seg.{i}")
        b.head, b.tail = (0, 0, i), (0, 0, i + 1)
    bpy.ops.object.mode_set(mode='OBJECT')
    actions = len(bpy.data.actions)
    with pytest.raises(EngineError, match="Tentacle.*no humanoid bones recognised"):
        art.retarget(bpy.context, rig, {"joints_3d": np.zeros((3, 15, 3))})
    assert len(bpy.data.actions) == actions and rig.animation_data is None


def test_map_naming_a_missing_bone_leaves_the_rig_alone(kp):
    rig = rigs.mixamo_rig()
    before = [tuple(pb.matrix_basis.col[3]) + tuple(pb.rotation_quaternion) for pb in rig.pose.bones]
    bmap = rt.PRESETS["MIXAMO"]
    joints = dict(bmap.joints, r_elbow=("RightElbow", "HEAD"))
    bad = rt.BoneMap(joints, bmap.drivers, bmap.settings, "edited")
    with pytest.raises(EngineError, match="r_elbow.*'RightElbow'"):
        art.retarget(bpy.context, rig, {"joints_3d": np.zeros((3, 15, 3))}, bad)
    assert rig.animation_data is None
    assert before == [tuple(pb.matrix_basis.col[3]) + tuple(pb.rotation_quaternion) for pb in rig.pose.bones]


def test_operator_bakes_with_the_detected_map_and_saves_it_as_a_preset(kp, tmp_path):
    from keypose.engine import results
    rig = rigs.mixamo_rig()
    bmap = art.bone_map_for(rig)
    truth = rig_motion(rig, bmap, n=8)
    result = as_result(truth, rig)
    n = len(truth)
    result.update(joints_2d=np.zeros((n, 15, 2)), annotated_frames=np.array([0]))
    results.save(tmp_path / "result.npz", **result)
    scene = bpy.context.scene
    scene.keypose.result_path = str(tmp_path / "result.npz")
    state = scene.keypose_retarget
    assert not bpy.ops.keypose.retarget.poll()            # no rig picked yet
    state.rig = rig
    assert bpy.ops.keypose.bone_map_detect() == {'FINISHED'}
    assert [it.joint for it in state.items] == list(JOINT_NAMES) and state.preset_name == "Mixamo"
    assert state.items[JOINT_INDEX["r_elbow"]].bone == "mixamorig:RightForeArm"
    assert bpy.ops.keypose.retarget() == {'FINISHED'}
    assert rig.animation_data.action.name == f"{rig.name} {art.ACTION_SUFFIX}"
    # Edited, saved and reloaded: the same map.
    state.items[JOINT_INDEX["head"]].anchor = 'TAIL'
    assert bpy.ops.keypose.bone_map_save(name="My Mixamo", directory=str(tmp_path)) == {'FINISHED'}
    loaded = rt.load_map(tmp_path / "My Mixamo.json")
    assert loaded.joints["head"] == ("mixamorig:Head", "TAIL") and loaded.drivers["r_elbow"] == "mixamorig:RightArm"
    # A map naming a bone the rig lacks: a clear report, the rig's keys as they were.
    keys = len(list(art.anim_compat.fcurves_for(rig.animation_data.action, rig)))
    state.items[JOINT_INDEX["l_knee"]].bone = "Knee.L"
    with pytest.raises(RuntimeError, match="l_knee.*'Knee.L'"):
        bpy.ops.keypose.retarget()
    assert len(list(art.anim_compat.fcurves_for(rig.animation_data.action, rig))) == keys


def test_escape_during_the_bake_puts_the_rig_back(kp):
    from keypose.addon import jobs
    rig = rigs.mixamo_rig()
    bmap = art.bone_map_for(rig)
    old = bpy.data.actions.new("Walk")
    rig.animation_data_create().action = old
    rig.pose.bones["mixamorig:LeftArm"].rotation_mode = 'XYZ'
    truth = rig_motion(rig, bmap, n=40)
    rig.pose.bones["mixamorig:LeftArm"].rotation_mode = 'XYZ'
    gen = art.bake(bpy.context, rig, as_result(truth, rig), frame_start=1)
    runner = jobs.Runner(jobs.Job("Retarget", None, lambda context, _v: (yield from gen)))
    runner.start()
    while runner.poll(bpy.context) is None and runner.done < 10:
        pass
    runner.cancel_requested = True
    assert runner.poll(bpy.context) == 'CANCELLED'
    assert rig.animation_data.action == old
    assert rig.pose.bones["mixamorig:LeftArm"].rotation_mode == 'XYZ'
    assert all(tuple(pb.rotation_quaternion) == (1.0, 0.0, 0.0, 0.0) for pb in rig.pose.bones)
    assert not any(a.name.endswith(art.ACTION_SUFFIX) for a in bpy.data.actions)


def test_the_keypose_skeleton_preset(kp):
    from keypose.addon import armature
    from keypose.engine.skeleton import default_limb_lengths
    lengths = default_limb_lengths(1.6) * np.linspace(0.9, 1.1, 14)      # not the table's proportions
    rig = armature.build_armature(bpy.context, lengths, body=False)
    bmap = art.bone_map_for(rig)
    assert bmap.name == "Keypose Skeleton" and not bmap.followers
    truth = rig_motion(rig, bmap)
    art.retarget(bpy.context, rig, as_result(truth, rig), frame_start=1)
    err = similarity_residual(baked_joints(rig, bmap, 1, N), truth)
    assert err.max() < 0.02 * 1.6, err.max(0)
