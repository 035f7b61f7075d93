"""The pose prior as a residual block of the lsq refinement (engine.prior.term)."""
import numpy as np
import pytest

from keypose.engine.lift import link_directions
from keypose.engine.prior import model
from keypose.engine.prior.term import PosePriorTerm
from keypose.engine.refine import lsq, solve_lsq
from keypose.engine.refine.terms import default_terms
from keypose.engine.skeleton import J, L, default_limb_lengths
from tests.engine import motion

FPS = 25.0


@pytest.fixture(scope="module")
def prior():
    return model.load()


def _window(truth, terms):
    n = len(truth)
    lengths = default_limb_lengths()
    pose0 = truth - truth[:, 8:9]
    return lsq.Window(link_directions(truth), pose0, np.full(n, 120.0), np.zeros((n, 2)), truth[..., :2] * 120.0,
                      np.ones((n, J)), lengths, 1.0, 0.3, 2.0, 120.0, terms=terms)


def test_jacobian_matches_finite_differences(prior):
    truth = motion.smooth_motion(6, 0, FPS)
    win = _window(truth, [PosePriorTerm(prior, weight=2.0)])
    rng = np.random.default_rng(3)
    theta = rng.normal(scale=0.05, size=win.n * win.NV)
    jac = win.jacobian(theta).toarray()
    h = 1e-6
    num = np.stack([(win.residuals(theta + h * e) - win.residuals(theta - h * e)) / (2 * h)
                    for e in np.eye(theta.size)], axis=1)
    assert jac.shape == (6 * (model.D + 1), theta.size)
    np.testing.assert_allclose(jac, num, atol=1e-5 * np.abs(num).max())


def test_rows_are_the_weighted_negative_log_density(prior):
    """|r|^2 / 2 is weight x (-log p) of the best component, up to one constant."""
    truth = motion.smooth_motion(5, 1, FPS)
    win1, win3 = (_window(truth, [PosePriorTerm(prior, weight=w)]) for w in (1.0, 3.0))
    theta = np.zeros(win1.n * win1.NV)
    r1, r3 = win1.residuals(theta).reshape(5, -1), win3.residuals(theta).reshape(5, -1)
    np.testing.assert_allclose((r3 ** 2).sum(1), 3.0 * (r1 ** 2).sum(1), rtol=1e-12)
    from keypose.engine.prior.features import features
    nll = prior.neg_log_density(features(link_directions(truth)))
    spread = 0.5 * (r1 ** 2).sum(1) - nll
    assert np.ptp(spread) < 0.05 * np.ptp(nll) + 1e-6


def test_refinement_with_the_prior_keeps_poses_plausible_under_noise(prior):
    """Noisy 2D and a rough start: the prior block lowers -log p of the refined poses and
    keeps the reprojection error at the noise level."""
    truth = motion.smooth_motion(60, 4, FPS)
    rng = np.random.default_rng(5)
    x2 = truth[..., :2] * 120.0 + rng.normal(scale=4.0, size=(60, J, 2))
    start = truth + rng.normal(scale=0.03, size=truth.shape)
    from keypose.engine.lift import forward_kinematics
    start = forward_kinematics(start[:, 8], link_directions(start), default_limb_lengths())
    conf = np.ones((60, J))
    from keypose.engine.prior.features import features
    out = {}
    for name, extra in (("without", []), ("with", [PosePriorTerm(prior)])):
        joints, scale, _ = solve_lsq(start, x2, conf, default_limb_lengths(), fps=FPS, sigma_px=4.0,
                                     extra_terms=extra)
        reproj = np.linalg.norm(scale[:, None, None] * joints[..., :2] - x2, axis=-1)
        out[name] = (np.mean(prior.neg_log_density(features(link_directions(joints)))), np.median(reproj))
    assert out["with"][0] < out["without"][0]
    assert out["with"][1] < 2.0 * 4.0
