"""Check views in Blender (issue 14 item 4): the side and top cameras are the engine's views, and a
turntable MP4 is written with one frame per scene frame, the user's scene untouched."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import check_views, operators, world_scene  # noqa: E402
from keypose.engine.check_views import facing_axes, view_frames  # noqa: E402
from keypose.runner.posemath import CAM_TO_BLENDER  # noqa: E402

from .test_world_scene import world_result  # noqa: E402


def _rna_values(struct) -> dict:
    out = {}
    for prop in struct.bl_rna.properties:
        if prop.identifier == "rna_type" or prop.type in ('POINTER', 'COLLECTION'):
            continue
        value = getattr(struct, prop.identifier)
        out[prop.identifier] = tuple(value) if hasattr(value, "__len__") and not isinstance(value, str) else value
    return out


def scene_settings(scene) -> dict:
    """Every plain setting of the scene, its render, output, colour and Workbench settings."""
    return {"scene": _rna_values(scene), "render": _rna_values(scene.render),
            "image": _rna_values(scene.render.image_settings), "ffmpeg": _rna_values(scene.render.ffmpeg),
            "shading": _rna_values(scene.display.shading), "view": _rna_values(scene.view_settings),
            "camera": scene.camera, "objects": set(scene.objects), "scenes": set(bpy.data.scenes),
            "data": {n: set(getattr(bpy.data, n)) for n in ("objects", "cameras", "actions", "images", "meshes")}}


@pytest.fixture
def keyed(clip, truth):
    user_cam = bpy.data.objects.new("user camera", bpy.data.cameras.new("user camera"))
    bpy.context.scene.collection.objects.link(user_cam)
    bpy.context.scene.camera = user_cam
    return operators.key_result(bpy.context, world_result(truth))


def test_check_cameras_see_what_the_engine_check_views_show(keyed, clip, truth):
    scene = bpy.context.scene
    scene.frame_set(clip.frame_start + 7)
    before = scene_settings(scene)
    assert bpy.ops.keypose.check_views() == {'FINISHED'}
    assert scene.camera.name == "user camera" and scene.frame_current == clip.frame_start + 7
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    X = truth["joints_world"] @ CAM_TO_BLENDER            # the engine's camera-like axes
    size = 256
    views = view_frames(X, facing_axes(X), size)
    scene.render.resolution_x = scene.render.resolution_y = size
    for view, name in check_views.CAMERA_NAMES.items():
        cam = bpy.data.objects[name]
        assert cam.data.type == 'ORTHO' and cam.users_collection[0].name == check_views.COLLECTION
        worst = 0.0
        for row in (0, 30, 77, len(X) - 1):
            want = views[view](X[row]) / size
            co = np.array([world_to_camera_view(scene, cam, Vector(p.tolist())) for p in truth["joints_world"][row]])
            got, depth = np.c_[co[:, 0], 1.0 - co[:, 1]], co[:, 2]
            worst = max(worst, float(np.abs(got - want).max()))
            assert (depth > cam.data.clip_start).all() and (depth < cam.data.clip_end).all()
        assert worst < 1e-5, (view, worst)
    after = scene_settings(scene)
    assert after["camera"] == before["camera"]
    # a second press moves the same two cameras, adds none
    n = len(bpy.data.objects)
    assert bpy.ops.keypose.check_views() == {'FINISHED'} and len(bpy.data.objects) == n


def test_turntable_mp4_has_a_frame_per_scene_frame_and_the_scene_is_unchanged(keyed, clip, tmp_path):
    import cv2
    scene = bpy.context.scene
    scene.frame_set(clip.frame_start + 3)
    before = scene_settings(scene)
    out = tmp_path / "turn.mp4"
    first, last = clip.frame_start + 10, clip.frame_start + 33
    assert bpy.ops.keypose.turntable(frame_start=first, frame_end=last, size=96, filepath=str(out)) == {'FINISHED'}
    assert out.exists()
    cap = cv2.VideoCapture(str(out))
    count, shape, moving = 0, None, []
    ok, img = cap.read()
    while ok:
        count, shape = count + 1, img.shape
        moving.append(img)
        ok, img = cap.read()
    cap.release()
    assert count == last - first + 1 and shape[:2] == (96, 96)
    # something was drawn and the view changes as the camera circles
    assert max(float(np.ptp(f)) for f in moving) > 50
    assert np.abs(moving[0].astype(int) - moving[len(moving) // 2]).mean() > 1.0
    assert scene_settings(scene) == before
    assert bpy.data.objects.get(world_scene.GROUND_NAME) is not None   # the world scene stays


def test_turntable_refuses_an_empty_range_and_leaves_nothing(keyed, clip, tmp_path):
    before = scene_settings(bpy.context.scene)
    out = tmp_path / "turn.mp4"
    with pytest.raises(RuntimeError, match="at least two frames"):
        bpy.ops.keypose.turntable(frame_start=20, frame_end=20, filepath=str(out))
    assert not out.exists() and scene_settings(bpy.context.scene) == before


def test_a_turntable_stopped_half_way_leaves_nothing(keyed, clip, tmp_path):
    """Esc in a modal run closes the generator between frames: its scenes and camera go."""
    from keypose.addon import turntable
    before = scene_settings(bpy.context.scene)
    out = tmp_path / "turn.mp4"
    gen = turntable.render_turntable(bpy.context, out, clip.frame_start, clip.frame_start + 30, size=32)
    for _ in range(8):
        next(gen)
    assert bpy.data.scenes.get(turntable.RENDER_SCENE) is not None
    gen.close()
    assert not out.exists() and scene_settings(bpy.context.scene) == before
