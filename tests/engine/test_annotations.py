"""The annotation file: round trip, validation messages, atomic save with backup."""
import copy
import json

import numpy as np
import pytest

from keypose.engine import EngineError, annotations as A
from keypose.engine.skeleton import J, JOINT_INDEX, JOINT_NAMES, L, LINK_INDEX, default_limb_lengths


def sample() -> A.Annotations:
    rng = np.random.default_rng(1)
    ann = A.Annotations(image_size=(640, 360), video="clip.mp4",
                        setup={"frame": 0, "head": (320.5, 40.25), "l_foot": (300.0, 330.0), "r_foot": (345.0, 331.5)})
    for frame, parts in ((40, ["upper"]), (3, ["upper", "lower"]), (17, ["lower"])):
        joints = rng.uniform(0, 360, (J, 2))
        depth = rng.choice([-1, 0, 1], L).astype(np.int8)
        ann.set_keyframe(frame, joints, depth, parts)
    ann.joints[1, JOINT_INDEX["l_wrist"]] = np.nan   # a joint left unmarked
    return ann


def doc() -> dict:
    return A.to_dict(sample())


def test_frames_are_kept_sorted_and_replaced_in_place():
    ann = sample()
    assert ann.frames.tolist() == [3, 17, 40]
    assert ann.parts == [["upper", "lower"], ["lower"], ["upper"]]
    ann.set_keyframe(17, np.zeros((J, 2)), np.ones(L), ["upper"])
    assert ann.frames.tolist() == [3, 17, 40] and ann.parts[1] == ["upper"]
    assert (ann.joints[1] == 0).all()
    assert ann.missing([0, 3, 17, 18]) == [0, 18]
    with pytest.raises(EngineError, match="frame 5"):
        ann.index_of(5)


def test_round_trip_through_a_file(tmp_path):
    ann = sample()
    ann.limb_lengths = default_limb_lengths(1.83)
    path = tmp_path / "ann.json"
    assert A.save(ann, path) is None          # nothing to back up yet
    back = A.load(path)
    assert back.frames.tolist() == ann.frames.tolist()
    # pixels are stored to a thousandth of a pixel
    np.testing.assert_allclose(back.joints, ann.joints, atol=5e-4)
    assert np.isnan(back.joints[1, JOINT_INDEX["l_wrist"]]).all()
    assert (back.depth == ann.depth).all() and back.depth.dtype == np.int8
    assert back.parts == ann.parts
    np.testing.assert_array_equal(back.limb_lengths, ann.limb_lengths)
    assert back.setup == ann.setup and back.image_size == (640, 360) and back.video == "clip.mp4"
    saved = json.loads(path.read_text())
    assert saved["format"] == "keypose-annotations" and saved["version"] == 1
    assert saved["joint_names"] == list(JOINT_NAMES)
    d = saved["keyframes"][0]["depth"]
    assert set(d.values()) <= {"toward", "away"}
    assert len(d) == int((ann.depth[0] != 0).sum())   # 0 = not given is not written


def test_proposed_flags_and_their_probabilities_round_trip(tmp_path):
    ann = sample()
    ann.proposed = {17: ("neck-head", "l_knee-l_ankle")}
    ann.probability = {17: {"neck-head": 0.97, "l_knee-l_ankle": 0.61}}
    A.save(ann, tmp_path / "ann.json")
    back = A.load(tmp_path / "ann.json")
    assert back.proposed == ann.proposed and back.probability == ann.probability
    assert A.subset(back, 0, 10).probability == {} and A.subset(back, 10, 20).probability == ann.probability
    row = json.loads((tmp_path / "ann.json").read_text())["keyframes"][1]
    assert row["frame"] == 17 and row["probability"] == {"neck-head": 0.97, "l_knee-l_ankle": 0.61}


def test_depth_words_map_to_signs():
    d = doc()
    d["keyframes"] = [{"frame": 2, "joints": {"head": [1, 2]},
                       "depth": {"neck-head": "toward", "r_elbow-r_wrist": "away"}}]
    ann = A.from_dict(d)
    assert ann.depth[0, LINK_INDEX["neck-head"]] == -1
    assert ann.depth[0, LINK_INDEX["r_elbow-r_wrist"]] == 1
    assert (np.delete(ann.depth[0], [LINK_INDEX["neck-head"], LINK_INDEX["r_elbow-r_wrist"]]) == 0).all()
    assert ann.parts == [["upper", "lower"]]        # default when not said
    assert np.isnan(ann.joints[0, 1:]).all() and ann.joints[0, 0].tolist() == [1.0, 2.0]


def test_partial_limb_lengths_keep_the_table_proportions():
    d = doc()
    table = default_limb_lengths()
    d["limb_lengths"] = {"pelvis-neck": 2 * table[LINK_INDEX["pelvis-neck"]]}
    ann = A.from_dict(d)
    np.testing.assert_allclose(ann.lengths(), 2 * table)
    d["limb_lengths"] = None
    np.testing.assert_allclose(A.from_dict(d).lengths(), table)


def _broken(mutate):
    d = copy.deepcopy(doc())
    mutate(d)
    return d


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="other"), r"f\.json: not a keypose-annotations file"),
    (lambda d: d.update(version=2), r"f\.json: version 2 is not supported"),
    (lambda d: d.update(joint_names=list(JOINT_NAMES[::-1])), "canonical 15 joints in order"),
    (lambda d: d.update(joint_names=["head", "nose"]), r"unknown joint name\(s\) \['nose'\]"),
    (lambda d: d.update(image_size=[640]), "image_size must be"),
    (lambda d: d.update(image_size=["a", "b"]), "image_size must be"),
    (lambda d: d.update(limb_lengths={"pelvis-nose": 1.0}), r"unknown link\(s\) \['pelvis-nose'\]"),
    (lambda d: d.update(limb_lengths={"neck-head": -1.0}), "limb length of neck-head must be a positive"),
    (lambda d: d.update(limb_lengths={"neck-head": True}), "limb length of neck-head"),
    (lambda d: d.update(limb_lengths=[1, 2]), "limb_lengths must map link names"),
    (lambda d: d["setup"].pop("r_foot"), r"setup lacks \['r_foot'\]"),
    (lambda d: d["setup"].update(head=None), "every setup mark"),
    (lambda d: d["setup"].update(frame=-1), "setup: frame index must be >= 0"),
    (lambda d: d["setup"].update(l_foot="12"), r"setup mark l_foot: expected \[x, y\]"),
    (lambda d: d.update(setup=[0, 1]), "setup must be an object"),
    (lambda d: d.update(keyframes={"frame": 1}), "keyframes must be a list"),
    (lambda d: d["keyframes"][0].pop("frame"), "a keyframe entry has no 'frame'"),
    (lambda d: d["keyframes"][0].update(frame=-2), "keyframe -2: frame index must be >= 0"),
    (lambda d: d["keyframes"][0].update(frame=3.5), "keyframe 3.5: frame must be a whole number"),
    (lambda d: d["keyframes"][0].update(frame="3"), "frame must be a whole number"),
    (lambda d: d["keyframes"][1].update(frame=3), "keyframe 3 appears twice"),
    (lambda d: d["keyframes"][1]["joints"].update(nose=[1, 2]), "keyframe 17: unknown joint 'nose'"),
    (lambda d: d["keyframes"][1]["joints"].update(r_knee=[1]), r"keyframe 17, joint r_knee: expected \[x, y\]"),
    (lambda d: d["keyframes"][1]["joints"].update(r_knee="12"), r"keyframe 17, joint r_knee: expected \[x, y\]"),
    (lambda d: d["keyframes"][1]["joints"].update(r_knee=[1, float("nan")]), "joint r_knee: coordinates must be finite"),
    (lambda d: d["keyframes"][2]["depth"].update({"neck-nose": "away"}), "keyframe 40: depth flag for unknown link"),
    (lambda d: d["keyframes"][2]["depth"].update({"neck-head": "up"}), "keyframe 40, link neck-head: depth must be"),
    (lambda d: d["keyframes"][2].update(joints=[1, 2]), "keyframe 40: 'joints' and 'depth' must map"),
    (lambda d: d["keyframes"][2].update(parts=["middle"]), "keyframe 40: parts must be"),
    (lambda d: d["keyframes"][2].update(parts=7), "keyframe 40: parts must be"),
    (lambda d: d["keyframes"][2].update(probability={"neck-head": 1.5}), "keyframe 40, link neck-head: probability"),
    (lambda d: d["keyframes"][2].update(probability={"neck-nose": 0.5}), "keyframe 40: 'probability' names an unknown"),
    (lambda d: d["keyframes"][2].update(probability=[0.5]), "keyframe 40: 'probability' must map link names"),
])
def test_validation_errors_name_file_keyframe_and_joint(mutate, message):
    with pytest.raises(EngineError, match=message):
        A.from_dict(_broken(mutate), source="f.json")


def test_a_single_part_word_and_null_parts_are_accepted():
    ann = A.from_dict(_broken(lambda d: (d["keyframes"][0].update(parts="lower"),
                                         d["keyframes"][1].update(parts=None))))
    assert ann.parts[0] == ["lower"] and ann.parts[1] == ["upper", "lower"]


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(EngineError, match=r"missing\.json: annotation file not found"):
        A.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(EngineError, match=r"bad\.json: cannot read annotations"):
        A.load(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(_broken(lambda d: d["keyframes"][0]["joints"].update(elbow=[1, 2]))))
    with pytest.raises(EngineError, match=r"wrong\.json: keyframe 3: unknown joint 'elbow'"):
        A.load(wrong)


def test_save_backs_up_the_old_file_and_skips_unchanged_writes(tmp_path):
    path = tmp_path / "ann.json"
    ann = sample()
    A.save(ann, path)
    first = path.read_text()
    assert A.save(ann, path) is None                   # unchanged: no write, no backup
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ann.json"]
    ann.set_keyframe(99, np.ones((J, 2)), np.zeros(L))
    backup = A.save(ann, path)
    assert backup is not None and backup.exists() and backup.read_text() == first
    assert A.load(path).frames.tolist() == [3, 17, 40, 99]
    ann.set_keyframe(100, np.ones((J, 2)), np.zeros(L))
    second = A.save(ann, path)                          # same second: a distinct backup name
    assert second != backup and second.exists() and backup.read_text() == first
    # no temporary files are left behind
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
