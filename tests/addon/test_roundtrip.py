"""Exports re-imported with Blender's own importers land every joint where result.npz says.

The truth is the result itself: joints_3d through the stated fixed transform (camera frame ->
world), compared per frame and joint with the joints read back off the re-imported armature
(io_anim_bvh, io_scene_fbx), after the axis change the file was written with.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import armature, exportmath, operators  # noqa: E402
from keypose.engine import results, skeleton  # noqa: E402
from tests.addon.test_keying import constructed_result  # noqa: E402

pytestmark = pytest.mark.bpy
MM = 1e-3


def imported_joints(obj, frames):
    """(N, J, 3) world joints of a re-imported armature (bone heads, BVH End Site tails)."""
    heads = {b.name: np.empty((len(frames), 3)) for b in obj.pose.bones}
    tails = {b.name: np.empty((len(frames), 3)) for b in obj.pose.bones}
    mw_of = lambda: np.array(obj.matrix_world)  # noqa: E731
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        mw = mw_of()
        for pb in obj.pose.bones:
            heads[pb.name][i] = mw[:3, :3] @ np.array(pb.head) + mw[:3, 3]
            tails[pb.name][i] = mw[:3, :3] @ np.array(pb.tail) + mw[:3, 3]
    return exportmath.joints_from_bones(heads, tails)


@pytest.fixture
def keyed(kp, tmp_path):
    """A constructed result keyed on the standalone skeleton (no main camera), saved as result.npz."""
    result = constructed_result(n=48, seed=3)
    result["joint_names"] = np.array(skeleton.JOINT_NAMES)
    path = results.save(tmp_path / "result.npz", **result)
    bpy.context.scene.frame_start = 1
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    want = result["joints_3d"] @ armature.fixed_transform()[:3, :3].T
    return bpy.data.objects[armature.ARMATURE_NAME], want


def _new_armatures(before):
    return [o for o in bpy.data.objects if o.type == 'ARMATURE' and o.name not in before]


@pytest.mark.parametrize("forward, up", [("-Z", "Y"), ("Y", "Z"), ("X", "-Y")])
def test_bvh_reimports_every_joint_within_a_millimetre(keyed, tmp_path, forward, up):
    src, want = keyed
    path = tmp_path / "motion.bvh"
    assert bpy.ops.keypose.export_bvh(filepath=str(path), axis_forward=forward, axis_up=up) == {'FINISHED'}
    text = path.read_text()
    if (forward, up) == ("-Z", "Y"):             # Y up: the head's offset from the neck points up (+Y)
        lines = text.splitlines()
        i = next(i for i, s in enumerate(lines) if s.strip() == "JOINT neck-head")
        assert float(lines[i + 2].split()[2]) > 0.1
    before = {o.name for o in bpy.data.objects}
    bpy.ops.import_anim.bvh(filepath=str(path), axis_forward=forward, axis_up=up, frame_start=1,
                            rotate_mode='NATIVE')
    (obj,) = _new_armatures(before)
    got = imported_joints(obj, np.arange(1, len(want) + 1))
    err = exportmath.position_errors(got, want)
    assert err.max() < 1 * MM, err.max()
    assert bpy.data.objects.get("Keypose Export") is None            # the temporary rig is gone


def test_fbx_reimports_one_take_and_every_joint_within_a_millimetre(keyed, tmp_path):
    src, want = keyed
    actions_before = {a.name for a in bpy.data.actions}
    path = tmp_path / "motion.fbx"
    assert bpy.ops.keypose.export_fbx(filepath=str(path)) == {'FINISHED'}
    assert {a.name for a in bpy.data.actions} == actions_before       # nothing left behind
    before = {o.name for o in bpy.data.objects}
    # Blender's FBX importer shifts animation by its "Animation Offset" (1 frame by default);
    # at 0 the file's times land on the frames they were exported from.
    bpy.ops.import_scene.fbx(filepath=str(path), axis_forward='-Z', axis_up='Y', anim_offset=0.0)
    (obj,) = _new_armatures(before)
    new_actions = [a for a in bpy.data.actions if a.name not in actions_before]
    assert len(new_actions) == 1, [a.name for a in new_actions]        # one take: the motion
    names = {b.name for b in obj.data.bones}
    for leaf in ("neck-head", "r_elbow-r_wrist", "l_knee-l_ankle"):
        assert f"{leaf}_end" in names                                   # leaf bones kept
    got = imported_joints(obj, np.arange(1, len(want) + 1))
    err = exportmath.position_errors(got, want)
    assert err.max() < 1 * MM, err.max()
    body = [o for o in bpy.data.objects if o.name not in before and o.type == 'MESH']
    assert body                                                          # the body mesh came along


def test_export_keeps_the_scene_as_it_was(keyed, tmp_path):
    src, _ = keyed
    scene = bpy.context.scene
    scene.frame_set(7)
    cube = bpy.data.objects.new("User Empty", None)
    scene.collection.objects.link(cube)
    cube.select_set(True)
    bpy.context.view_layer.objects.active = cube
    names = sorted(o.name for o in bpy.data.objects)
    assert bpy.ops.keypose.export_fbx(filepath=str(tmp_path / "m.fbx")) == {'FINISHED'}
    assert bpy.ops.keypose.export_bvh(filepath=str(tmp_path / "m.bvh")) == {'FINISHED'}
    assert sorted(o.name for o in bpy.data.objects) == names
    assert scene.frame_current == 7 and cube.select_get() and bpy.context.view_layer.objects.active == cube
    assert not src.select_get()


def test_file_menus_hold_the_exports_and_the_import(kp):
    from keypose.addon import menus

    def drawn(menu):
        return [f for f in menu._dyn_ui_initialize() if f.__module__ == menus.__name__]
    assert len(drawn(bpy.types.TOPBAR_MT_file_export)) == 1 and len(drawn(bpy.types.TOPBAR_MT_file_import)) == 1
    for idname in list(menus.EXPORTS) + list(menus.IMPORTS):
        group, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, group), name)        # every entry names a registered operator


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["bvh", "fbx"])
def test_export_follows_a_moving_main_camera(clip, truth, scene_dir, tmp_path, fmt):
    """The file holds what Blender shows: the armature parented to the panning, zooming main camera."""
    from tests.addon.test_scene_untouched import orthographic_result
    assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which='MAIN') == {'FINISHED'}
    result = orthographic_result(truth)
    # fixed limb lengths, as the 3D stage returns (the scene's skinned joints vary by a few %,
    # which a bone stretch shows in Blender but BVH offsets cannot carry)
    x = result["joints_3d"]
    d = x[:, skeleton.LINKS[:, 1]] - x[:, skeleton.LINKS[:, 0]]
    lengths = np.median(np.linalg.norm(d, axis=2), axis=0)
    for k, (p, c) in enumerate(skeleton.LINKS):
        x[:, c] = x[:, p] + lengths[k] * d[:, k] / np.linalg.norm(d[:, k], axis=1, keepdims=True)
    path = results.save(tmp_path / "result.npz", **result)
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    src = bpy.data.objects[armature.ARMATURE_NAME]
    frames = np.arange(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1)
    shown = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        shown.append(armature.joint_world_positions(src))
    out = tmp_path / f"motion.{fmt}"
    assert getattr(bpy.ops.keypose, f"export_{fmt}")(filepath=str(out)) == {'FINISHED'}
    before = {o.name for o in bpy.data.objects}
    if fmt == "bvh":
        bpy.ops.import_anim.bvh(filepath=str(out), frame_start=int(frames[0]))
    else:
        bpy.ops.import_scene.fbx(filepath=str(out), anim_offset=0.0)
    (obj,) = _new_armatures(before)
    err = exportmath.position_errors(imported_joints(obj, frames), np.array(shown))
    assert err.max() < 1 * MM, err.max()


def test_bvh_of_stretched_bones_says_what_it_cannot_carry(kp, tmp_path):
    result = constructed_result(n=12, seed=4)
    result["joint_names"] = np.array(skeleton.JOINT_NAMES)
    result["joints_3d"][6:, skeleton.JOINT_INDEX["l_wrist"]] += 0.05       # the forearm grows
    bpy.context.scene.frame_start = 1
    assert bpy.ops.keypose.load_result(filepath=str(results.save(tmp_path / "r.npz", **result))) == {'FINISHED'}
    from keypose.addon import exports
    heard = []
    exports.export_bvh(bpy.context, tmp_path / "s.bvh", warn=heard.append)
    assert heard and "stretched" in heard[0] and (tmp_path / "s.bvh").exists()
