"""The simulated annotator against constructed truth with known answers."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from keypose.engine import EngineError, annotate_sim as S, annotations as A
from keypose.engine.skeleton import J, JOINT_INDEX, LINK_INDEX, LINKS, default_limb_lengths

ROOT_DIR = Path(__file__).resolve().parents[2]


def make_truth(n=300, size=(640, 360), seed=5):
    """Camera-frame joints of a person 1.1x the table's size, projected with a pinhole.

    Lengths differ from the anthropometric table on purpose: the annotator must not
    leak them.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    f = 2.0 * w
    lengths = default_limb_lengths() * rng.uniform(1.0, 1.2, len(LINKS))
    dirs = rng.normal(size=(n, len(LINKS), 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    cam = np.zeros((n, J, 3))
    cam[:, JOINT_INDEX["pelvis"]] = [0.2, 0.1, 14.0]
    for i, (p, c) in enumerate(LINKS):
        cam[:, c] = cam[:, p] + lengths[i] * dirs[:, i]
    j2 = f * cam[..., :2] / cam[..., 2:3] + [w / 2, h / 2]
    visible = rng.random((n, J)) > 0.3
    feet = j2[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]] + [0.0, 5.0]
    return {"joints_cam": cam, "joints_2d": j2, "visible": visible, "feet_2d": feet,
            "width": np.int64(w), "height": np.int64(h), "fps": np.float64(30)}


@pytest.fixture(scope="module")
def truth():
    return make_truth()


def test_click_noise_has_the_asked_sigma_and_more_on_hidden_joints(truth):
    n = truth["joints_2d"].shape[0]
    ann = S.simulate(truth, range(n), sigma_px=2.0, seed=0)
    res = ann.joints - truth["joints_2d"]
    w, h = 640, 360
    inside = ((truth["joints_2d"] >= 0).all(-1) & (truth["joints_2d"][..., 0] < w)
              & (truth["joints_2d"][..., 1] < h))
    seen = truth["visible"] & inside
    # 300 frames x ~10 joints x 2 axes: the sample std is within a few percent of sigma
    assert res[seen].std() == pytest.approx(2.0, rel=0.06)
    assert res[~seen].std() == pytest.approx(2.0 * S.HIDDEN_FACTOR, rel=0.08)
    assert abs(res[seen].mean()) < 0.1


def test_noise_scales_with_the_image(truth):
    big = make_truth(size=(1280, 720))
    ann = S.simulate(big, range(300), sigma_px=2.0, hidden_factor=1.0)
    assert (ann.joints - big["joints_2d"]).std() == pytest.approx(4.0, rel=0.06)
    assert S.noise_scale(640, 360) == 2.0 and S.noise_scale(320, 180, 3.0) == pytest.approx(1.5)


def test_sigma_zero_gives_the_truth(truth):
    ann = S.simulate(truth, [4, 9], sigma_px=0.0)
    np.testing.assert_array_equal(ann.joints, truth["joints_2d"][[4, 9]])


def test_depth_flags_follow_the_truths_depth_order(truth):
    frames = [0, 5, 77]
    ann = S.simulate(truth, frames)
    cam = truth["joints_cam"][frames]
    dz = cam[:, LINKS[:, 1], 2] - cam[:, LINKS[:, 0], 2]
    assert (ann.depth == np.where(dz > 0, 1, -1)).all()
    assert (ann.depth != 0).all()          # every link gets a flag


def test_depth_flags_on_a_constructed_pose():
    cam = np.zeros((1, J, 3))
    cam[0, :, 2] = 10.0
    cam[0, JOINT_INDEX["head"], 2] = 9.8        # head toward the camera from the neck
    cam[0, JOINT_INDEX["r_wrist"], 2] = 10.3    # right hand reaching away
    flags = S.depth_flags(cam)[0]
    assert flags[LINK_INDEX["neck-head"]] == -1
    assert flags[LINK_INDEX["r_elbow-r_wrist"]] == 1
    assert flags[LINK_INDEX["l_elbow-l_wrist"]] == 1   # in-plane: "away" by convention


def test_lengths_come_from_the_table_not_the_truth(truth):
    ann = S.simulate(truth, [1])
    assert ann.limb_lengths is None
    np.testing.assert_allclose(ann.lengths(), default_limb_lengths())


def test_answers_do_not_depend_on_the_other_frames_asked(truth):
    a = S.simulate(truth, [3, 17, 40], seed=4)
    b = S.simulate(truth, [40, 3], seed=4)
    np.testing.assert_array_equal(a.joints[[0, 2]], b.joints)
    c = S.simulate(truth, [3], seed=5)
    assert not np.allclose(a.joints[0], c.joints[0])   # the seed matters
    assert a.frames.tolist() == [3, 17, 40]


def test_parts(truth):
    assert S.simulate(truth, [1, 2]).parts == [["upper", "lower"]] * 2
    assert S.simulate(truth, [1, 2], parts=["upper"]).parts == [["upper"]] * 2
    assert S.simulate(truth, [2, 1], parts=[["upper"], ["lower"]]).parts == [["upper"], ["lower"]]
    with pytest.raises(EngineError, match="parts has 1 entries for 2 frames"):
        S.simulate(truth, [1, 2], parts=[["upper"]])


def test_setup_marks_are_head_and_shoe_centres(truth):
    marks = S.setup_marks(truth, 12)
    assert marks["frame"] == 12
    sigma = S.noise_scale(640, 360)
    head = truth["joints_2d"][12, JOINT_INDEX["head"]]
    assert np.linalg.norm(np.subtract(marks["head"], head)) < 5 * sigma
    assert np.linalg.norm(np.subtract(marks["l_foot"], truth["feet_2d"][12, 0])) < 5 * sigma
    assert np.linalg.norm(np.subtract(marks["r_foot"], truth["feet_2d"][12, 1])) < 5 * sigma
    exact = S.setup_marks(truth, 12, sigma_px=0.0)
    assert exact["l_foot"] == tuple(truth["feet_2d"][12, 0]) and exact["r_foot"] == tuple(truth["feet_2d"][12, 1])


def test_bad_requests_are_clear_errors(truth):
    with pytest.raises(EngineError, match="frame 300 is outside"):
        S.simulate(truth, [0, 300])
    with pytest.raises(EngineError, match="frame -1 is outside"):
        S.setup_marks(truth, -1)
    broken = dict(truth, joints_2d=truth["joints_2d"].copy())
    broken["joints_2d"][8, JOINT_INDEX["r_knee"]] = np.nan
    with pytest.raises(EngineError, match="frame 8, joint r_knee"):
        S.simulate(broken, [8])
    with pytest.raises(EngineError, match="feet_2d"):
        S.setup_marks({k: v for k, v in truth.items() if k != "feet_2d"}, 0)
    with pytest.raises(EngineError, match="joints_cam"):
        S.simulate({k: v for k, v in truth.items() if k != "joints_cam"}, [0])


def test_the_file_round_trips_and_the_command_writes_it(truth, tmp_path):
    ann = S.simulate(truth, [3, 17, 40], setup_frame=0, video="scene")
    A.save(ann, tmp_path / "a.json")
    back = A.load(tmp_path / "a.json")
    np.testing.assert_allclose(back.joints, ann.joints, atol=5e-4)
    assert (back.depth == ann.depth).all() and back.setup == ann.setup and back.image_size == (640, 360)

    np.savez(tmp_path / "truth.npz", **truth)
    out = tmp_path / "ann.json"
    args = ["--truth", str(tmp_path / "truth.npz"), "--frames", "3,17,40", "--out", str(out), "--setup-frame", "0"]
    assert S.main(args) == 0
    cli = A.load(out)
    assert cli.frames.tolist() == [3, 17, 40] and cli.setup["frame"] == 0
    np.testing.assert_allclose(cli.joints, ann.joints, atol=5e-4)   # same seed, same answers
    assert S.main(args[:-2] + ["--sigma", "1"]) == 0                 # overwrite: old file backed up
    assert len(list(tmp_path.glob("ann.json.*.bak"))) == 1
    assert json.loads(out.read_text())["setup"] is None

    run = subprocess.run([sys.executable, "-m", "engine.annotate_sim", "--truth", str(tmp_path / "truth.npz"),
                          "--frames", "3,999", "--out", str(tmp_path / "x.json")],
                         cwd=ROOT_DIR, capture_output=True, text=True)
    assert run.returncode == 2 and "frame 999" in run.stderr and not (tmp_path / "x.json").exists()


def test_bias_is_fixed_per_run_and_scales_with_the_figure(truth):
    plain = S.simulate(truth, [5, 9], seed=3)
    biased = S.simulate(truth, [5, 9], seed=3, bias=0.02)
    shift = biased.joints - plain.joints                     # the noise is the same draw
    tall = np.ptp(truth["joints_2d"][[5, 9]][..., 1], axis=1)
    np.testing.assert_allclose(shift[0] / tall[0], shift[1] / tall[1], atol=1e-9)
    np.testing.assert_allclose(shift[0] / tall[0], S.joint_bias(3, 0.02), atol=1e-9)
    assert not np.allclose(S.joint_bias(3, 0.02), S.joint_bias(4, 0.02))


def test_doubtful_mode_sets_only_doubtful_flags_and_records_the_proposed(truth, tmp_path):
    from keypose.engine.prior import model, propose
    frames = [5, 9, 40]
    full = S.simulate(truth, frames, seed=1)
    ann = S.simulate(truth, frames, seed=1, flags="doubtful")
    np.testing.assert_array_equal(ann.joints, full.joints)
    noise = 0.02 * np.ptp(ann.joints[..., 1], axis=1)
    lengths = propose.lengths_from_clicks(ann.joints)          # the proposals' own lengths
    _, prob = propose.propose_from_clicks(model.load(), ann.joints, lengths, noise)
    for k, f in enumerate(ann.frames):
        names = set(ann.proposed[int(f)])
        doubtful = prob[k] < propose.DOUBTFUL
        assert names == {n for i, n in enumerate(LINK_INDEX) if not doubtful[i]}
        assert (ann.depth[k][doubtful] == full.depth[k][doubtful]).all()   # the person's own
        assert set(ann.probability[int(f)]) == names                       # with their probability
        assert all(ann.probability[int(f)][n] >= propose.DOUBTFUL for n in names)
    A.save(ann, tmp_path / "a.json")
    back = A.load(tmp_path / "a.json")
    assert back.proposed == ann.proposed
    doc = json.loads((tmp_path / "a.json").read_text())
    for row in doc["keyframes"]:
        del row["proposed"]                                   # an older file: every flag set
    (tmp_path / "b.json").write_text(json.dumps(doc))
    assert A.load(tmp_path / "b.json").proposed == {}


def test_unknown_flags_mode_is_an_error(truth):
    with pytest.raises(EngineError, match="doubtful"):
        S.simulate(truth, [5], flags="some")
