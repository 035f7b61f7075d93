"""The person's limb lengths from the keyframes' clicks alone (engine.prior.propose.lengths_from_clicks)."""
import numpy as np
import pytest

from keypose.engine.lift import forward_kinematics
from keypose.engine.prior.propose import lengths_from_clicks
from keypose.engine.skeleton import L, LINK_NAMES, default_limb_lengths


def _person():
    """Arms 14% shorter and legs 9% longer than the table (a rendered character's proportions)."""
    table = default_limb_lengths()
    factor = np.array([0.86 if ("shoulder-" in n or "elbow-" in n) else 1.09 if ("hip-" in n or "knee-" in n)
                       else 1.0 for n in LINK_NAMES])
    return table, table * factor


def _clicks(lengths, k, seed=0, noise_px=0.0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(k, L, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    joints = forward_kinematics(np.zeros((k, 3)), d, lengths)
    scale = rng.uniform(80, 120, k)[:, None, None]                  # px per metre, per keyframe
    return joints[..., :2] * scale + 320 + rng.normal(0, noise_px, (k, 15, 2))


@pytest.mark.parametrize("noise_px", [0.0, 1.0])
def test_thirty_keyframes_find_the_person_not_the_table(noise_px):
    table, person = _person()
    got = lengths_from_clicks(_clicks(person, 30, noise_px=noise_px))
    rel = lambda a: a / a.sum()
    # The arms and legs: the short links (hips, shoulders) project to a few pixels, where the
    # click noise leaves the estimate leaning on the table by design.
    limbs = np.array([("shoulder-" in n or "elbow-" in n or "hip-" in n or "knee-" in n) for n in LINK_NAMES])
    err_got = np.abs(np.log(rel(got) / rel(person)))[limbs]
    err_table = np.abs(np.log(rel(table) / rel(person)))[limbs]
    assert err_got.mean() < 0.5 * err_table.mean(), (err_got.mean(), err_table.mean())
    assert np.allclose(got[2], got[5]) and np.allclose(got[9], got[12])       # left = right
