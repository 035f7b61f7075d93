import numpy as np
import pytest

from keypose.engine import skeleton as sk


def test_tree_is_rooted_at_pelvis_and_parents_first():
    assert sk.J == 15 and sk.L == 14
    seen = {sk.ROOT}
    for parent, child in sk.LINKS:
        assert parent in seen, "a link's parent must come before it"
        seen.add(child)
    assert seen == set(range(sk.J))


def test_upper_and_lower_partition_the_joints():
    assert sorted(np.r_[sk.UPPER_BODY, sk.LOWER_BODY]) == list(range(sk.J))


def test_default_lengths_are_symmetric_and_sum_to_plausible_height():
    lengths = sk.default_limb_lengths(1.0)
    for left, right in sk.SYMMETRIC_LINKS:
        assert lengths[left] == lengths[right]
    # ankle to head centre through the chain is most of the standing height
    chain = [sk.LINK_INDEX[n] for n in ("r_knee-r_ankle", "r_hip-r_knee", "pelvis-neck", "neck-head")]
    assert 0.85 < lengths[chain].sum() < 0.95


def test_symmetrise_averages_pairs():
    lengths = np.arange(1, sk.L + 1, dtype=float)
    out = sk.symmetrise_lengths(lengths)
    for left, right in sk.SYMMETRIC_LINKS:
        assert out[left] == out[right] == pytest.approx(0.5 * (left + right + 2))
