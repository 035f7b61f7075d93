"""On a synthetic scene: the scene's true 3D motion, keyed, lands where the truth says."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import armature, operators, tracks, verify  # noqa: E402


def truth_result(truth):
    """A result made from the scene truth: the true camera-frame joints as joints_3d."""
    n = len(truth["joints_cam"])
    return {"joints_3d": truth["joints_cam"].astype(float), "joints_2d": truth["joints_2d"].astype(float),
            "annotated_frames": np.arange(0, n, 15), "confidence": np.ones(truth["joints_2d"].shape[:2])}


@pytest.mark.parametrize("mode", ["DENSE", "SPARSE"])
def test_truth_motion_through_the_fixed_transform(clip, truth, mode):
    """The truth's limbs stretch a little (a finer skeleton mapped to 15 joints): still exact."""
    result = truth_result(truth)
    obj = operators.key_result(bpy.context, result, mode=mode)
    M = armature.fixed_transform()
    height = np.ptp(truth["joints_world"][0, :, 2])
    n = len(result["joints_3d"])
    for row in (0, 1, n // 3, n // 2, n - 1):
        bpy.context.scene.frame_set(clip.frame_start + row)
        got = armature.joint_world_positions(obj)
        want = result["joints_3d"][row] @ M[:3, :3].T + M[:3, 3]
        assert np.abs(got - want).max() < 1e-4 * height


def test_truth_motion_follows_the_moving_main_camera_into_the_world(clip, truth, scene_dir):
    """Parented to the main camera built from K, R, t, the armature reproduces joints_world."""
    assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which='MAIN') == {'FINISHED'}
    cam = bpy.context.scene.keypose.main_camera
    assert cam is not None and cam.type == 'CAMERA'
    obj = operators.key_result(bpy.context, truth_result(truth))
    assert obj.parent == cam
    height = np.ptp(truth["joints_world"][0, :, 2])
    n = len(truth["joints_world"])
    for row in (0, n // 4, n // 2, n - 1):
        bpy.context.scene.frame_set(clip.frame_start + row)
        got = armature.joint_world_positions(obj)
        assert np.abs(got - truth["joints_world"][row]).max() < 1e-4 * height, row


@pytest.mark.parametrize("suffix", ["", "_ref"])
def test_camera_from_parameters_projects_like_the_truth(clip, truth, suffix):
    """A world point projected by the Blender camera equals the truth's pixel (K, R, t),
    for the panning, zooming main camera and for the reference camera."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    w, h = int(truth["width"]), int(truth["height"])
    cam = verify.camera_from_krt(bpy.context, "probe", truth["K" + suffix], truth["R" + suffix],
                                 truth["t" + suffix], w, h)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = w, h
    for row in (0, len(truth["R"]) // 2, len(truth["R"]) - 1):
        scene.frame_set(clip.frame_start + row)
        for j in (0, 8, 11):
            co = world_to_camera_view(scene, cam, Vector(truth["joints_world"][row, j].tolist()))
            px = tracks.to_pixels((co.x, co.y), (w, h))   # as a marker there reads
            want = truth["joints_2d" + suffix][row, j]
            assert px == pytest.approx(tuple(want), abs=1e-3)


def test_a_weak_perspective_result_is_stood_where_the_main_camera_sees_the_person(clip, truth, scene_dir):
    """A result with only relative depth (pixel = scale * (x, y) + principal_point) is placed at
    depth f / scale in front of the zooming main camera: built from the truth that way, it
    lands on the truth's world joints, so a reference camera sees it."""
    from keypose.engine.skeleton import ROOT
    assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which='MAIN') == {'FINISHED'}
    cam_joints = truth["joints_cam"].astype(float)
    depth = cam_joints[:, ROOT, 2]
    K = truth["K"]
    relative = cam_joints.copy()
    relative[:, :, 2] -= depth[:, None]
    result = dict(truth_result(truth), joints_3d=relative, scale=0.5 * (K[:, 0, 0] + K[:, 1, 1]) / depth,
                  principal_point=K[0, :2, 2])
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = int(truth["width"]), int(truth["height"])
    # the person's height as the user gives it: the one the result's own limbs imply (metres)
    from keypose.engine.placement import result_height
    scene.keypose.subject_height = result_height(relative)
    obj = operators.key_result(bpy.context, result)
    height = np.ptp(truth["joints_world"][0, :, 2])
    n = len(truth["joints_world"])
    for row in (0, n // 2, n - 1):
        bpy.context.scene.frame_set(clip.frame_start + row)
        got = armature.joint_world_positions(obj)
        assert np.abs(got - truth["joints_world"][row]).max() < 1e-3 * height, row
