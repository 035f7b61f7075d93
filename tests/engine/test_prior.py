"""The pose prior: readers, features, density, residual and Jacobian, proposals, bad files."""
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError
from keypose.engine.lift import forward_kinematics
from keypose.engine.prior import bvh, model
from keypose.engine.prior.features import D, directions_of, features, mirrored
from keypose.engine.prior.propose import propose_flags
from keypose.engine.skeleton import JOINT_INDEX, L, LINK_INDEX, default_limb_lengths

ROOT = Path(__file__).resolve().parents[2]

TINY_BVH = """HIERARCHY
ROOT hip
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT thigh
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT shin
    {
      OFFSET 0 -2 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -3 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333
0 0 0 0 0 0 0 0 0 0 0 0
10 0 0 90 0 0 0 0 0 0 0 0
"""


def test_bvh_reader_on_a_hand_written_file():
    names, parents, offsets, channels, motion, dt = bvh.parse_bvh(TINY_BVH)
    assert names == ["hip", "thigh", "shin"] and list(parents) == [-1, 0, 1]
    pos = bvh.global_positions(parents, offsets, channels, motion)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [1, -2, 0]], atol=1e-12)
    # Frame 2: root moved 10 along x and turned 90 degrees about z: x -> y, y -> -x.
    np.testing.assert_allclose(pos[1], [[10, 0, 0], [10, 1, 0], [12, 1, 0]], atol=1e-12)


def test_bvh_reader_names_the_source_of_bad_text():
    with pytest.raises(EngineError, match="tiny.bvh"):
        bvh.parse_bvh(TINY_BVH.replace("Frames: 2", "Frames: 3"), "tiny.bvh")


def _standing(knee_forward=True, elbow_bend=0.6):
    """A person facing +z (world, y up), knees bent; the left side at +x."""
    lengths = default_limb_lengths()
    d = np.zeros((L, 3))
    k = 1.0 if knee_forward else -1.0
    set_ = lambda name, v: d.__setitem__(LINK_INDEX[name], np.asarray(v, float) / np.linalg.norm(v))
    set_("pelvis-neck", (0, 1, 0.05))
    set_("neck-head", (0, 1, 0.1))
    for s, x in (("r", -1.0), ("l", 1.0)):
        set_(f"neck-{s}_shoulder", (x, 0, 0))
        set_(f"{s}_shoulder-{s}_elbow", (0.1 * x, -1, 0))
        set_(f"{s}_elbow-{s}_wrist", (0.1 * x, -1 + elbow_bend, elbow_bend))
        set_(f"pelvis-{s}_hip", (x, 0, 0))
        set_(f"{s}_hip-{s}_knee", (0, -1, 0.5 * k))
        set_(f"{s}_knee-{s}_ankle", (0, -1, -0.5 * k))
    return forward_kinematics(np.zeros(3), d, lengths)


@pytest.fixture(scope="module")
def prior():
    return model.load()


def test_features_ignore_rotation_and_scale():
    j = _standing()
    rot = Rotation.from_euler("xyz", [20, 130, -15], degrees=True)
    np.testing.assert_allclose(features(directions_of(rot.apply(j) * 3.0 + 5.0)),
                               features(directions_of(j)), atol=1e-12)
    assert features(directions_of(j)).shape == (D,)


def test_mirror_twice_is_identity():
    j = _standing(elbow_bend=0.3)
    np.testing.assert_allclose(mirrored(mirrored(j)), j)


def test_a_real_pose_is_likelier_than_a_knee_bent_backwards(prior):
    good = prior.pose_cost(directions_of(_standing(knee_forward=True)))
    bad = prior.pose_cost(directions_of(_standing(knee_forward=False)))
    assert good + 5.0 < bad


def test_residual_is_the_cost_and_its_jacobian_matches_differences(prior):
    d = directions_of(_standing())
    r = model.residual(prior, d)
    c = prior.components(features(d))
    d2 = directions_of(_standing(elbow_bend=0.4))
    r2 = model.residual(prior, d2, c)
    single = prior.log_norm[c] + 0.5 * D * np.log(2 * np.pi)
    if len(prior.weights) == 1:          # one Gaussian: |r|^2 / 2 is -log p exactly
        np.testing.assert_allclose(0.5 * (r ** 2).sum() + single, prior.pose_cost(d), rtol=1e-10)
    r0, jac = model.residual_jacobian(prior, d)
    np.testing.assert_allclose(r0, r)
    h = 1e-6
    for link, axis in ((3, 0), (10, 2), (0, 1)):
        dp = d.copy()
        dp[link, axis] += h
        num = (model.residual(prior, dp, c) - r) / h
        np.testing.assert_allclose(jac[:, link, axis], num, atol=1e-4 * (1 + np.abs(num).max()))
    assert np.isfinite(r2).all()


def test_proposed_flags_keep_given_ones_and_find_the_knees(prior):
    j = _standing()
    rot = Rotation.from_euler("y", 30, degrees=True)      # thighs and shins 20+ degrees out of the plane
    cam = rot.apply(j) * np.array([1.0, -1.0, -1.0])       # y down, z away
    d = directions_of(cam)
    truth = np.where(d[:, 2] >= 0, 1, -1)
    flags, prob = propose_flags(prior, d[None])
    for name in ("r_hip-r_knee", "r_knee-r_ankle", "l_hip-l_knee", "l_knee-l_ankle"):
        assert flags[0, LINK_INDEX[name]] == truth[LINK_INDEX[name]], name
    given = np.zeros((1, L), np.int8)
    given[0, 4] = -truth[4]
    flags, prob = propose_flags(prior, d[None], given)
    assert flags[0, 4] == -truth[4] and prob[0, 4] == 1.0
    assert ((prob >= 0.5) & (prob <= 1.0)).all()


@pytest.mark.parametrize("make, match", [
    (lambda p: None, "not found"),
    (lambda p: p.write_bytes(b"not a zip"), "not readable"),
    (lambda p: np.savez(p, format=np.array("something-else")), "not a pose prior"),
    (lambda p: np.savez(p, format=np.array(model.FORMAT), version=np.array(99)), "version 99"),
])
def test_bad_prior_files_name_the_file(tmp_path, make, match):
    path = tmp_path / "prior.npz"
    make(path)
    with pytest.raises(EngineError, match=match) as info:
        model.load(path)
    assert "prior.npz" in str(info.value)


def test_save_then_load_is_the_same_prior_and_the_same_bytes(prior, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    model.save(prior, a)
    model.save(model.load(a), b)
    assert a.read_bytes() == b.read_bytes()
    np.testing.assert_array_equal(model.load(a).prec_chol, prior.prec_chol)


def test_committed_prior_is_small_and_current():
    assert model.DEFAULT_PATH.stat().st_size < 10 * 2 ** 20
    assert model.load().info["chosen"] == model.load().kind


DATA = next((p / "shared" / "data" / "prior" for p in ROOT.parents
             if (p / "shared" / "data" / "prior").is_dir()), None)


@pytest.mark.slow
@pytest.mark.skipif(DATA is None, reason="../shared/data/prior is not here")
def test_rebuilding_the_prior_gives_the_committed_file(tmp_path, request):
    # Minutes of fitting: run by `make test-prior` (-m slow), not by every `make test`.
    if "slow" not in (request.config.getoption("-m") or ""):
        pytest.skip("rebuilds the prior (minutes): make test-prior")
    out = tmp_path / "prior.npz"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    subprocess.run([sys.executable, "-m", "engine.prior.build", "--data", str(DATA), "--out", str(out)],
                   cwd=ROOT, env=env, check=True, capture_output=True)
    digest = lambda p: hashlib.sha256(Path(p).read_bytes()).hexdigest()
    assert digest(out) == digest(model.DEFAULT_PATH)
