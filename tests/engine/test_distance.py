"""All-pairs distance matrices against constructed answers and the exact brute-force matcher."""
import cv2
import numpy as np
import pytest

from keypose.engine.distance import GRID, TAU, combine, distance_matrices, smooth
from keypose.engine.edgels import EdgelSet, Edgels, body_transform, contour_edgels, match_edgels
from keypose.engine.regions import part_of

HEAD, FEET = np.array([320.0, 80.0]), np.array([[300.0, 320.0], [340.0, 320.0]])  # d = 240 px


def figure(phase):
    """Label image of a figure: 0 head+torso, 1 arms (swinging with phase), 2 legs."""
    lab = np.full((360, 640), -1, np.int8)
    m = np.zeros((360, 640), np.uint8)
    cv2.circle(m, (320, 80), 20, 1, -1)
    cv2.rectangle(m, (290, 105), (350, 210), 1, -1)
    lab[m > 0] = 0
    m[:] = 0
    for sgn in (-1, 1):
        a = 0.3 + 1.2 * (0.5 + 0.5 * np.sin(phase + sgn))
        hand = np.array([320, 115]) + 90 * np.array([sgn * np.sin(a), np.cos(a)])
        cv2.line(m, (320, 115), tuple(int(v) for v in hand), 1, 14)
    lab[(m > 0) & (lab < 0)] = 1
    m[:] = 0
    for f in FEET:
        cv2.line(m, (320, 205), tuple(int(v) for v in f), 1, 18)
    lab[(m > 0) & (lab < 0)] = 2
    return lab


def edgels_of(lab, head=HEAD, feet=FEET):
    spacing = np.linalg.norm(feet.mean(0) - head) / GRID
    got = [contour_edgels(lab == r, spacing) for r in range(3)]
    P = np.vstack([p for p, _ in got])
    return Edgels(P.astype(np.float32), np.vstack([t for _, t in got]).astype(np.float32),
                  np.concatenate([np.full(len(p), r, np.int8) for r, (p, _) in enumerate(got)]),
                  part_of(P, head, feet), body_transform(head, feet))


def brute(a, b, part):
    """A and B of one pair by the exact matcher, both directions pooled."""
    a, b = a.in_body_frame(), b.in_body_frame()
    cnt = tot = n = 0
    for x, y in ((a, b), (b, a)):
        s = x.part == part
        idx, dd = match_edgels(Edgels(x.points[s], x.tangents[s], x.labels[s], x.part[s]), y, max_distance=TAU)
        cnt += (idx >= 0).sum()
        tot += dd[idx >= 0].sum()
        n += s.sum()
    return cnt / n, tot / cnt


def test_matrices_agree_with_exact_matching():
    frames = [edgels_of(figure(2 * np.pi * i / 24)) for i in range(24)]
    out = distance_matrices(EdgelSet.pack(frames), n_labels=3)
    for name, part in (("upper", 0), ("lower", 1)):
        A, B = out[name]["A"], out[name]["B"]
        assert A.dtype == np.float32 and A.shape == (24, 24)
        np.testing.assert_allclose(A, A.T, atol=1e-6)
        np.testing.assert_allclose(np.diag(A), 1.0)
        np.testing.assert_allclose(np.diag(B), 0.0, atol=1e-6)
        for i, j in ((0, 1), (0, 4), (0, 9), (3, 15), (7, 19)):
            a_ref, b_ref = brute(frames[i], frames[j], part)
            assert abs(A[i, j] - a_ref) < 0.06, (name, i, j)
            assert abs(B[i, j] - b_ref) < 0.006, (name, i, j)
    # Consecutive frames (small arm movement) are closer than frames a quarter period apart.
    C = out["upper"]["C"]
    assert np.diagonal(C, 1).mean() < 0.5 * np.diagonal(C, 6).mean()


def test_shifted_contour_distance_is_the_shift():
    # A horizontal bar, and the same bar 3 grid cells lower: every match is 3 cells away.
    def bar(dy):
        lab = np.full((360, 640), -1, np.int8)
        lab[150 + dy:170 + dy, 200:440] = 0
        return edgels_of(lab)
    shift_px = 3 * 240 / GRID
    a, b = bar(0), bar(int(round(shift_px)))
    out = distance_matrices(EdgelSet.pack([a, b]), n_labels=1)
    A, B = out["upper"]["A"], out["upper"]["B"]
    assert A[0, 1] > 0.9  # the short vertical ends may not overlap
    assert B[0, 1] == pytest.approx(shift_px / 240, abs=1.0 / GRID)


def test_unmeasured_frame_is_far_and_finite():
    frames = [edgels_of(figure(0.0)), None, edgels_of(figure(0.0))]
    out = distance_matrices(EdgelSet.pack(frames), n_labels=3)
    for name in ("upper", "lower"):
        m = out[name]
        for key in "ABCD":
            assert np.isfinite(m[key]).all()
        assert m["A"][1].max() == 0 and m["A"][0, 2] == 1
        assert m["C"][0, 2] == 0
        np.testing.assert_allclose(m["C"][1, [0, 2]], m["B"].max())


def test_smooth_is_row_and_column_average():
    rng = np.random.default_rng(5)  # any seed: compared with the definition below
    x = np.cumsum(rng.normal(size=30))
    C = np.abs(x[:, None] - x[None, :]).astype(np.float32)
    beta = 1.0
    near = [np.flatnonzero((C[i] < beta) | (np.arange(30) == i)) for i in range(30)]
    ref = np.array([[C[np.ix_(near[i], near[j])].mean() for j in range(30)] for i in range(30)])
    for dense in (None, False, True):       # by density, sparse and dense products agree
        D = smooth(C, beta, dense=dense)
        np.testing.assert_allclose(D, ref, rtol=1e-5, atol=1e-6)
        assert D.dtype == np.float32
    # An asymmetric C stays asymmetric (no symmetrising), either way.
    A = C + np.triu(np.ones_like(C), 1)
    near = [np.flatnonzero((A[i] < beta) | (np.arange(30) == i)) for i in range(30)]
    ref = np.array([[A[np.ix_(near[i], near[j])].mean() for j in range(30)] for i in range(30)])
    for dense in (False, True):
        np.testing.assert_allclose(smooth(A, beta, dense=dense), ref, rtol=1e-5, atol=1e-6)


def test_combine_in_blocks_into_memory_maps(tmp_path):
    # N = 3000 spans three row blocks: the blocks and the memory-mapped outputs change nothing.
    from numpy.lib.format import open_memmap
    rng = np.random.default_rng(2)  # any seed: compared with the formula written out
    N = 3000
    n = rng.integers(0, 40, N).astype(np.float32)
    count = (rng.random((N, N), np.float32) * n[:, None]).round()
    total = count * rng.random((N, N), np.float32) * 0.1
    matched, dist, n_pair = count + count.T, total + total.T, n[:, None] + n[None, :]
    A = np.where(n_pair > 0, matched / np.where(n_pair > 0, n_pair, 1), 0)
    B = np.minimum(np.where(matched > 0, dist / np.where(matched > 0, matched, 1), TAU), TAU)
    C = A * B + (1 - A) * B.max()
    outs = [open_memmap(tmp_path / f"{m}.npy", mode="w+", dtype=np.float32, shape=(N, N)) for m in "ABC"]
    got = combine(count, total, n, out=outs)
    for m, want, have in zip("ABC", (A, B, C), got):
        np.testing.assert_allclose(have, want, rtol=1e-6, atol=1e-7, err_msg=m)
    np.testing.assert_allclose(np.load(tmp_path / "C.npy"), C, rtol=1e-6, atol=1e-7)


def test_combine_definition():
    count = np.array([[4, 1], [3, 2]], np.float32)
    total = np.array([[0, 0.1], [0.2, 0]], np.float32)
    n = np.array([4, 2], np.float32)
    A, B, C = combine(count, total, n)
    assert A[0, 1] == pytest.approx(4 / 6) and B[0, 1] == pytest.approx(0.3 / 4)
    assert C[0, 1] == pytest.approx(A[0, 1] * B[0, 1] + (1 - A[0, 1]) * B.max())
