"""Extra quaternion keys: Blender's per-channel interpolation checked against scipy's Slerp."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from keypose.engine.slerp_keys import angle_deg, channel_interp, slerp_keys


def _worst(times, quats, out_t, out_q):
    frames = np.arange(times[0], times[-1] + 1)
    want = Slerp(times, Rotation.from_quat(quats, scalar_first=True))(frames).as_quat(scalar_first=True)
    return angle_deg(channel_interp(out_t, out_q, frames), want).max()


@pytest.mark.parametrize("angle_deg_apart, gap", [(109.0, 40), (60.0, 25), (20.0, 10), (170.0, 60), (5.0, 3)])
def test_within_tolerance_of_slerp_with_the_fewest_even_keys(angle_deg_apart, gap):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q = Rotation.from_rotvec(np.outer([0.0, np.radians(angle_deg_apart)], axis)).as_quat(scalar_first=True)
    t = np.array([0.0, float(gap)])
    before = _worst(t, q, t, q)
    out_t, out_q = slerp_keys(t, q, tol_deg=0.1)
    assert _worst(t, q, out_t, out_q) <= 0.1
    assert out_t[0] == 0 and out_t[-1] == gap and np.all(np.diff(out_t) > 0)
    assert np.allclose(out_t, np.round(out_t))                  # whole frames
    if before <= 0.1:
        assert len(out_t) == 2                                  # nothing added where nlerp is close enough
    else:
        # One key fewer, evenly placed, is not enough: the count is the fewest of its kind.
        m = len(out_t) - 3
        fewer = np.unique(np.round(np.linspace(0, gap, m + 2)))
        fq = Slerp(t, Rotation.from_quat(q, scalar_first=True))(fewer).as_quat(scalar_first=True)
        fq *= np.sign(fq @ fq[0])[:, None]
        assert _worst(t, q, fewer, fq) > 0.1


def test_the_issue_figure_is_reproduced_and_fixed():
    """Key poses 109 degrees apart: nlerp is 1.5-1.7 degrees off (the issue measured 1.53 on a clip), 0.1 after."""
    q = Rotation.from_rotvec([[0, 0, 0], [np.radians(109.0), 0, 0]]).as_quat(scalar_first=True)
    t = np.array([0.0, 30.0])
    assert 1.5 < _worst(t, q, t, q) < 1.7
    out_t, out_q = slerp_keys(t, q)
    assert _worst(t, q, out_t, out_q) <= 0.1


def test_many_key_poses_keep_originals_and_hemisphere():
    rng = np.random.default_rng(3)   # fixed seed: arbitrary key poses
    q = Rotation.random(12, random_state=rng).as_quat(scalar_first=True)
    t = np.cumsum(rng.integers(1, 30, size=12)).astype(float)
    out_t, out_q = slerp_keys(t, q)
    assert set(t) <= set(out_t)
    assert np.all(np.sum(out_q[1:] * out_q[:-1], axis=1) >= 0)
    idx = np.searchsorted(out_t, t)
    assert np.allclose(angle_deg(out_q[idx], q), 0.0, atol=1e-6)
    assert _worst(t, q, out_t, out_q) <= 0.1


@pytest.mark.parametrize("seed, spread", [(4, 0.05), (5, 0.3), (6, 1.5)])
def test_the_closed_form_shortcut_changes_no_key(seed, spread, monkeypatch):
    """Segments the closed form lets through get exactly what the search gives them."""
    from keypose.engine import slerp_keys as sk
    rng = np.random.default_rng(seed)   # fixed seed: a random walk of key poses, near and far apart
    steps = Rotation.from_rotvec(rng.normal(scale=spread, size=(60, 3)))
    rots = [Rotation.identity()]
    for r in steps:
        rots.append(r * rots[-1])
    q = np.array([r.as_quat(scalar_first=True) for r in rots])
    for i in range(1, len(q)):                       # neighbours in one hemisphere, as documented
        q[i] *= np.sign(q[i] @ q[i - 1]) or 1.0
    t = np.cumsum(rng.integers(1, 12, size=len(q))).astype(float)
    fast_t, fast_q = sk.slerp_keys(t, q)
    monkeypatch.setattr(sk, "_close_enough", lambda times, quats, tol: np.zeros(len(times) - 1, bool))
    slow_t, slow_q = sk.slerp_keys(t, q)
    assert np.array_equal(fast_t, slow_t) and np.array_equal(fast_q, slow_q)
    assert _worst(t, q, fast_t, fast_q) <= 0.1
