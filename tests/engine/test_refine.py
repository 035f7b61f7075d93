"""Refinement (section 6.2) and outlier handling (section 7) on constructed motion."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError
from keypose.engine.lift import forward_kinematics, link_directions
from keypose.engine.refine import detect_jumps, refine, smoothness_weight, solve_lsq, solve_paper
from keypose.engine.skeleton import J, L, bone_lengths, default_limb_lengths
from tests.engine import motion

FPS = 25.0


def smooth_motion(n, seed=0):
    """A known smooth 3D motion: every link swings about a standing pose (< 1 Hz)."""
    return motion.smooth_motion(n, seed, FPS)


def perturbed(truth, amount, seed=1):
    """A valid skeleton near the truth: every link direction rotated by a smooth small offset."""
    rng = np.random.default_rng(seed)
    n = len(truth)
    rv = amount * np.sin(np.arange(n)[:, None, None] / 9.0 + rng.uniform(0, 6, (1, L, 3)))
    d = Rotation.from_rotvec(rv.reshape(-1, 3)).apply(link_directions(truth).reshape(-1, 3)).reshape(n, L, 3)
    return forward_kinematics(truth[:, 8], d, default_limb_lengths())


def project(joints, s=120.0):
    return joints[..., :2] * s


@pytest.mark.parametrize("solver", ["paper", "lsq"])
def test_refinement_never_changes_a_limb_length(solver):
    truth = smooth_motion(60)
    rng = np.random.default_rng(2)
    x2 = project(truth) + rng.normal(scale=2.0, size=(60, J, 2))
    x2[10, 4] += 300.0                               # a gross outlier
    conf = np.ones((60, J))
    conf[20:25] = 0.0                                # and missing frames
    out = refine(perturbed(truth, 0.2), x2, conf, default_limb_lengths(), solver=solver, fps=FPS)
    np.testing.assert_allclose(bone_lengths(out["joints_3d"]), np.broadcast_to(default_limb_lengths(), (60, L)),
                               rtol=1e-9)
    assert np.isfinite(out["joints_3d"]).all() and np.isfinite(out["scale"]).all()


def reprojection_px(joints, scale, x2):
    return np.linalg.norm(scale[:, None, None] * joints[..., :2] - x2, axis=-1)


def test_lsq_fits_exact_projections_from_a_perturbed_start():
    truth = smooth_motion(80)
    x2 = project(truth)
    start = perturbed(truth, 0.15)
    joints, scale, _ = solve_lsq(start, x2, np.ones((80, J)), default_limb_lengths(), fps=FPS,
                                 prior_weight=0.0, sigma_px=0.5)
    before = np.median(reprojection_px(start, np.full(80, 120.0), x2))
    after = reprojection_px(joints, scale, x2)
    assert np.median(after) < 0.1 * before
    assert np.median(after) < 1.0                    # pixels, on a ~200 px figure
    np.testing.assert_allclose(np.median(scale), 120.0, rtol=0.02)


def test_paper_solver_reduces_the_reprojection_error():
    truth = smooth_motion(80)
    x2 = project(truth)
    start = perturbed(truth, 0.15)
    joints, scale, iters = solve_paper(start, x2, np.ones((80, J)), default_limb_lengths(), fps=FPS)
    before = np.median(reprojection_px(start, np.full(80, 120.0), x2))
    assert np.median(reprojection_px(joints, scale, x2)) < 0.5 * before
    assert iters >= 1


def test_jumps_are_detected_and_clean_joints_kept():
    truth = smooth_motion(120)
    rng = np.random.default_rng(3)
    x2 = project(truth) + rng.normal(scale=1.0, size=(120, J, 2))
    bad = [(10, 4), (11, 4), (50, 0), (90, 13)]
    for f, j in bad:
        x2[f, j] += rng.choice([-1, 1], 2) * 80.0
    flagged = detect_jumps(x2, np.ones((120, J)), FPS, sigma_px=1.0)
    for f, j in bad:
        assert flagged[f, j]
    assert flagged.sum() <= len(bad) + 3             # a handful of false alarms at most


def test_outlier_frames_follow_their_neighbours():
    truth = smooth_motion(60)
    rng = np.random.default_rng(4)
    x2 = project(truth) + rng.normal(scale=1.0, size=(60, J, 2))
    clean = refine(perturbed(truth, 0.1), x2, np.ones((60, J)), default_limb_lengths(), fps=FPS)
    x2[30] = rng.uniform(-300, 300, size=(J, 2))    # a whole frame of garbage
    dirty = refine(perturbed(truth, 0.1), x2, np.ones((60, J)), default_limb_lengths(), fps=FPS)
    assert dirty["outlier"][30].all()
    err = lambda out: np.linalg.norm(out["joints_3d"][30] - out["joints_3d"][30, 8] - (truth[30] - truth[30, 8]), axis=-1).mean()
    assert err(dirty) < 2.0 * err(clean) + 0.02      # metres: the garbage frame is not followed


def test_smoothness_weight_grows_with_frame_rate():
    assert smoothness_weight(50.0) > smoothness_weight(25.0) > smoothness_weight(12.5)
    # At the Nyquist limit the cut-off is clamped and the weight is the smallest possible.
    np.testing.assert_allclose(smoothness_weight(10.0), 0.25)


def test_bad_solver_and_shapes():
    truth = smooth_motion(10)
    with pytest.raises(EngineError, match="unknown solver"):
        refine(truth, project(truth), np.ones((10, J)), default_limb_lengths(), solver="magic")
    with pytest.raises(EngineError, match="2D joints have shape"):
        refine(truth, project(truth)[:5], np.ones((10, J)), default_limb_lengths())
    with pytest.raises(EngineError, match="no frame has two or more 2D joints"):
        refine(truth, project(truth), np.zeros((10, J)), default_limb_lengths())
