"""Keyframes the person annotated are kept: a new selection adds only the frames still needed,
and ``use="annotated"`` takes exactly the annotated frames."""
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.keyframe_choice import choose_keyframes
from keypose.engine.keyframes import select_keyframes

N = 120


def motion_matrix(n=N):
    """A person moving at varying speed: distance grows with the pose path length between frames."""
    path = np.cumsum(0.5 + np.sin(np.arange(n) / 9.0) ** 2)
    return np.abs(path[:, None] - path[None, :]) / path[-1]


@pytest.fixture
def mats():
    M = motion_matrix()
    return {"upper": M, "lower": M ** 1.2}


def betas(b=0.02):
    return {"upper": b, "lower": b}


@pytest.mark.parametrize("shared", [False, True])
def test_a_selection_with_its_own_frames_annotated_is_unchanged(mats, shared):
    ok = np.ones(N, bool)
    first, _ = choose_keyframes(mats, mats, 0.95, 10, betas(), ok, shared=shared)
    again, w = choose_keyframes(mats, mats, 0.95, 10, betas(), ok, shared=shared, annotated=first["upper"].frames)
    assert w == []
    for p in mats:
        np.testing.assert_array_equal(again[p].frames, first[p].frames)
        np.testing.assert_array_equal(again[p].assign, first[p].assign)


@pytest.mark.parametrize("shared", [False, True])
def test_another_selection_keeps_the_annotated_frames_and_adds_only_what_is_needed(mats, shared):
    ok = np.ones(N, bool)
    old, _ = choose_keyframes(mats, mats, 0.95, 10, betas(0.05), ok, shared=shared)
    annotated = old["upper"].frames
    # A stricter beta asks for more keyframes; the annotated ones stay and fewer are new.
    fresh, _ = choose_keyframes(mats, mats, 0.95, 10, betas(0.005), ok, shared=shared)
    kept, _ = choose_keyframes(mats, mats, 0.95, 10, betas(0.005), ok, shared=shared, annotated=annotated)
    for p in mats:
        assert np.isin(annotated, kept[p].frames).all()
        new = np.setdiff1d(kept[p].frames, annotated)
        assert 0 < new.size < len(fresh[p].frames)
        assert kept[p].covered.sum() >= np.ceil(0.95 * N - 1e-9)


def test_only_the_annotated_frames(mats):
    ok = np.ones(N, bool)
    ks, w = choose_keyframes(mats, mats, 0.95, 10, betas(), ok, annotated=[5, 60, 100], use="annotated")
    for p in mats:
        assert ks[p].frames.tolist() == [5, 60, 100]
        # each frame goes to its closest annotated frame by C
        expect = np.argmin(mats[p][[5, 60, 100]], axis=0)
        np.testing.assert_array_equal(ks[p].assign, expect)
    assert any("3 annotated keyframes represent" in m for m in w)  # three cannot cover 95 %


def test_flagged_or_outside_annotated_frames_are_named_and_left_out(mats):
    ok = np.ones(N, bool)
    ok[40:50] = False
    ks, w = choose_keyframes(mats, mats, 0.95, 10, betas(), ok, annotated=[3, 45, 500])
    assert any("45" in m and "flagged" in m for m in w)
    assert any("500" in m and "outside" in m for m in w)
    for p in mats:
        assert 3 in ks[p].frames and 45 not in ks[p].frames
    with pytest.raises(EngineError, match="no annotated"):
        choose_keyframes(mats, mats, 0.95, 10, betas(), ok, annotated=[45], use="annotated")
    with pytest.raises(EngineError, match="keyframes must be one of"):
        choose_keyframes(mats, mats, 0.95, 10, betas(), ok, use="some")


def test_seed_in_select_keyframes_is_checked():
    M = motion_matrix()
    valid = np.ones(N, bool)
    valid[7] = False
    with pytest.raises(EngineError, match="seed keyframe 7 is flagged"):
        select_keyframes(M, beta=0.02, valid=valid, seed=[7])
    assert 11 in select_keyframes(M, beta=0.02, seed=[11]).frames
