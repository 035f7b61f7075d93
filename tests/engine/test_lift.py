"""Taylor lifting: known poses, exact orthographic projections, bad input."""
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.lift import forward_kinematics, lift, link_directions
from keypose.engine.skeleton import L, LINKS, LINK_NAMES, bone_lengths, default_limb_lengths


def random_poses(rng, k, lengths):
    """Known 3D poses: random unit link directions from a random pelvis position."""
    d = rng.normal(size=(k, L, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    root = rng.normal(size=(k, 3))
    return forward_kinematics(root, d, lengths)


def project(poses, s, shift):
    return poses[..., :2] * s[:, None, None] + shift[:, None, :]


def flags_of(poses):
    dz = poses[:, LINKS[:, 1], 2] - poses[:, LINKS[:, 0], 2]
    return np.where(dz >= 0, 1, -1).astype(np.int8)


def test_exact_projection_recovers_pose_up_to_scale_and_depth_offset():
    rng = np.random.default_rng(3)  # seed: any; poses are random
    lengths = default_limb_lengths()
    truth = random_poses(rng, 20, lengths)
    # One link of every pose lies exactly in the image plane, so Taylor's s = s_min is the
    # true scale (the family of solutions has a unique member with margin 1).
    truth[:, LINKS[0, 1], 2] = truth[:, LINKS[0, 0], 2]
    d = link_directions(truth)
    d[:, 0, 2] = 0.0
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d[:, 1:, :2] *= 0.8  # every other link tilted out of the plane by a known amount
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    truth = forward_kinematics(truth[:, 8], d, lengths)
    s_true = rng.uniform(50, 300, size=20)
    x2 = project(truth, s_true, rng.uniform(0, 600, size=(20, 2)))
    got, s = lift(x2, flags_of(truth), lengths)
    np.testing.assert_allclose(s, s_true, rtol=1e-9)
    # Up to an image-plane translation (pixel origin) and a depth offset: compare relative.
    rel = lambda p: p - p[:, [8]]
    # sqrt near a zero radicand amplifies rounding, hence 1e-6 (in units of ~0.3 m links).
    np.testing.assert_allclose(rel(got), rel(truth), atol=1e-6)
    np.testing.assert_allclose(got[:, 8, 2], 0.0)
    np.testing.assert_allclose(bone_lengths(got), np.broadcast_to(lengths, (20, L)), rtol=1e-9)


def test_wrong_flag_mirrors_that_link_only():
    rng = np.random.default_rng(5)
    lengths = default_limb_lengths()
    truth = random_poses(rng, 1, lengths)
    flags = flags_of(truth)
    i = LINK_NAMES.index("r_elbow-r_wrist")
    flags[0, i] *= -1
    got, s = lift(project(truth, np.array([100.0]), np.zeros((1, 2))), flags, lengths)
    dz_true = truth[0, LINKS[:, 1], 2] - truth[0, LINKS[:, 0], 2]
    dz_got = got[0, LINKS[:, 1], 2] - got[0, LINKS[:, 0], 2]
    assert np.sign(dz_got[i]) == -np.sign(dz_true[i])
    others = (np.arange(L) != i) & (np.abs(dz_got) > 1e-9)  # the in-plane link has no sign
    assert np.all(np.sign(dz_got[others]) == np.sign(dz_true[others]))


def test_margin_shrinks_and_keeps_lengths():
    rng = np.random.default_rng(7)
    lengths = default_limb_lengths()
    truth = random_poses(rng, 4, lengths)
    x2 = project(truth, np.full(4, 120.0), np.zeros((4, 2)))
    a, s1 = lift(x2, flags_of(truth), lengths)
    b, s2 = lift(x2, flags_of(truth), lengths, margin=1.1)
    np.testing.assert_allclose(s2, 1.1 * s1)
    np.testing.assert_allclose(bone_lengths(b), np.broadcast_to(lengths, (4, L)), rtol=1e-9)
    # Every link is at least as far out of the image plane as with margin 1.
    dz = lambda p: np.abs(p[:, LINKS[:, 1], 2] - p[:, LINKS[:, 0], 2])
    assert np.all(dz(b) >= dz(a) - 1e-12)


def _one_pose():
    rng = np.random.default_rng(11)
    lengths = default_limb_lengths()
    truth = random_poses(rng, 2, lengths)
    return project(truth, np.full(2, 100.0), np.zeros((2, 2))), flags_of(truth), lengths


def test_missing_joint_names_frame_and_joint():
    x2, flags, lengths = _one_pose()
    x2[1, 4] = np.nan
    with pytest.raises(EngineError, match=r"keyframe 42: joint r_wrist"):
        lift(x2, flags, lengths, frames=[7, 42])


def test_missing_flag_names_frame_and_link():
    x2, flags, lengths = _one_pose()
    flags[0, LINK_NAMES.index("l_knee-l_ankle")] = 0
    with pytest.raises(EngineError, match=r"keyframe 7: link l_knee-l_ankle"):
        lift(x2, flags, lengths, frames=[7, 42])


@pytest.mark.parametrize("bad", [0.0, -0.3, np.nan])
def test_bad_lengths_name_the_link(bad):
    x2, flags, lengths = _one_pose()
    lengths[LINK_NAMES.index("neck-head")] = bad
    with pytest.raises(EngineError, match="neck-head"):
        lift(x2, flags, lengths)


def test_no_scale_exists_when_all_joints_coincide():
    x2, flags, lengths = _one_pose()
    x2[1] = 5.0
    with pytest.raises(EngineError, match="keyframe 42: all joints coincide"):
        lift(x2, flags, lengths, frames=[7, 42])


def test_margin_below_one_rejected():
    x2, flags, lengths = _one_pose()
    with pytest.raises(EngineError, match="margin"):
        lift(x2, flags, lengths, margin=0.9)


def test_sequence_scale_recovers_the_camera_scale():
    from keypose.engine.lift import sequence_scale
    rng = np.random.default_rng(13)
    lengths = default_limb_lengths()
    n = 40
    d = rng.normal(size=(n, L, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d[:, 9, 2] = 0.0                                   # every frame: one thigh in the image plane
    d[:, 9] /= np.linalg.norm(d[:, 9], axis=-1, keepdims=True)
    d[:, np.arange(L) != 9, :2] *= 0.7                 # the others tilted out of it
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    poses = forward_kinematics(np.zeros((n, 3)), d, lengths)
    s_true = np.linspace(100.0, 130.0, n)              # the person walks towards the camera
    x2 = project(poses, s_true, np.zeros((n, 2)))
    conf = np.ones((n, 15))
    conf[5] = 0.0                                      # a frame without 2D is interpolated
    s = sequence_scale(x2, conf, lengths, noise_px=0.0, window=5)
    np.testing.assert_allclose(s, s_true, rtol=0.01)
    with pytest.raises(EngineError, match="no frame has a link"):
        sequence_scale(x2, np.zeros((n, 15)), lengths, noise_px=0.0, window=5)


def _relative_error(got, truth):
    rel = lambda p: p - p[:, [8]]
    return np.linalg.norm(rel(got) - rel(truth), axis=-1).mean()


def test_noisy_lift_tends_to_taylor_as_the_noise_vanishes():
    rng = np.random.default_rng(17)
    lengths = default_limb_lengths()
    truth = random_poses(rng, 6, lengths)
    x2 = project(truth, np.full(6, 150.0), np.zeros((6, 2)))
    exact, s_exact = lift(x2, flags_of(truth), lengths)
    errors = []
    for noise_px in (3.0, 0.3):
        got, s = lift(x2, flags_of(truth), lengths, noise_px=noise_px)
        errors.append(_relative_error(got, exact))
        np.testing.assert_allclose(bone_lengths(got), np.broadcast_to(lengths, (6, L)), rtol=1e-9)
    # The scale grid's step (0.5%) bounds how close the maximum-likelihood scale gets; the
    # posterior mean of a flat link's depth is ~sqrt(noise / projected length) of its length.
    np.testing.assert_allclose(s, s_exact, rtol=0.01)
    assert errors[1] < 0.5 * errors[0]
    assert errors[1] < 0.03 * lengths.mean()


@pytest.mark.parametrize("noise_px", [1.0, 2.0, 4.0])
def test_noisy_lift_beats_taylors_rule_on_noisy_clicks(noise_px):
    """Poses drawn from the prior the lift assumes (uniform link directions), clicked with
    Gaussian noise: the Bayesian lift's joints are closer to the truth than Taylor's exact
    rule and than its noise-discounted bound, and its scale is nearer the true one."""
    rng = np.random.default_rng(19)
    lengths = default_limb_lengths()
    k, s_true = 100, 90.0                      # a 1.7 m person ~150 px tall
    truth = random_poses(rng, k, lengths)
    x2 = project(truth, np.full(k, s_true), np.zeros((k, 2)))
    x2 = x2 + rng.normal(scale=noise_px, size=x2.shape)
    flags = flags_of(truth)
    taylor, s_taylor = lift(x2, flags, lengths)
    bayes, s_bayes = lift(x2, flags, lengths, noise_px=noise_px)
    e_taylor, e_bayes = _relative_error(taylor, truth), _relative_error(bayes, truth)
    assert e_bayes < 0.8 * e_taylor, (e_bayes, e_taylor)
    assert np.median(np.abs(np.log(s_bayes / s_true))) < np.median(np.abs(np.log(s_taylor / s_true)))
    np.testing.assert_allclose(bone_lengths(bayes), np.broadcast_to(lengths, (k, L)), rtol=1e-9)
