"""The world result as Blender gets it (runner.worldmath), on the engine's own world arrays."""
import numpy as np
from scipy.spatial.transform import Rotation

from keypose.engine import ground as gr
from keypose.engine.interpolate import link_quaternions
from keypose.engine.results import REST_DIRECTION
from keypose.engine.skeleton import LINKS, ROOT
from keypose.runner import worldmath

from .test_ground import FPS, standing_scene


def engine_world_result():
    result, camera, _body = standing_scene(pan_deg=6.0)
    out = dict(result, **gr.world_arrays(result, camera, FPS, height_m=1.75))
    out["link_quats"] = link_quaternions(result["joints_3d"])
    return out, camera


def test_armature_space_keys_reproduce_joints_world_and_keep_the_engines_twist():
    result, _camera = engine_world_result()
    arm = worldmath.armature_result(result)
    C = worldmath.armature_matrix()[:3, :3]
    assert np.allclose(arm["joints_3d"] @ C.T, result["joints_world"], atol=1e-12)
    n, L = arm["link_quats"].shape[:2]
    rot = Rotation.from_quat(arm["link_quats"].reshape(-1, 4), scalar_first=True)
    d = rot.apply(np.tile(REST_DIRECTION, (n * L, 1))).reshape(n, L, 3) @ C.T
    want = result["joints_world"][:, LINKS[:, 1]] - result["joints_world"][:, LINKS[:, 0]]
    assert np.abs(d - want / np.linalg.norm(want, axis=2, keepdims=True)).max() < 1e-9
    # The engine turns each frame's rigid pose into the world by camera_R^T: the link
    # rotations are the camera-frame ones so turned (the twist kept), up to sign.
    cam = Rotation.from_quat(result["link_quats"].reshape(-1, 4), scalar_first=True)
    turn = Rotation.from_matrix(np.repeat(C.T[None] @ np.swapaxes(result["camera_R"], 1, 2), L, axis=0))
    assert ((turn * cam).inv() * rot).magnitude().max() < 1e-6


def test_projection_through_the_result_camera_is_the_engines_view():
    result, camera = engine_world_result()
    pp = camera.principal_point
    px = worldmath.project(result["joints_world"], result["camera_R"], result["camera_t"], result["focal_px"],
                           int(2 * pp[0] + 1), int(2 * pp[1] + 1))
    root_px = result["scale"][:, None] * result["joints_3d"][:, ROOT, :2] + result["principal_point"]
    assert np.abs(px[:, ROOT] - root_px).max() < 5.0          # the engine's own check (test_ground)


def test_ground_grid_covers_the_path_on_z0():
    result, _ = engine_world_result()
    verts, faces = worldmath.ground_grid(result["joints_world"], margin=2.0)
    assert (verts[:, 2] == 0).all() and len(faces) > 0
    xy = result["joints_world"][..., :2].reshape(-1, 2)
    assert (verts[:, :2].min(0) <= xy.min(0) - 2.0).all() and (verts[:, :2].max(0) >= xy.max(0) + 2.0).all()
    assert max(len(f) for f in faces) == 4
