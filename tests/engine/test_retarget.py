"""Retarget maths without Blender: bone maps, placement on the floor, rest offsets, aiming."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError, retarget as rt
from keypose.engine.interpolate import link_quaternions
from keypose.engine.skeleton import JOINT_INDEX, LINKS, default_limb_lengths

# A Mixamo hierarchy (names only).
MIXAMO_PARENTS = {"Hips": None, "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Neck": "Spine2",
                  "Head": "Neck", "HeadTop_End": "Head"}
for side in ("Left", "Right"):
    MIXAMO_PARENTS.update({f"{side}Shoulder": "Spine2", f"{side}Arm": f"{side}Shoulder",
                           f"{side}ForeArm": f"{side}Arm", f"{side}Hand": f"{side}ForeArm",
                           f"{side}UpLeg": "Hips", f"{side}Leg": f"{side}UpLeg", f"{side}Foot": f"{side}Leg",
                           f"{side}ToeBase": f"{side}Foot"})


@pytest.mark.parametrize("key, prefix", [("MIXAMO", "mixamorig:"), ("MIXAMO", ""), ("RIGIFY", ""), ("KEYPOSE", "")])
def test_detect_picks_the_preset_and_the_rigs_spelling(key, prefix):
    names = [prefix + b for b in rt.PRESETS[key].bones()] + ["extra_bone", "DEF-spine.001"]
    found, bmap = rt.detect(names)
    assert found == key
    assert all(b in names for b in bmap.bones())


def test_unrecognised_rig_names_the_closest_preset():
    with pytest.raises(EngineError, match="no humanoid bones recognised.*closest preset"):
        rt.detect(["Bone", "Bone.001", "tail.01"])


def test_drivers_inferred_from_the_hierarchy():
    joints = {j: (b, a) for j, (b, a) in rt.PRESETS["MIXAMO"].joints.items()}
    bmap = rt.complete(rt.BoneMap(joints, {}), MIXAMO_PARENTS, MIXAMO_PARENTS)
    assert bmap.drivers == rt.PRESETS["MIXAMO"].drivers       # the preset's hand-written drivers
    assert set(bmap.followers) == {"Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"}


def test_a_map_naming_a_missing_bone_says_which():
    bad = rt.BoneMap(dict(rt.PRESETS["MIXAMO"].joints, l_knee=("Knee.L", "HEAD")), {})
    with pytest.raises(EngineError, match="joint l_knee names bone 'Knee.L'"):
        rt.complete(bad, MIXAMO_PARENTS, MIXAMO_PARENTS)
    with pytest.raises(EngineError, match="not mapped.*r_wrist"):
        rt.complete(rt.BoneMap({j: v for j, v in bad.joints.items() if j != "r_wrist"}, {}),
                    MIXAMO_PARENTS, MIXAMO_PARENTS)


def test_saved_map_round_trips(tmp_path):
    bmap = rt.PRESETS["RIGIFY"]
    rt.save_map(bmap, tmp_path / "m.json")
    back = rt.load_map(tmp_path / "m.json")
    assert back.joints == bmap.joints and back.drivers == bmap.drivers and back.settings == bmap.settings
    (tmp_path / "bad.json").write_text('{"format": "keypose-bone-map", "joints": {"knee": {}}}')
    with pytest.raises(EngineError, match="bad.json: unknown joint 'knee'"):
        rt.load_map(tmp_path / "bad.json")


def _standing(height=1.7):
    """(J, 3) standing joints in a rig's space: z up, facing -y, ankles at 0.08."""
    from keypose.runner import posemath
    x = posemath.rest_joints(default_limb_lengths(height)) @ posemath.CAM_TO_BLENDER.T
    x[:, 2] += 0.08 - x[[JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2].min()
    return x


def _camera(y, pitch_deg=20.0, scale=0.4):
    """Rig-space motion as a result: camera frame (y down), pitched, another scale."""
    to_cam = Rotation.from_euler("x", pitch_deg, degrees=True).as_matrix() @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    return scale * y @ to_cam.T


@pytest.mark.parametrize("travel", [0.0, 3.0])
def test_placement_puts_the_feet_on_the_floor_and_the_body_upright(travel):
    rest = _standing()
    n = 40
    y = np.repeat(rest[None], n, axis=0) + np.linspace(0, travel, n)[:, None, None] * [0.0, -1.0, 0.0]
    jump = slice(20, 25)
    y[jump] += [0.0, 0.0, 0.3]                     # a jump must not lift the floor
    place = rt.placement(_camera(y), rest, floor=0.0)
    got = place.apply(_camera(y))
    ankles = got[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2].min(1)
    on_ground = np.ones(n, bool)
    on_ground[jump] = False
    assert np.abs(ankles[on_ground] - 0.08).max() < 0.005          # 0.3% of the height
    assert np.allclose(ankles[jump], 0.38, atol=0.005)
    assert place.scale == pytest.approx(1 / 0.4, rel=1e-6)          # from the leg lengths
    spine = got[:, JOINT_INDEX["neck"]] - got[:, JOINT_INDEX["pelvis"]]
    assert np.degrees(np.arccos(spine[:, 2] / np.linalg.norm(spine, axis=1))).max() < 0.2


def test_rest_offsets_and_link_rotations_point_the_rig_along_the_result():
    from keypose.runner import posemath
    from scipy.spatial.transform import Rotation as R_
    rng = np.random.default_rng(0)          # fixed seed: arbitrary poses
    rig_rest = _standing() + rng.normal(scale=0.03, size=(15, 3))        # another rest pose
    x = np.cumsum(rng.normal(scale=0.2, size=(6, 15, 3)), axis=0)       # any joints
    rotation = Rotation.random(random_state=1).as_matrix()
    base = np.column_stack([np.cross(posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS),
                            posemath.REST_DIRECTION, posemath.BONE_ROLL_AXIS])
    rest_q = R_.from_matrix(posemath.rest_orientations() @ base.T).as_quat(scalar_first=True)
    G = rt.link_rotations(link_quaternions(x), rest_q, rotation,
                          rt.rest_offsets(rig_rest, posemath.REST_POSE_DIRECTIONS, rotation))
    v = rig_rest[LINKS[:, 1]] - rig_rest[LINKS[:, 0]]
    got = np.einsum("nlij,lj->nli", G, v / np.linalg.norm(v, axis=1, keepdims=True))
    want = (x[:, LINKS[:, 1]] - x[:, LINKS[:, 0]]) @ rotation.T
    assert np.allclose(got, want / np.linalg.norm(want, axis=2, keepdims=True), atol=1e-9)


def test_aim_about_an_offset_pivot_lands_the_point():
    pivot = np.array([0.1, 0.0, 1.0])
    point = np.array([[0.4, 0.0, 1.0]])
    wanted = pivot + 0.3 * np.array([[0.0, 0.6, -0.8]])
    R = rt.aim(pivot, point, wanted)
    assert np.allclose(pivot + (point - pivot) @ R.T, wanted)
