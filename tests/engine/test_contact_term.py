"""Foot contact as a residual block of the lsq refinement (engine.contact_term)."""
import numpy as np
from scipy.spatial.transform import Rotation

from keypose.engine.contact import FEET
from keypose.engine.contact_term import ContactTerm
from keypose.engine.lift import link_directions
from keypose.engine.refine import lsq, solve_lsq
from keypose.engine.skeleton import J, default_limb_lengths
from tests.engine import motion

FPS = 25.0


def _window(truth, terms):
    n = len(truth)
    pose0 = truth - truth[:, 8:9]
    return lsq.Window(link_directions(truth), pose0, np.full(n, 120.0), np.zeros((n, 2)), truth[..., :2] * 120.0,
                      np.ones((n, J)), default_limb_lengths(), 1.0, 0.3, 2.0, 120.0, terms=terms)


NORMAL = np.array([0.05, -1.0, 0.02]) / np.linalg.norm([0.05, -1.0, 0.02])


def _camera(n):
    R = Rotation.from_rotvec(np.linspace(0, 0.1, n)[:, None] * [0.2, 1.0, 0.1]).as_matrix()
    T = np.c_[np.linspace(0, 0.3, n), np.zeros(n), np.full(n, 8.0)]
    return R, T


def _term(n, contact, h):
    R, T = _camera(n)
    return ContactTerm(R, T, 0.9, NORMAL, h, contact)


def test_jacobian_matches_finite_differences():
    """Every row kind (still, plane, below the floor) against central differences."""
    truth = motion.smooth_motion(6, 0, FPS)
    contact = np.array([[1, 0], [1, 1], [1, 1], [0, 1], [1, 1], [1, 0]], bool)
    R, T = _camera(6)
    P = truth - truth[:, 8:9]
    feet_h = (T[:, None] + 0.9 * np.einsum("nji,nfj->nfi", R, P[:, list(FEET)])) @ NORMAL
    term = _term(6, contact, float(np.median(feet_h)))       # some feet below the plane, some above
    win = _window(truth, [term])
    rng = np.random.default_rng(3)
    theta = rng.normal(scale=0.05, size=win.n * win.NV)
    r = win.residuals(theta)
    n_floor = 12
    active = r[-n_floor:] != 0
    assert 0 < active.sum() < n_floor                       # both sides of the hinge are exercised
    jac = win.jacobian(theta).toarray()
    h = 1e-6
    num = np.stack([(win.residuals(theta + h * e) - win.residuals(theta - h * e)) / (2 * h)
                    for e in np.eye(theta.size)], axis=1)
    assert jac.shape == (3 * 6 + contact.sum() + n_floor, theta.size)
    np.testing.assert_allclose(jac, num, atol=1e-5 * np.abs(num).max())


def test_window_keeps_the_rows_of_its_frames():
    contact = np.array([[1, 0], [1, 1], [1, 1], [0, 1], [1, 1], [1, 0]], bool)
    term = _term(6, contact, 0.0).window(2, 5)
    assert term.contact.shape == (3, 2) and len(term.still) == 2 and len(term.plane) == 5


def test_refinement_holds_a_planted_foot_still_in_the_world():
    """A static camera and a standing figure whose 2D feet jitter: with the block, the planted
    ankles move less in the world from frame to frame, and the 2D fit stays at the noise."""
    n = 40
    truth = np.repeat(motion.smooth_motion(1, 2, FPS), n, axis=0)
    rng = np.random.default_rng(7)
    x2 = truth[..., :2] * 120.0 + rng.normal(scale=2.0, size=(n, J, 2))
    conf = np.ones((n, J))
    R = np.repeat(np.eye(3)[None], n, 0)
    T = np.zeros((n, 3))
    normal = np.array([0.0, -1.0, 0.0])
    h = float(((truth[0, list(FEET)] - truth[0, 8]) @ normal).min())
    term = ContactTerm(R, T, 1.0, normal, h, np.ones((n, 2), bool))
    speed = {}
    for name, extra in (("without", []), ("with", [term])):
        joints, scale, _ = solve_lsq(truth, x2, conf, default_limb_lengths(), fps=FPS, sigma_px=2.0, extra_terms=extra)
        feet = joints[:, list(FEET)] - joints[:, 8:9]
        speed[name] = np.linalg.norm(np.diff(feet, axis=0), axis=-1).mean()
        reproj = np.linalg.norm(scale[:, None, None] * joints[..., :2] - x2, axis=-1)
        assert np.median(reproj) < 2 * 2.0
    assert speed["with"] < 0.5 * speed["without"]
