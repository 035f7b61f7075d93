"""The MAP lift of all key poses: constructed skeletons with known flags, fallbacks, reports."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError
from keypose.engine.annotate_sim import depth_flags
from keypose.engine.keypose_lift import lift_map
from keypose.engine.keypose_map import map_lift
from keypose.engine.lift import forward_kinematics, lift
from keypose.engine.metrics import pa_mpjpe
from keypose.engine.prior import model
from keypose.engine.prior.features import directions_of
from keypose.engine.skeleton import L, LINK_INDEX, default_limb_lengths

from .test_prior import _standing


def _poses(k=6, seed=0):
    """k camera-frame poses (y down, z away) of a person of table lengths: knees and elbows
    bent by different amounts, turned to different yaws."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(k):
        j = _standing(elbow_bend=rng.uniform(0.2, 0.9))
        rot = Rotation.from_euler("yx", [rng.uniform(-80, 80), rng.uniform(-15, 15)], degrees=True)
        out.append(rot.apply(j) * np.array([1.0, -1.0, -1.0]))
    return np.array(out)


def _project(cam, s=100.0, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    return s * cam[..., :2] + noise * rng.standard_normal(cam[..., :2].shape)


@pytest.mark.parametrize("with_prior", [False, True])
def test_map_lift_recovers_a_projected_skeleton(with_prior):
    cam = _poses()
    x = _project(cam)
    prior = model.load() if with_prior else None
    joints, s, lengths, check = map_lift(x, depth_flags(cam), default_limb_lengths(), 0.3, prior)
    assert np.mean(pa_mpjpe(joints, cam)) < 10.0           # mm on a 1.7 m person
    np.testing.assert_allclose(s, 100.0, rtol=0.05)
    assert check == []
    for a, b in (("r_hip-r_knee", "l_hip-l_knee"), ("r_elbow-r_wrist", "l_elbow-l_wrist")):
        assert lengths[LINK_INDEX[a]] == pytest.approx(lengths[LINK_INDEX[b]])


def test_map_lift_with_prior_beats_taylor_on_noisy_clicks():
    cam = _poses(k=8, seed=3)
    x = _project(cam, noise=2.0)
    flags = depth_flags(cam)
    taylor = np.mean(pa_mpjpe(lift(x, flags, default_limb_lengths())[0], cam))
    joints, *_ = map_lift(x, flags, default_limb_lengths(), 2.0, model.load())
    assert np.mean(pa_mpjpe(joints, cam)) < taylor


def test_a_flag_against_the_prior_is_kept_and_reported():
    cam = np.array([Rotation.from_euler("y", a, degrees=True).apply(_standing()) for a in (0, 25)])
    cam = cam * np.array([1.0, -1.0, -1.0])
    flags = depth_flags(cam)
    d = directions_of(cam)
    link = LINK_INDEX["r_knee-r_ankle"]
    wrong = flags.copy()
    rows = np.abs(d[:, link, 2]) > 0.3
    assert rows.any()
    wrong[rows, link] *= -1
    joints, _, _, check = map_lift(_project(cam), wrong, default_limb_lengths(), 0.5, model.load(),
                                   frames=np.array([10, 20]))
    got = depth_flags(joints)
    assert (got[rows, link] == wrong[rows, link]).all()      # the person's flag wins
    assert {(f, "r_knee-r_ankle") for f in np.array([10, 20])[rows]} <= set(check)


def test_missing_flag_is_an_error_naming_the_frame():
    cam = _poses(k=2)
    flags = depth_flags(cam)
    flags[1, 3] = 0
    with pytest.raises(EngineError, match="keyframe 7"):
        map_lift(_project(cam), flags, default_limb_lengths(), 1.0, None, frames=np.array([3, 7]))


def test_a_broken_prior_falls_back_to_taylor_with_a_warning(tmp_path):
    cam = _poses(k=2)
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="broken.npz"):
        joints, s, lengths, info = lift_map(_project(cam), depth_flags(cam), default_limb_lengths(),
                                            np.ones(2), np.arange(2), bad)
    assert str(info["lift_method"]) == "taylor"
    expected, _ = lift(_project(cam), depth_flags(cam), default_limb_lengths(), noise_px=np.ones(2))
    np.testing.assert_allclose(joints, expected)
