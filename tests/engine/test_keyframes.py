"""Keyframe selection (paper section 4.3) on hand-made distance matrices with known answers."""
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.keyframes import (assign_keyframes, choose_beta, from_arrays, pool_keyframes, scaled_T,
                                      select_keyframes, select_shared_keyframes)


def block_matrix(labels):
    """D = 0 between frames of the same pose label, 1 otherwise."""
    labels = np.asarray(labels)
    return (labels[:, None] != labels[None, :]).astype(np.float32)


def naive_cost(W):
    """Equation (2) written out frame by frame, virtual well-represented frames at -1 and N."""
    n = len(W)
    total = 0
    for i in range(n):
        before = [f for f in range(n) if W[f] and f < i] or [-1]
        after = [f for f in range(n) if W[f] and f > i] or [n]
        total += (i - max(before)) + (min(after) - i)
    return total


def naive_interp(W, T):
    n = len(W)
    out = np.zeros(n, bool)
    for i in range(n):
        if W[i]:
            continue
        before = [f for f in range(i) if W[f]]
        after = [f for f in range(i + 1, n) if W[f]]
        out[i] = bool(before and after and min(after) - max(before) < T)
    return out


def test_block_structure_picks_most_frequent_poses_first():
    # Poses A (30 frames), B (20), C (10) in repeated blocks.
    labels = ["A"] * 10 + ["B"] * 10 + ["A"] * 10 + ["C"] * 10 + ["B"] * 10 + ["A"] * 10
    D = block_matrix(labels)
    ks = select_keyframes(D, alpha=0.95, T=3, beta=0.5)
    # A first (covers half), then B, then C; each the first frame of its pose (ties -> lowest).
    assert list(ks.order) == [0, 10, 30]
    assert list(ks.frames) == [0, 10, 30]
    expected_assign = np.array([{"A": 0, "B": 1, "C": 2}[c] for c in labels])
    np.testing.assert_array_equal(ks.assign, expected_assign)
    assert ks.well.all() and not ks.interp.any()
    assert ks.cost == naive_cost(ks.well)


def test_alpha_stops_early_and_interpolation_counts():
    # Pose A everywhere except two short excursions: 3 frames (< T) and 12 frames (>= T).
    labels = np.array(["A"] * 100, dtype=object)
    labels[20:23] = "B"
    labels[60:72] = "C"
    D = block_matrix(labels)
    ks = select_keyframes(D, alpha=0.85, T=10, beta=0.5)
    # One keyframe: A covers 85 frames, and the 3-frame excursion is interpolatable: 88 >= 85.
    assert list(ks.frames) == [0]
    assert ks.interp.sum() == 3 and ks.interp[20:23].all()
    assert not ks.well[60:72].any() and not ks.interp[60:72].any()
    ks2 = select_keyframes(D, alpha=0.95, T=10, beta=0.5)
    assert list(ks2.frames) == [0, 60]


def test_greedy_matches_brute_force_on_random_matrix():
    rng = np.random.default_rng(3)  # any seed: the brute force is the truth
    n, T, beta = 40, 4, 0.25
    # Poses on a random 1-D walk: nearby frames similar, with revisits.
    pose = np.cumsum(rng.normal(0, 0.15, n))
    D = np.abs(pose[:, None] - pose[None, :]).astype(np.float32)
    ks = select_keyframes(D, alpha=0.9, T=T, beta=beta)
    W = np.zeros(n, bool)
    chosen = []
    while (W | naive_interp(W, T)).sum() < np.ceil(0.9 * n):
        costs = {}
        for k in range(n):
            if k in chosen:
                continue
            Wk = W | (D[k] < beta)
            Wk[k] = True
            costs[k] = naive_cost(Wk)
        k = min(costs, key=lambda c: (costs[c], c))
        chosen.append(k)
        W |= D[k] < beta
        W[k] = True
    assert list(ks.order) == chosen
    np.testing.assert_array_equal(ks.well, W)
    np.testing.assert_array_equal(ks.interp, naive_interp(W, T))
    assert ks.cost == naive_cost(W)
    # Every frame of W is within beta of its assigned keyframe (the closest one).
    d_assigned = D[ks.frames[ks.assign], np.arange(n)]
    assert (d_assigned[ks.well] < beta).all()
    np.testing.assert_allclose(d_assigned, D[ks.frames].min(axis=0))


def test_beta_rule_on_constant_speed_motion():
    # Pose moves 0.3 per frame: frames 1/25 s apart differ by 0.3 (25 fps) or 0.6 (50 fps).
    i = np.arange(50, dtype=float)
    C = np.abs(0.3 * (i[:, None] - i[None, :]))
    assert choose_beta(C, fps=25) == pytest.approx(0.3)
    assert choose_beta(C, fps=30) == pytest.approx(0.3)
    assert choose_beta(C, fps=50) == pytest.approx(0.6)
    ks = select_keyframes(C, fps=25)
    assert ks.beta == pytest.approx(0.3) and ks.T == 10
    # Each keyframe well-represents only itself (neighbours are at exactly beta, not below),
    # and gaps shorter than T are interpolated: keyframes at most T frames apart.
    assert np.diff(ks.frames).max() <= 10


def test_T_scales_with_fps():
    assert scaled_T() == 10
    assert scaled_T(fps=50) == 20
    assert scaled_T(fps=30) == 12
    assert scaled_T(fps=30, T=7) == 7


def test_roundtrip_arrays():
    D = block_matrix(list("AABBAACC"))
    ks = select_keyframes(D, beta=0.5, T=2)
    back = from_arrays(ks.to_arrays("upper_"), "upper_")
    for name in ("frames", "assign", "well", "interp", "order"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ks, name))
    assert (back.beta, back.cost, back.T, back.alpha) == (ks.beta, ks.cost, ks.T, ks.alpha)


def test_single_frame_and_bad_input():
    ks = select_keyframes(np.zeros((1, 1)))
    assert list(ks.frames) == [0] and ks.well.all()
    with pytest.raises(EngineError, match="square"):
        select_keyframes(np.zeros((3, 4)))
    D = np.zeros((3, 3))
    D[1, 2] = np.nan
    with pytest.raises(EngineError, match=r"\(1, 2\)"):
        select_keyframes(D)
    with pytest.raises(EngineError, match="alpha"):
        select_keyframes(np.zeros((3, 3)), alpha=0)
    with pytest.raises(EngineError, match="beta"):
        select_keyframes(np.zeros((3, 3)), beta=-1)


def test_unmeasured_frames_never_keyframes():
    labels = np.array(["A"] * 30 + ["B"] * 10 + ["A"] * 20, dtype=object)
    D = block_matrix(labels)
    valid = np.ones(60, bool)
    valid[30:40] = False  # pose B frames lost: they look alike, but were never measured
    ks = select_keyframes(D, alpha=0.95, T=5, beta=0.5, valid=valid)
    assert list(ks.frames) == [0]
    assert not ks.well[30:40].any()
    # alpha*N = 57 cannot be reached; the selection stops with every valid frame covered.
    assert ks.covered.sum() == 50
    # Lost frames take the keyframe of the nearest measured frame.
    assert (ks.assign == 0).all()
    with pytest.raises(EngineError, match="no frame"):
        select_keyframes(D, valid=np.zeros(60, bool))


def test_beta_floor_admits_noise_of_a_still_subject():
    # The subject does not move: C is measurement noise only, alike at every offset.
    rng = np.random.default_rng(11)  # any seed: the property holds for any noise
    noise = rng.uniform(0.01, 0.02, (80, 80))
    C = np.triu(noise, 1) + np.triu(noise, 1).T
    beta = choose_beta(C, fps=25)
    assert beta == pytest.approx(np.percentile(np.diagonal(C, 1), 90))
    ks = select_keyframes(C, beta=beta, T=10)
    assert len(ks.frames) <= 2  # one pose: one keyframe (two at most, from the noise)


def test_shared_keyframes_serve_both_parts_with_fewer_frames():
    # Upper body: pose A for frames 0-49, B for 50-99.  Lower body: pose a on 0-24 and 50-74,
    # b on 25-49 and 75-99.  Two frames, one in A-a and one in B-b (or A-b and B-a), stand for
    # both parts; chosen apart, the parts need two frames each and share at most one.
    upper = block_matrix(["A"] * 50 + ["B"] * 50)
    lower = block_matrix((["a"] * 25 + ["b"] * 25) * 2)
    D = {"upper": upper, "lower": lower}
    beta = {"upper": 0.5, "lower": 0.5}
    sets = select_shared_keyframes(D, alpha=1.0, T=3, beta=beta)
    frames = sets["upper"].frames
    assert len(frames) == 2
    np.testing.assert_array_equal(sets["lower"].frames, frames)
    pairs = {(up, lo) for up, lo in zip(["A" if f < 50 else "B" for f in frames], ["a" if f % 50 < 25 else "b" for f in frames])}
    assert {p[0] for p in pairs} == {"A", "B"} and {p[1] for p in pairs} == {"a", "b"}
    for part, ks in sets.items():
        assert ks.well.all(), part
        # Each frame's keyframe shows its own pose in that part.
        np.testing.assert_array_equal(D[part][ks.frames[ks.assign], np.arange(100)], 0)
    apart = [select_keyframes(D[p], alpha=1.0, T=3, beta=0.5) for p in D]
    assert len(np.union1d(apart[0].frames, apart[1].frames)) > len(frames)


def test_shared_selection_of_one_part_is_the_papers():
    rng = np.random.default_rng(5)  # any seed: the two must agree step for step
    pose = np.cumsum(rng.normal(0, 0.15, 60))
    D = np.abs(pose[:, None] - pose[None, :]).astype(np.float32)
    one = select_keyframes(D, alpha=0.9, T=4, beta=0.2)
    shared = select_shared_keyframes({"upper": D}, alpha=0.9, T=4, beta={"upper": 0.2})["upper"]
    for name in ("frames", "order", "assign", "well", "interp"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(one, name))
    assert (shared.cost, shared.beta) == (one.cost, one.beta)


def test_frames_are_assigned_by_the_given_matrix():
    # Selection by D, assignment by another matrix M: each frame takes the keyframe nearest in M.
    D = block_matrix(list("AAAABBBB"))
    M = np.abs(np.arange(8)[:, None] - np.array([0, 0, 0, 7, 0, 7, 7, 7])[None, :]).astype(float)
    ks = select_keyframes(D, alpha=1.0, T=2, beta=0.5, assign_by=M)
    assert list(ks.frames) == [0, 4]
    np.testing.assert_array_equal(ks.frames[ks.assign], [0, 0, 0, 4, 0, 4, 4, 4])
    # Unmeasured frames take the keyframe of the nearest measured frame (the earlier on a tie).
    valid = np.array([1, 1, 0, 0, 1, 1, 0, 1], bool)
    np.testing.assert_array_equal(assign_keyframes(M, [0, 4], valid), [0, 0, 0, 0, 0, 1, 1, 1])
    with pytest.raises(EngineError, match="no keyframes"):
        assign_keyframes(M, [])


def test_shared_selection_bad_input():
    with pytest.raises(EngineError, match="differ in size"):
        select_shared_keyframes({"upper": np.zeros((3, 3)), "lower": np.zeros((4, 4))})
    with pytest.raises(EngineError, match="lower"):
        select_shared_keyframes({"upper": np.zeros((3, 3)), "lower": np.zeros((3, 3))}, beta={"lower": -1})
    with pytest.raises(EngineError, match="no distance matrix"):
        select_shared_keyframes({})


def test_pooled_keyframes_serve_every_part():
    # The upper body changes at frame 50, the lower at 25 and 75 (poses a, b, a, b): each part's
    # own keyframes miss the other's changes, the pooled set has them all.
    upper = block_matrix(["A"] * 50 + ["B"] * 50)
    lower = block_matrix((["a"] * 25 + ["b"] * 25) * 2)
    D = {"upper": upper, "lower": lower}
    own = {p: select_keyframes(D[p], alpha=1.0, T=3, beta=0.5) for p in D}
    pooled = pool_keyframes(own, D)
    union = np.union1d(own["upper"].frames, own["lower"].frames)
    for p, ks in pooled.items():
        np.testing.assert_array_equal(ks.frames, union)
        np.testing.assert_array_equal(ks.own_frames, own[p].frames)
        assert list(ks.order[:len(own[p].order)]) == list(own[p].order)
        assert sorted(ks.order) == list(union)
        assert ks.well.all() and ks.cost == naive_cost(ks.well)
        # Each frame's keyframe (among all of them) shows its own pose in that part.
        np.testing.assert_array_equal(D[p][ks.frames[ks.assign], np.arange(100)], 0)
    back = from_arrays(pooled["lower"].to_arrays("lower_"), "lower_")
    np.testing.assert_array_equal(back.chosen, pooled["lower"].chosen)


def test_selection_in_small_chunks_is_the_same(monkeypatch):
    # The candidates' costs are summed over chunks of whole rows of the neighbour pairs (memory
    # bounded for long videos): tiny chunks must pick the same keyframes in the same order.
    import keypose.engine.keyframes as kf
    rng = np.random.default_rng(4)  # any seed: the two runs must agree
    pose = np.cumsum(rng.normal(0, 0.15, 80))
    D = np.abs(pose[:, None] - pose[None, :]).astype(np.float32)
    whole = select_keyframes(D, alpha=0.95, T=4, beta=0.3)
    monkeypatch.setattr(kf, "_CHUNK_ELEMENTS", 7)
    chunked = select_keyframes(D, alpha=0.95, T=4, beta=0.3)
    np.testing.assert_array_equal(chunked.order, whole.order)
    assert chunked.cost == whole.cost
