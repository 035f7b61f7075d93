"""World placement in Blender (issue 13 item 4) against a scene's truth.

The result is made from the truth (true world joints, the true moving and zooming camera), so
the Blender armature must land on ``joints_world`` and the Blender camera must see the truth's
own 2D joints.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import armature, operators, tracks, world_scene  # noqa: E402
from keypose.engine.interpolate import link_quaternions  # noqa: E402
from keypose.engine.skeleton import JOINT_INDEX  # noqa: E402


def truth_contact(truth):
    """(N, 2) the truth's contact rule (ankle within 5 cm of its lowest and slower than 0.2 m/s)."""
    xw = truth["joints_world"]
    ankles = xw[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]]
    speed = np.linalg.norm(np.gradient(ankles, axis=0), axis=2) * float(truth["fps"])
    return (ankles[..., 2] < ankles[..., 2].min() + 0.05) & (speed < 0.2)


def world_result(truth):
    """A result with world arrays from the truth; camera-frame joints and their link rotations."""
    n = len(truth["joints_cam"])
    cam = truth["joints_cam"].astype(float)
    return {"joints_3d": cam, "link_quats": link_quaternions(cam), "joints_2d": truth["joints_2d"].astype(float),
            "annotated_frames": np.arange(0, n, 15), "confidence": np.ones(truth["joints_2d"].shape[:2]),
            "joints_world": truth["joints_world"].astype(float), "camera_R": truth["R"].astype(float),
            "camera_t": truth["t"].astype(float), "focal_px": truth["K"][:, 0, 0].astype(float),
            "contact": truth_contact(truth), "camera_flagged": np.zeros(n, bool),
            "person_height_m": np.float64(truth["person_height"])}


@pytest.mark.parametrize("mode", ["DENSE", "SPARSE"])
def test_armature_joints_are_the_world_joints_on_every_frame(clip, truth, mode):
    obj = operators.key_result(bpy.context, world_result(truth), mode=mode)
    assert obj.parent is None
    worst = 0.0
    for row in range(len(truth["joints_world"])):
        bpy.context.scene.frame_set(clip.frame_start + row)
        got = armature.joint_world_positions(obj)
        worst = max(worst, float(np.abs(got - truth["joints_world"][row]).max()))
    assert worst < 1e-3, worst


def test_the_keypose_camera_sees_the_truth_2d_with_the_clip_behind(clip, truth):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    from keypose.runner import worldmath
    scene = bpy.context.scene
    w, h = tracks.clip_size(clip)
    scene.render.resolution_x, scene.render.resolution_y = w, h
    result = world_result(truth)
    operators.key_result(bpy.context, result)
    cam = bpy.data.objects[world_scene.CAMERA_NAME]
    assert cam.users_collection[0].name == world_scene.COLLECTION
    assert scene.camera is not cam
    bg = cam.data.background_images[0]
    assert cam.data.show_background_images and bg.source == 'MOVIE_CLIP' and bg.clip == clip
    engine_px = worldmath.project(result["joints_world"], result["camera_R"], result["camera_t"],
                                  result["focal_px"], w, h)
    worst_truth = worst_engine = 0.0
    for row in range(len(truth["R"])):
        scene.frame_set(clip.frame_start + row)
        px = np.array([tracks.to_pixels(world_to_camera_view(scene, cam, Vector(p.tolist()))[:2], (w, h))
                       for p in truth["joints_world"][row]])
        worst_truth = max(worst_truth, float(np.abs(px - truth["joints_2d"][row]).max()))
        worst_engine = max(worst_engine, float(np.abs(px - engine_px[row]).max()))
    assert worst_truth < 0.5 and worst_engine < 0.5, (worst_truth, worst_engine)


def test_contact_properties_follow_the_contact_array(clip, truth):
    result = world_result(truth)
    assert result["contact"].any() and not result["contact"].all()
    obj = operators.key_result(bpy.context, result, mode="SPARSE")
    for row in range(len(result["contact"])):
        bpy.context.scene.frame_set(clip.frame_start + row)
        got = [obj[p] for p in world_scene.CONTACT_PROPS]
        assert got == [int(v) for v in result["contact"][row]], row
        for k, bone in enumerate(world_scene.SHINS):
            colour = tuple(obj.pose.bones[bone].color.custom.normal)        # stored in 8 bits
            assert (colour == pytest.approx(world_scene.CONTACT_COLOUR, abs=0.005)) == bool(result["contact"][row, k])


def test_ground_plane_lies_at_z0_under_the_path(clip, truth):
    operators.key_result(bpy.context, world_result(truth))
    ground = bpy.data.objects[world_scene.GROUND_NAME]
    v = np.array([ground.matrix_world @ p.co for p in ground.data.vertices])
    assert np.abs(v[:, 2]).max() == 0.0
    xy = truth["joints_world"][..., :2].reshape(-1, 2)
    assert (v[:, :2].min(axis=0) < xy.min(axis=0)).all() and (v[:, :2].max(axis=0) > xy.max(axis=0)).all()


def test_option_makes_it_the_scene_camera_and_camera_placement_ignores_world(clip, truth):
    s = bpy.context.scene.keypose
    s.world_scene_camera = True
    operators.key_result(bpy.context, world_result(truth))
    assert bpy.context.scene.camera == bpy.data.objects[world_scene.CAMERA_NAME]
    s.placement = 'CAMERA'
    obj = operators.key_result(bpy.context, world_result(truth))
    bpy.context.scene.frame_set(clip.frame_start)
    want = truth["joints_cam"][0] @ armature.fixed_transform()[:3, :3].T
    assert np.abs(armature.joint_world_positions(obj) - want).max() < 1e-4


def test_an_older_result_without_world_arrays_keys_in_the_camera_frame(clip, truth):
    result = {k: v for k, v in world_result(truth).items()
              if k not in ("joints_world", "camera_R", "camera_t", "focal_px", "contact")}
    obj = operators.key_result(bpy.context, result)
    assert bpy.data.collections.get(world_scene.COLLECTION) is None
    bpy.context.scene.frame_set(clip.frame_start + 5)
    want = truth["joints_cam"][5] @ armature.fixed_transform()[:3, :3].T
    assert np.abs(armature.joint_world_positions(obj) - want).max() < 1e-4


def test_a_failure_leaves_the_file_as_it_was(clip, truth):
    """A user object called "Keypose Camera": nothing is built, nothing is left behind."""
    user = bpy.data.objects.new(world_scene.CAMERA_NAME, bpy.data.cameras.new("mine"))
    bpy.context.scene.collection.objects.link(user)
    before = {name: set(getattr(bpy.data, name)) for name in ("objects", "actions", "meshes", "collections",
                                                             "armatures", "materials", "cameras")}
    with pytest.raises(Exception, match="not Keypose's"):
        operators.key_result(bpy.context, world_result(truth))
    after = {name: set(getattr(bpy.data, name)) for name in before}
    assert after == before
    assert user.animation_data is None and not user.data.background_images
