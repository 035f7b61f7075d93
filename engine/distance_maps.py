"""The target frames' truncated distance maps, computed only where a look-up can land.

:func:`engine.distance.directed_sums` needs, for every target frame j and every "used" cell
(a colour region x orientation bin x grid cell some element of some frame falls in), the
distance from that cell to j's nearest edge element of that region and bin, if it is under
``tau`` cells.  Computing whole maps per frame wastes most of the work: at 1800 frames only
~5% of the (region, bin, cell) grid is ever looked up.  So each tile (frame j, region x bin t)
is cropped to the rectangle that can matter:

- the columns and rows of type ``t``'s used cells, widened by ``tc = ceil(tau)`` (a zero
  farther than ``tc`` in either axis from every used cell is farther than ``tau``: the
  chamfer distance is at least the Chebyshev distance);
- within those, the rows of j's own zeros widened by ``tc``.

Why the values are the same as on the whole tile: OpenCV's 5x5 chamfer transform is exact
integer (fixed-point) arithmetic, so a value is the minimum over the zeros of a path length
that does not depend on the order of the additions; a shortest chamfer path is monotone, so it
stays in the bounding box of its two ends, and both ends (a used cell under ``tau``, its zero)
are inside the crop.  Crops of one type are stacked with ``tc + 1`` rows of background between
them, so no crop sees another's zeros within ``tau``.  tests/engine/test_distance_maps.py
compares with the whole-tile maps, bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class TileCrops:
    """Where each (frame, type) tile is cropped and which targets fall in it.

    Attributes
    ----------
    tc : int
        ``ceil(tau)`` cells; ``pad = tc + 1`` rows between stacked crops.
    rx0, rw : ndarray of shape (T,)
        First column and width of every type's crop (0 width: the type is never looked up).
    y0, h : ndarray of shape (N, T)
        First row and height of each frame's crop of each type (0 height: no zero can matter).
    t_frame, t_y, t_x : ndarray of shape (M,)
        Target elements (one per element and bin it joins), sorted by type then frame, kept
        only where they fall inside their type's columns and rows.
    t_start : ndarray of shape (T, N + 1)
        ``t_start[t, j]``: first target of type t and frame >= j.
    u_start : ndarray of shape (T + 1,)
        Used cells of type t are ``used[u_start[t]:u_start[t + 1]]`` (``used`` is sorted).
    uy, ux : ndarray of shape (P,)
        Row and column of every used cell.
    """
    tc: int
    rx0: np.ndarray
    rw: np.ndarray
    y0: np.ndarray
    h: np.ndarray
    t_frame: np.ndarray
    t_y: np.ndarray
    t_x: np.ndarray
    t_start: np.ndarray
    u_start: np.ndarray
    uy: np.ndarray
    ux: np.ndarray


def tile_crops(used, hg: int, wg: int, n_frames: int, tiles: int, t_frame, t_tile, t_y, t_x,
               tau_cells: float) -> TileCrops:
    """Crops of every (frame, type) tile; see the module docstring.

    Parameters
    ----------
    used : ndarray of shape (P,), int64
        Sorted used columns ``type * (hg * wg) + y * wg + x``.
    hg, wg : int
        Grid rows and columns.
    n_frames, tiles : int
        N frames, T = regions x bins types.
    t_frame, t_tile, t_y, t_x : ndarrays of shape (M,)
        Target elements: frame, type, row, column.
    tau_cells : float
        Matching cut-off in cells.
    """
    tc = int(np.ceil(tau_cells))
    t_of, cell = np.divmod(used, hg * wg)
    uy, ux = np.divmod(cell, wg)
    u_start = np.searchsorted(t_of, np.arange(tiles + 1))
    big = np.iinfo(np.int64).max // 4
    ry0, ry1, rx0, rx1 = (np.full(tiles, v, np.int64) for v in (big, -1, big, -1))
    np.minimum.at(ry0, t_of, uy)
    np.maximum.at(ry1, t_of, uy)
    np.minimum.at(rx0, t_of, ux)
    np.maximum.at(rx1, t_of, ux)
    has = ry1 >= 0
    ry0, rx0 = np.where(has, np.maximum(ry0 - tc, 0), 0), np.where(has, np.maximum(rx0 - tc, 0), 0)
    ry1, rx1 = np.where(has, np.minimum(ry1 + tc, hg - 1), -1), np.where(has, np.minimum(rx1 + tc, wg - 1), -1)
    t_frame, t_tile, t_y, t_x = (np.asarray(a, np.int64) for a in (t_frame, t_tile, t_y, t_x))
    keep = (t_y >= ry0[t_tile]) & (t_y <= ry1[t_tile]) & (t_x >= rx0[t_tile]) & (t_x <= rx1[t_tile])
    t_frame, t_tile, t_y, t_x = t_frame[keep], t_tile[keep], t_y[keep], t_x[keep]
    key = t_tile * n_frames + t_frame
    order = np.argsort(key, kind="stable")
    t_frame, t_tile, t_y, t_x, key = t_frame[order], t_tile[order], t_y[order], t_x[order], key[order]
    t_start = np.searchsorted(key, np.arange(tiles)[:, None] * n_frames + np.arange(n_frames + 1)[None, :])
    zy0 = np.full(tiles * n_frames, big, np.int64)
    zy1 = np.full(tiles * n_frames, -1, np.int64)
    np.minimum.at(zy0, key, t_y)
    np.maximum.at(zy1, key, t_y)
    zy0, zy1 = zy0.reshape(tiles, n_frames).T, zy1.reshape(tiles, n_frames).T    # (N, T)
    y0 = np.maximum(zy0 - tc, ry0[None, :])
    y1 = np.minimum(zy1 + tc, ry1[None, :])
    h = np.where(zy1 >= 0, np.maximum(y1 - y0 + 1, 0), 0)
    y0 = np.where(h > 0, y0, 0)
    return TileCrops(tc=tc, rx0=rx0, rw=np.maximum(rx1 - rx0 + 1, 0), y0=y0, h=h, t_frame=t_frame, t_y=t_y,
                     t_x=t_x, t_start=t_start, u_start=u_start, uy=uy, ux=ux)


def block_maps(crops: TileCrops, j0: int, j1: int, tau_cells: float, grid: float) -> np.ndarray:
    """Look-up values of target frames ``j0:j1`` at every used cell.

    Returns
    -------
    V : ndarray of shape (P, 2 m), float32
        ``V[:, :m]`` 1 where the cell is within ``tau`` of frame ``j0 + c``'s elements of its
        type, ``V[:, m:]`` that distance in body units (0 where not matched).
    """
    m = j1 - j0
    P = len(crops.uy)
    V = np.zeros((P, 2 * m), np.float32)
    pad = crops.tc + 1
    for t in range(len(crops.rw)):
        u0, u1 = crops.u_start[t], crops.u_start[t + 1]
        w = int(crops.rw[t])
        if u1 == u0 or w == 0:
            continue
        h = crops.h[j0:j1, t]
        if not h.any():
            continue
        off = np.concatenate([[0], np.cumsum(h + pad)[:-1]])       # first row of each frame's crop
        y0 = crops.y0[j0:j1, t]
        img = np.full((int(off[-1] + h[-1] + pad), w), 255, np.uint8)
        s = slice(crops.t_start[t, j0], crops.t_start[t, j1])
        f = crops.t_frame[s] - j0
        img[off[f] + crops.t_y[s] - y0[f], crops.t_x[s] - crops.rx0[t]] = 0
        dt = cv2.distanceTransform(img, cv2.DIST_L2, cv2.DIST_MASK_5).ravel()
        Y = crops.uy[u0:u1, None]
        inside = (Y >= y0[None, :]) & (Y < (y0 + h)[None, :])
        idx = (off[None, :] + Y - y0[None, :]) * w + (crops.ux[u0:u1, None] - crops.rx0[t])
        val = dt[np.where(inside, idx, 0)]
        matched = inside & (val < tau_cells)
        V[u0:u1, :m] = matched
        V[u0:u1, m:] = np.where(matched, val, 0.0) * (1.0 / grid)
    return V
