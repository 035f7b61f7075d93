"""The cropped distance maps give the whole-tile maps' sums bit for bit, on any thread count."""
import cv2
import numpy as np
import pytest
import scipy.sparse as sp

from keypose.engine import distance as dm
from keypose.engine.edgels import EdgelSet, Edgels, body_transform


def whole_tile_sums(edgels: EdgelSet, n_labels: int):
    """The directed sums with every tile's whole distance map (the method before the crops)."""
    N = len(edgels)
    pts, tan, frame = edgels.body_frame()
    labels, part = edgels.labels.astype(np.int64), edgels.part.astype(np.int64)
    gx, gy, inside = dm._cells(pts)
    frame, labels, part, gx, gy = (a[inside] for a in (frame, labels, part, gx, gy))
    ang = dm._angles(tan[inside])
    gx, gy = gx - gx.min(), gy - gy.min()
    hg, wg = int(gy.max()) + 1, int(gx.max()) + 1
    width = 2 * np.pi / dm.N_BINS
    qbin = np.round(ang / width).astype(np.int64) % dm.N_BINS
    qcol = (labels * dm.N_BINS + qbin) * (hg * wg) + gy * wg + gx
    used, col = np.unique(qcol, return_inverse=True)
    E = sp.csr_matrix((np.ones(len(col), np.float32), (2 * frame + part, col)), shape=(2 * N, len(used)))
    E.sum_duplicates()
    diff = np.abs(((ang[:, None] - np.arange(dm.N_BINS) * width) + np.pi) % (2 * np.pi) - np.pi)
    t_el, t_bin = np.nonzero(diff < np.deg2rad(dm.MAX_ANGLE_DEG))
    tau_cells = dm.TAU * dm.GRID
    pad = int(np.ceil(tau_cells)) + 1
    tiles = n_labels * dm.N_BINS
    mosaic = np.full((N, tiles, hg + pad, wg), 255, np.uint8)
    mosaic[frame[t_el], labels[t_el] * dm.N_BINS + t_bin, gy[t_el], gx[t_el]] = 0
    dt = cv2.distanceTransform(mosaic.reshape(-1, wg), cv2.DIST_L2, cv2.DIST_MASK_5)
    tile_of, cell_of = np.divmod(used, hg * wg)
    dt = dt.reshape(N, -1)[:, tile_of * ((hg + pad) * wg) + cell_of]
    matched = dt < tau_cells
    V = np.hstack([matched.T.astype(np.float32), (np.where(matched, dt, 0.0) * (1.0 / dm.GRID)).T])
    out = np.asarray(E @ V)
    count = np.stack([out[0::2, :N], out[1::2, :N]])
    total = np.stack([out[0::2, N:], out[1::2, N:]])
    return count, total


def random_frames(n, seed, n_labels=4):
    """Frames of scattered contour-like elements: random walks of varying extent and labels."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        head = np.array([320.0, 80.0]) + rng.normal(0, 20, 2)
        feet = np.array([[300.0, 320.0], [340.0, 320.0]]) + rng.normal(0, 20, (2, 2))
        k = int(rng.integers(20, 200))
        start = rng.uniform([150, 40], [490, 340], (k // 10 + 1, 2))
        steps = rng.normal(0, 4, (k, 2))
        pts = (start[np.arange(k) % len(start)] + np.cumsum(steps, axis=0) * 0.3).astype(np.float32)
        a = rng.uniform(0, 2 * np.pi, k)
        tan = np.stack([np.cos(a), np.sin(a)], 1).astype(np.float32)
        frames.append(Edgels(pts, tan, rng.integers(0, n_labels, k).astype(np.int8),
                             (pts[:, 1] > 200).astype(np.int8), body_transform(head, feet)))
    return EdgelSet.pack(frames)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cropped_maps_equal_whole_tile_maps(seed):
    es = random_frames(37, seed)
    ref_count, ref_total = whole_tile_sums(es, 4)
    for workers in (1, 2):
        count, total, _ = dm.directed_sums(es, 4, workers=workers)
        assert count.tobytes() == ref_count.astype(np.float32).tobytes()
        assert total.tobytes() == ref_total.astype(np.float32).tobytes()
        assert (count > 0).mean() > 0.2      # the case has matches to get wrong


def test_small_blocks_change_nothing(monkeypatch):
    es = random_frames(25, 5)
    count, total, _ = dm.directed_sums(es, 4, workers=1)
    monkeypatch.setattr(dm, "_BLOCK_BYTES", 1)        # one target frame per block
    count1, total1, _ = dm.directed_sums(es, 4, workers=2)
    assert count1.tobytes() == count.tobytes() and total1.tobytes() == total.tobytes()
