"""The user's scene is left as it was: verification renders in a scene of its own, the
armature is placed from the clip's own pixel size and the subject's metric height, and bad
input changes nothing."""
import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import armature  # noqa: E402
from keypose.engine import placement, results, skeleton  # noqa: E402

pytestmark = pytest.mark.slow
WATCHED = ("render", "render.image_settings", "display", "display.shading", "cycles", "view_settings", "eevee")


def settings(scene) -> dict:
    """Every plain property of the render, Workbench, Cycles, EEVEE and colour settings."""
    out = {}
    for path in WATCHED:
        struct = scene
        for part in path.split("."):
            struct = getattr(struct, part, None)
        if struct is None:
            continue
        for prop in struct.bl_rna.properties:
            if prop.identifier == "rna_type" or prop.type in ('POINTER', 'COLLECTION'):
                continue
            value = getattr(struct, prop.identifier)
            out[f"{path}.{prop.identifier}"] = tuple(value) if hasattr(value, "__len__") and not isinstance(value, str) else value
    out["camera"] = scene.camera.name if scene.camera else None
    out["frame_current"] = scene.frame_current
    out["objects"] = sorted((o.name, o.hide_render, o.hide_get()) for o in scene.objects)
    return out


def users_own_settings(scene) -> None:
    """Settings a person may have chosen, none of them what the verification wants."""
    r = scene.render
    r.engine = 'CYCLES'
    r.resolution_x, r.resolution_y, r.resolution_percentage = 1920, 1080, 50
    r.image_settings.file_format = 'JPEG'
    r.image_settings.color_mode = 'RGB'
    r.film_transparent = False
    r.filepath = "//renders/shot_"
    scene.display.shading.light = 'FLAT'
    scene.display.shading.color_type = 'SINGLE'
    scene.cycles.samples = 256
    scene.cycles.use_denoising = True
    scene.cycles.device = 'GPU'


def truth_result(truth, path):
    n = len(truth["joints_cam"])
    return results.save(path, joints_3d=truth["joints_cam"].astype(float), joints_2d=truth["joints_2d"].astype(float),
                        annotated_frames=np.arange(0, n, 15), confidence=np.ones((n, 15)))


def test_verification_leaves_every_setting_and_renders_only_the_character(clip, truth, scene_dir, tmp_path):
    s = bpy.context.scene.keypose
    scene = bpy.context.scene
    for which in ('MAIN', 'REFERENCE'):
        assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which=which) == {'FINISHED'}
    assert bpy.ops.keypose.load_result(filepath=str(truth_result(truth, tmp_path / "result.npz"))) == {'FINISHED'}
    # the startup cube, big, where the person stands: it must not appear in the renders
    bpy.ops.mesh.primitive_cube_add(size=3.0, location=tuple(truth["joints_world"][0, skeleton.ROOT]))
    users_own_settings(scene)
    scene.frame_set(5)
    before = settings(scene)
    n_scenes = len(bpy.data.scenes)
    s.output_dir = str(tmp_path / "out")
    s.verify_every = 60
    for engine in ('BLENDER_WORKBENCH', 'CYCLES'):
        s.verify_engine = engine
        assert bpy.ops.keypose.render_verification() == {'FINISHED'}
        assert settings(scene) == before
        assert len(bpy.data.scenes) == n_scenes
        render = cv2.imread(str(tmp_path / "out" / "verify" / "render_00000.png"), cv2.IMREAD_UNCHANGED)
        assert render.shape[2] == 4 and 0 < (render[..., 3] > 0).mean() < 0.25   # a figure, not a cube
    saved = tmp_path / "user.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(saved))
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    after = settings(bpy.context.scene)
    changed = {k: (before[k], after.get(k)) for k in before if after.get(k) != before[k]}
    assert not changed, changed
    assert [sc.name for sc in bpy.data.scenes] == [scene_name for scene_name in [bpy.context.scene.name]]


def orthographic_result(truth):
    """What the engine returns for the scene: metric shape, depth only relative, pixels per metre."""
    cam = truth["joints_cam"].astype(float)
    z = cam[:, skeleton.ROOT, 2]
    K = truth["K"]
    scale = K[:, 0, 0] / z                          # weak perspective at the pelvis
    x3 = cam.copy()
    x3[..., 2] -= z[:, None]
    n = len(cam)
    return dict(joints_3d=x3, joints_2d=truth["joints_2d"].astype(float), annotated_frames=np.arange(0, n, 15),
                scale=scale, principal_point=K[0, :2, 2], confidence=np.ones((n, 15)))


def test_armature_stands_where_the_truth_is_at_the_subjects_height(clip, truth, scene_dir, tmp_path):
    s = bpy.context.scene.keypose
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080     # not the clip's 320 x 180
    assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which='MAIN') == {'FINISHED'}
    result = orthographic_result(truth)
    path = results.save(tmp_path / "result.npz", **result)
    s.subject_height = placement.result_height(result["joints_3d"])    # the result's own metric height
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    obj = bpy.data.objects[armature.ARMATURE_NAME]
    rows = (0, 60, len(result["joints_3d"]) - 1)
    depth = []
    for row in rows:
        scene.frame_set(1 + row)
        got = armature.joint_world_positions(obj)[skeleton.ROOT]
        want = truth["joints_world"][row, skeleton.ROOT]
        assert np.linalg.norm(got - want) < 0.01, (row, got, want)        # within 1 cm at ~19 m
        depth.append(np.linalg.norm(got - np.array(s.main_camera.matrix_world.translation)))
    # a person 1.5 times as tall is 1.5 times as far away for the same picture
    s.subject_height *= 1.5
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    scene.frame_set(1 + rows[0])
    got = armature.joint_world_positions(bpy.data.objects[armature.ARMATURE_NAME])[skeleton.ROOT]
    far = np.linalg.norm(got - np.array(s.main_camera.matrix_world.translation))
    assert abs(far / depth[0] - 1.5) < 0.01


def test_a_result_for_another_clip_size_is_refused_and_changes_nothing(clip, truth, tmp_path):
    result = orthographic_result(truth)
    result["joints_2d"] = result["joints_2d"] * 6.0                     # made on a 1920 x 1080 video
    path = results.save(tmp_path / "big.npz", **result)
    names = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(RuntimeError, match="another clip size"):
        bpy.ops.keypose.load_result(filepath=str(path))
    assert sorted(o.name for o in bpy.data.objects) == names
    assert not bpy.data.actions


def test_a_camera_file_with_wrong_shapes_is_refused_and_changes_nothing(kp, tmp_path):
    bad = tmp_path / "cam.npz"
    np.savez(bad, K_ref=np.eye(3), R_ref=np.eye(3)[None].repeat(4, 0), t_ref=np.zeros((3, 3)), width=320, height=180)
    with pytest.raises(RuntimeError, match="cam.npz"):
        bpy.ops.keypose.camera_from_truth(filepath=str(bad), which='REFERENCE')
    assert not bpy.data.objects and not bpy.data.cameras and not bpy.data.actions


def test_unsaved_file_writes_under_the_temporary_folder(kp):
    from keypose.addon import operators, paths
    assert not bpy.data.filepath
    got = operators.abspath("//keypose_cache")
    assert got == (paths.unsaved_folder() / "keypose_cache").resolve()
