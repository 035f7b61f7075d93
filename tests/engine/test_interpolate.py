"""Slerp interpolation of key poses (section 6.1): known answers on constructed poses."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError
from keypose.engine.interpolate import (PART_LINKS, fit_similarity, interpolate, link_quaternions,
                                        minimal_rotation, prune_controls)
from keypose.engine.keyframes import KeyframeSet
from keypose.engine.lift import forward_kinematics, link_directions
from keypose.engine.results import REST_DIRECTION
from keypose.engine.skeleton import J, L, bone_lengths, default_limb_lengths


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def two_key_poses(seed=0):
    rng = np.random.default_rng(seed)  # seed: any; directions are random but not antipodal
    d0 = unit(rng.normal(size=(L, 3)))
    d1 = unit(d0 + 0.8 * unit(rng.normal(size=(L, 3))))
    lengths = default_limb_lengths()
    keys = forward_kinematics(np.zeros((2, 3)), np.stack([d0, d1]), lengths)
    return keys, lengths


def keyset(n, frames, assign, well):
    return KeyframeSet(frames=np.asarray(frames), assign=np.asarray(assign), well=np.asarray(well, bool),
                       interp=~np.asarray(well, bool), beta=1.0, cost=0.0, T=n)


def run_two_keys(n=11, s=100.0):
    keys, lengths = two_key_poses()
    well = np.zeros(n, bool)
    well[[0, n - 1]] = True
    assign = np.where(np.arange(n) < n // 2, 0, 1)
    ks = keyset(n, [0, n - 1], assign, well)
    x2 = np.empty((n, J, 2))
    x2[:] = keys[0, :, :2] * s            # any 2D: only control frames' fits matter here
    x2[n - 1] = keys[1, :, :2] * s
    est = interpolate(x2, np.ones((n, J)), {"upper": ks, "lower": ks}, np.array([0, n - 1]), keys,
                      np.array([s, s]), lengths)
    return est, keys, lengths


def test_halfway_lies_on_the_great_circle_at_constant_speed():
    est, keys, _ = run_two_keys(n=11)
    d0, d1 = link_directions(keys)
    np.testing.assert_allclose(est.directions[5], unit(d0 + d1), atol=1e-9)
    angle = lambda a, b: np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1))
    total = angle(d0, d1)
    for t in range(11):
        d = est.directions[t]
        np.testing.assert_allclose(angle(d0, d), total * t / 10, atol=1e-9)
        # On the great circle: in the plane of d0 and d1.
        np.testing.assert_allclose(np.sum(d * np.cross(d0, d1), -1), 0.0, atol=1e-9)


def test_interpolated_poses_have_exact_limb_lengths_and_hit_the_keys():
    est, keys, lengths = run_two_keys(n=11)
    np.testing.assert_allclose(bone_lengths(est.joints_3d), np.broadcast_to(lengths, (11, L)), rtol=1e-12)
    rel = est.joints_3d - est.joints_3d[:, [8]]
    np.testing.assert_allclose(rel[0], keys[0], atol=1e-12)
    np.testing.assert_allclose(rel[10], keys[1], atol=1e-12)


def test_ends_are_held():
    keys, lengths = two_key_poses(1)
    n = 12
    well = np.zeros(n, bool)
    well[[3, 8]] = True
    ks = keyset(n, [3, 8], np.where(np.arange(n) < 6, 0, 1), well)
    x2 = np.repeat(keys[:1, :, :2] * 50.0, n, axis=0)
    est = interpolate(x2, np.ones((n, J)), {"upper": ks, "lower": ks}, np.array([3, 8]), keys,
                      np.array([50.0, 50.0]), lengths)
    d = link_directions(keys)
    np.testing.assert_allclose(est.directions[:4], np.broadcast_to(d[0], (4, L, 3)), atol=1e-12)
    np.testing.assert_allclose(est.directions[8:], np.broadcast_to(d[1], (4, L, 3)), atol=1e-12)


def test_upper_and_lower_links_follow_their_own_sets():
    keys, lengths = two_key_poses(2)
    n = 11
    upper = keyset(n, [0, 10], np.where(np.arange(n) < 5, 0, 1), np.isin(np.arange(n), [0, 10]))
    lower = keyset(n, [0], np.zeros(n, int), np.isin(np.arange(n), [0]))
    x2 = np.repeat(keys[:1, :, :2] * 80.0, n, axis=0)
    est = interpolate(x2, np.ones((n, J)), {"upper": upper, "lower": lower}, np.array([0, 10]), keys,
                      np.array([80.0, 80.0]), lengths)
    d = link_directions(keys)
    lo, up = PART_LINKS["lower"], PART_LINKS["upper"]
    np.testing.assert_allclose(est.directions[:, lo], np.broadcast_to(d[0, lo], (n, len(lo), 3)), atol=1e-12)
    np.testing.assert_allclose(est.directions[10, up], d[1, up], atol=1e-12)


def test_prune_keeps_best_of_run_and_respects_T():
    n, T = 30, 6
    well = np.ones(n, bool)
    assign = np.zeros(n, int)
    assign[20:] = 1                               # two runs: 0..19 and 20..29
    fit = np.abs(np.arange(n) - 7.0)              # best of run 1 is frame 7
    fit[20:] = np.abs(np.arange(20, 30) - 26.0)   # best of run 2 is frame 26
    ctrl = prune_controls(well, assign, fit, T)
    frames = np.flatnonzero(ctrl)
    assert ctrl[7] and ctrl[26]
    assert np.diff(frames).max() <= T
    assert ctrl[0] and ctrl[n - 1]                # ends are never removed
    assert len(frames) < n                        # runs were thinned
    # Nothing more could go: removing any remaining non-best frame opens a gap > T.
    for i in range(1, len(frames) - 1):
        if frames[i] not in (7, 26):
            assert frames[i + 1] - frames[i - 1] > T


def test_prune_outside_runs_keeps_everything():
    well = np.array([1, 0, 1, 0, 1], bool)
    assign = np.array([0, 0, 0, 0, 0])
    ctrl = prune_controls(well, assign, np.zeros(5), T=10)
    np.testing.assert_array_equal(ctrl, well)     # isolated frames are runs of one


def test_link_quaternions_rotate_rest_onto_links_and_stay_continuous():
    rng = np.random.default_rng(4)
    n = 40
    d = np.cumsum(0.1 * rng.normal(size=(n, L, 3)), axis=0) + rng.normal(size=(1, L, 3))
    d[:, 9:] = [0.0, 1.0, 0.0]                    # legs straight down: antipodal to rest
    joints = forward_kinematics(np.zeros((n, 3)), unit(d), default_limb_lengths())
    q = link_quaternions(joints)
    assert q.shape == (n, L, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    rot = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    np.testing.assert_allclose(rot.apply(REST_DIRECTION).reshape(n, L, 3), link_directions(joints), atol=1e-9)
    assert (np.sum(q[1:] * q[:-1], axis=-1) > 0).all()


def test_minimal_rotation_handles_opposite_vectors():
    a = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    r = minimal_rotation(a, b)
    np.testing.assert_allclose(r.apply(a), b, atol=1e-12)
    np.testing.assert_allclose(r.magnitude(), [np.pi, np.pi / 2], atol=1e-12)


def test_similarity_fit_recovers_a_known_transform_despite_an_outlier():
    rng = np.random.default_rng(8)
    src = rng.normal(size=(3, J, 2)) * 50
    a_true = np.array([1.5 * np.exp(0.3j), 0.7, 1.0 * np.exp(-1j)])
    b_true = np.array([10 + 5j, -3j, 100.0])
    z = a_true[:, None] * (src[..., 0] + 1j * src[..., 1]) + b_true[:, None]
    dst = np.stack([z.real, z.imag], -1)
    dst[0, 3] += 400.0                              # one gross outlier
    w = np.ones((3, J))
    w[1, :13] = 0.0                                 # frame 1: two points left
    a, b, resid, ok = fit_similarity(src, dst, w)
    assert ok.all()
    np.testing.assert_allclose(a, a_true, rtol=1e-3)
    np.testing.assert_allclose(b, b_true, atol=0.5)
    assert np.isnan(resid[1, :13]).all()


def test_keyframe_without_key_pose_is_an_error():
    keys, lengths = two_key_poses()
    n = 11
    ks = keyset(n, [0, 7], np.where(np.arange(n) < 5, 0, 1), np.isin(np.arange(n), [0, 7]))
    x2 = np.repeat(keys[:1, :, :2] * 50.0, n, axis=0)
    with pytest.raises(EngineError, match="keyframe 7 has no annotation"):
        interpolate(x2, np.ones((n, J)), {"upper": ks, "lower": ks}, np.array([0, 10]), keys,
                    np.array([50.0, 50.0]), lengths)
