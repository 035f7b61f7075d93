"""Verification render (paper Fig. 11): files, sizes, and the character where the truth is."""
import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.engine import results  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture
def verified(clip, truth, scene_dir, tmp_path):
    s = bpy.context.scene.keypose
    n = len(truth["joints_cam"])
    path = tmp_path / "result.npz"
    results.save(path, joints_3d=truth["joints_cam"].astype(float), joints_2d=truth["joints_2d"].astype(float),
                 annotated_frames=np.arange(0, n, 15), confidence=np.ones((n, 15)))
    ref = bpy.data.movieclips.load(str(sorted((scene_dir / "reference").glob("*.png"))[0]))
    s.ref_clip = ref
    for which in ('MAIN', 'REFERENCE'):
        assert bpy.ops.keypose.camera_from_truth(filepath=str(scene_dir / "truth.npz"), which=which) == {'FINISHED'}
    assert bpy.ops.keypose.load_result(filepath=str(path)) == {'FINISHED'}
    s.output_dir = str(tmp_path / "out")
    s.verify_every = n // 3
    scene = bpy.context.scene
    before = (scene.camera, scene.render.engine, scene.render.resolution_x, scene.frame_current)
    assert bpy.ops.keypose.render_verification() == {'FINISHED'}
    # the render settings are the person's again afterwards
    assert (scene.camera, scene.render.engine, scene.render.resolution_x, scene.frame_current) == before
    return tmp_path / "out" / "verify", list(range(0, n, n // 3))


def test_verification_pictures_exist_with_the_expected_size(verified, truth):
    folder, rows = verified
    w, h = int(truth["width"]), int(truth["height"])
    for row in rows:
        img = cv2.imread(str(folder / f"frame_{row:05d}.png"))
        assert img is not None
        # reference frame | render | input frame, each at the video's height
        assert img.shape == (h, 3 * w, 3)
    sheet = cv2.imread(str(folder / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 0 and sheet.shape[1] == 1200


def test_render_shows_the_character_where_the_truth_projects_it(verified, truth):
    folder, rows = verified
    w, h = int(truth["width"]), int(truth["height"])
    for row in rows:
        render = cv2.imread(str(folder / f"render_{row:05d}.png"), cv2.IMREAD_UNCHANGED)
        assert render.shape == (h, w, 4)
        alpha = cv2.dilate(render[..., 3], np.ones((3, 3), np.uint8))
        px = np.round(truth["joints_2d_ref"][row]).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        assert inside.sum() >= 12
        hit = alpha[px[inside, 1], px[inside, 0]] > 0
        assert hit.mean() >= 0.9, (row, hit)
        # and it is a figure, not a filled frame: little of the picture is covered
        assert (render[..., 3] > 0).mean() < 0.25
