"""The batch's Blender steps stand the armature at the subject's metric height, as the panel
does: checked against the scene's truth in the saved scene.blend."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose import runner  # noqa: E402
from keypose.addon import armature, batch  # noqa: E402
from keypose.engine import placement, results, skeleton  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402
from keypose.runner.inputs import load_reference_camera  # noqa: E402


def orthographic_result(truth):
    """What the engine returns for the scene: metric shape, depth only relative, pixels per unit."""
    cam = truth["joints_cam"].astype(float)
    z = cam[:, skeleton.ROOT, 2]
    K = truth["K"]
    x3 = cam.copy()
    x3[..., 2] -= z[:, None]
    n = len(cam)
    return dict(joints_3d=x3, joints_2d=truth["joints_2d"].astype(float), annotated_frames=np.arange(0, n, 15),
                scale=0.5 * (K[:, 0, 0] + K[:, 1, 1]) / z, principal_point=K[0, :2, 2],
                confidence=np.ones((n, skeleton.J)))


def batch_scene(kp, scene_dir, result_path, out, height):
    """Run the batch's Blender steps (as ``--phase render`` does) and open the scene.blend they save."""
    settings = runner.Settings(video=scene_dir / "main", out=out, person_height=height,
                               reference_camera=scene_dir / "truth.npz", verify_every=10_000)
    out.mkdir(parents=True, exist_ok=True)
    with open_frames(settings.video) as source:
        ref = load_reference_camera(settings.reference_camera, source)
        paths = batch.blender_steps(result_path, settings, source, None, ref, runner.Outcome())
    bpy.ops.wm.open_mainfile(filepath=str(paths["blend"]))
    return bpy.data.objects[armature.ARMATURE_NAME]


def pelvis_and_height(obj, rows):
    """World pelvis per row and the standing height the keyed armature's limbs imply (m)."""
    scene = bpy.context.scene
    joints = []
    for row in rows:
        scene.frame_set(scene.frame_start + row)
        joints.append(armature.joint_world_positions(obj))
    joints = np.array(joints)
    return joints[:, skeleton.ROOT], placement.result_height(joints)


def test_batch_stands_the_armature_at_the_subject_height(kp, scene_dir, truth, tmp_path):
    result = orthographic_result(truth)
    path = results.save(tmp_path / "result.npz", **result)
    n = len(result["joints_3d"])
    rows = [0, n // 3, n - 1]
    true_pelvis = truth["joints_world"][rows, skeleton.ROOT]
    cam_centre = -np.einsum("nji,nj->ni", truth["R"][rows], truth["t"][rows])     # -R^T t
    true_depth = np.linalg.norm(true_pelvis - cam_centre, axis=1)

    # At the height the result's own limbs give in metres, the armature is where the truth is.
    exact = placement.result_height(result["joints_3d"])
    # the truth's limbs stretch a little: the height of these rows, per metre of subject height
    rows_height = placement.result_height(result["joints_3d"][rows]) / exact
    obj = batch_scene(kp, scene_dir, path, tmp_path / "exact", exact)
    assert bpy.context.scene.keypose.subject_height == pytest.approx(exact, rel=1e-6)   # kept in scene.blend
    pelvis, height = pelvis_and_height(obj, rows)
    assert np.abs(pelvis - true_pelvis).max() < 0.01                                # 1 cm, ~19 m away
    assert height == pytest.approx(exact * rows_height, rel=1e-4)

    # The truth's own standing height (what a user types), and 1.5 times it.
    given = float(truth["person_height"])
    obj = batch_scene(kp, scene_dir, path, tmp_path / "given", given)
    pelvis, height = pelvis_and_height(obj, rows)
    depth = np.linalg.norm(pelvis - cam_centre, axis=1)
    assert height == pytest.approx(given * rows_height, rel=1e-4)
    assert np.abs(depth / true_depth - given / exact).max() < 1e-3       # depth follows the height
    assert np.abs(depth / true_depth - 1).max() < 0.05                   # and lands near the truth's
    obj = batch_scene(kp, scene_dir, path, tmp_path / "tall", 1.5 * given)
    pelvis, height = pelvis_and_height(obj, rows)
    assert height == pytest.approx(1.5 * given * rows_height, rel=1e-4)
    assert np.linalg.norm(pelvis - cam_centre, axis=1) / depth == pytest.approx(np.full(3, 1.5), rel=1e-3)
