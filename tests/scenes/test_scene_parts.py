"""The scene builder's plain parts (no Blender): camera geometry, BVH checks, bone tables."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import skeleton
from scenes import bvh_map, cameras

BVH = bvh_map.Path(__file__).resolve().parents[2] / "scenes" / "motion" / "cmu_002_07.bvh"


def test_look_at_puts_the_target_on_the_optical_axis_upright():
    eye, target = np.array([0.0, -19.0, 6.5]), np.array([0.3, 0.1, 1.0])
    R = cameras.look_at(eye, target)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
    cam = R @ (target - eye)
    assert np.allclose(cam[:2], 0) and cam[2] > 0
    above = R @ (target + [0, 0, 1] - eye)              # a point above the target ...
    assert above[1] < 0                                 # ... is higher in the image (y down)
    right = R @ (target + [1, 0, 0] - eye)              # +x world is to the right seen from -y
    assert right[0] > 0


def test_intrinsics_centre_pixel_convention():
    K = cameras.intrinsics(np.array([1000.0]), 640, 360)[0]
    R, t = np.eye(3)[None], np.zeros((1, 3))
    _, px = cameras.project(np.array([[[0.0, 0.0, 5.0], [0.5, -0.25, 5.0]]]), K[None], R, t)
    assert np.allclose(px[0, 0], [319.5, 179.5])         # centre of the middle 2x2 pixels
    assert np.allclose(px[0, 1], [319.5 + 100, 179.5 - 50])


def test_blender_camera_conversion_round_trips():
    rng = np.random.default_rng(1)
    R = Rotation.random(5, random_state=rng).as_matrix()
    t = rng.normal(size=(5, 3)) * 10
    loc, quat = cameras.to_blender(R, t)
    M = np.zeros((5, 4, 4))
    M[:, :3, :3] = Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_matrix()
    M[:, :3, 3], M[:, 3, 3] = loc, 1
    R2, t2 = cameras.from_blender(M)
    assert np.allclose(R2, R) and np.allclose(t2, t)
    # Blender's camera looks down its own -Z: the OpenCV forward axis
    assert np.allclose(-M[:, :3, 2], R[:, 2])


def test_follow_lags_by_its_time_constant_at_any_frame_rate():
    for fps in (25.0, 60.0):
        n = int(3 * fps)
        step = np.zeros((n, 1))
        step[1:] = 1.0                                  # target jumps at frame 1
        out = cameras.follow(step, fps, tau=0.5)
        k = 1 + int(round(0.5 * fps))                   # one time constant later
        assert out[0, 0] == 0 and abs(out[k, 0] - (1 - np.exp(-1))) < 0.03
        assert np.all(np.diff(out[:, 0]) >= 0) and out[-1, 0] > 0.99


def test_shake_is_small_smooth_and_seeded():
    times = np.arange(300) / 30.0
    a = cameras.shake(times, np.radians(0.06), seed=3)
    assert np.allclose(a, cameras.shake(times, np.radians(0.06), seed=3))
    assert not np.allclose(a, cameras.shake(times, np.radians(0.06), seed=4))
    rms = np.sqrt((a ** 2).mean(axis=0))
    assert np.all((rms > np.radians(0.03)) & (rms < np.radians(0.1)))
    assert np.abs(np.diff(a, axis=0)).max() < np.radians(0.06)   # no jumps between frames


def test_bvh_info_of_the_bundled_clip():
    info = bvh_map.read_bvh_info(BVH)
    assert info.frames == 1126 and abs(info.fps - 60) < 0.01
    assert info.bones[0] == "CC_Base_Hip"
    name, table = bvh_map.choose_table(info.bones)
    assert name == "cc_base"
    for joint, keys in bvh_map.JOINT_KEYS.items():
        assert joint in skeleton.JOINT_NAMES and all(table[k] in info.bones for k in keys)


def test_bvh_errors_name_the_problem(tmp_path):
    text = BVH.read_text()
    lines = text.splitlines()
    motion = lines.index("MOTION")
    short = tmp_path / "short.bvh"
    short.write_text("\n".join(lines[:motion + 3] + [lines[motion + 3] + " 1.0"] + lines[motion + 4:]))
    with pytest.raises(bvh_map.SceneError, match=rf"line {motion + 4} \(frame 1\) has"):
        bvh_map.read_bvh_info(short)
    few = tmp_path / "few.bvh"
    few.write_text("\n".join(lines[:motion + 10]))
    with pytest.raises(bvh_map.SceneError, match="header says 1126 frames, file has 7"):
        bvh_map.read_bvh_info(few)
    with pytest.raises(bvh_map.SceneError, match="not found"):
        bvh_map.read_bvh_info(tmp_path / "nothing.bvh")


def test_unknown_skeleton_names_every_missing_joint():
    bones = set(bvh_map.TABLES["cmu"].values()) - {"LeftForeArm", "Neck"}
    with pytest.raises(bvh_map.SceneError) as err:
        bvh_map.choose_table(bones, "x.bvh")
    msg = str(err.value)
    assert "unknown skeleton in x.bvh" in msg and "closest known skeleton: cmu" in msg
    assert "l_elbow (LeftForeArm)" in msg and "neck (Neck)" in msg and "head (Head + Neck)" in msg
    assert "r_elbow" not in msg
