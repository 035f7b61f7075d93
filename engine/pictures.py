"""Pictures a user looks at rather than reads (paper section 4.4), drawn with OpenCV only.

- :func:`matrix_image`: the distance matrix D as a grey image, dark = similar, keyframes
  marked along the top and left edges (paper Fig. 3).
- :func:`occurrence_graph`: the keyframe representing each frame over time, keyframes ordered
  so that similar ones are neighbours (paper Fig. 6).
- :func:`contact_sheet`: the keyframes cropped around the subject with their frame numbers
  (paper Fig. 4).

Each returns the image and, given a path, writes it as PNG atomically.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy.cluster.hierarchy import leaves_list, linkage, optimal_leaf_ordering
from scipy.spatial.distance import squareform

from . import EngineError
from .fileio import atomic_write_bytes
from .regions import subject_box

KEY_COLOUR = (40, 40, 230)      # BGR red: keyframes
INTERP_COLOUR = (200, 140, 60)  # blue-ish: interpolated frames
MISS_COLOUR = (60, 170, 240)    # orange: frames neither represented nor interpolated
INK = (30, 30, 30)
PAPER = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _write(image: np.ndarray, path) -> None:
    if path is None:
        return
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise EngineError(f"{path}: could not encode PNG")
    atomic_write_bytes(Path(path), buf.tobytes())


def matrix_image(D: np.ndarray, keyframes=None, path=None, max_size: int = 900) -> np.ndarray:
    """The distance matrix as a picture (paper Fig. 3).

    Parameters
    ----------
    D : ndarray of shape (N, N)
    keyframes : array_like of shape (K,), optional
        Frames to mark with red ticks on the top and left edges.
    path : str or Path, optional
        PNG to write.
    max_size : int
        Largest side in pixels; bigger matrices are area-averaged down.

    Returns
    -------
    image : ndarray of shape (S + m, S + m, 3), uint8 BGR
        Grey levels: black = identical, white = the 99th percentile of D or more.
    """
    D = np.asarray(D, np.float32)
    n = D.shape[0]
    top = float(np.percentile(D, 99)) if D.size else 1.0
    grey = np.clip(D / max(top, 1e-12), 0, 1)
    size = min(max_size, max(n, 200))
    # Nearest-neighbour when enlarging (show cells), area average when shrinking.
    interp = cv2.INTER_AREA if size < n else cv2.INTER_NEAREST
    grey = cv2.resize((grey * 255).astype(np.uint8), (size, size), interpolation=interp)
    margin = 14
    img = np.full((size + margin, size + margin, 3), 255, np.uint8)
    img[margin:, margin:] = grey[:, :, None]
    if keyframes is not None:
        for k in np.asarray(keyframes, int):
            p = margin + int((k + 0.5) * size / n)
            cv2.line(img, (p, 0), (p, margin - 3), KEY_COLOUR, 2)
            cv2.line(img, (0, p), (margin - 3, p), KEY_COLOUR, 2)
    _write(img, path)
    return img


def similarity_order(D: np.ndarray, frames) -> np.ndarray:
    """Order keyframes so that similar ones are neighbours.

    Average-linkage clustering of the keyframes' mutual distances, leaves in optimal order
    (scipy ``optimal_leaf_ordering``).

    Parameters
    ----------
    D : ndarray of shape (N, N)
    frames : array_like of shape (K,)

    Returns
    -------
    order : ndarray of shape (K,), int
        Positions into ``frames``, top of the graph first.
    """
    frames = np.asarray(frames, int)
    K = len(frames)
    if K < 3:
        return np.arange(K)
    sub = np.asarray(D, np.float64)[np.ix_(frames, frames)]
    sub = 0.5 * (sub + sub.T)
    np.fill_diagonal(sub, 0.0)
    y = squareform(np.maximum(sub, 0.0), checks=False)
    Z = optimal_leaf_ordering(linkage(y, "average"), y)
    return leaves_list(Z)


def occurrence_graph(keyset, D: np.ndarray, path=None, width: int = 1000, row: int = 14) -> np.ndarray:
    """Which keyframe represents each frame, over time (paper Fig. 6).

    Parameters
    ----------
    keyset : KeyframeSet
    D : ndarray of shape (N, N)
        The matrix the keyframes were chosen from (orders the keyframes by similarity).
    path : str or Path, optional
    width : int
        Plot width in pixels.
    row : int
        Height of one keyframe's row.

    Returns
    -------
    image : ndarray, uint8 BGR
        x: frame; y: keyframe (labelled by frame number); a dark mark per well-represented
        frame, blue for interpolated, orange for frames neither.
    """
    frames = np.asarray(keyset.frames, int)
    n, K = keyset.n_frames, len(frames)
    order = similarity_order(D, frames)
    rank = np.empty(K, int)
    rank[order] = np.arange(K)
    left, right, top, bottom = 60, 10, 10, 30
    h = top + bottom + row * max(K, 1)
    img = np.full((h, left + width + right, 3), 255, np.uint8)
    x = left + ((np.arange(n) + 0.5) * width / n).astype(int)
    y = top + rank[keyset.assign] * row + row // 2
    colour = np.where(keyset.well[:, None], np.array(INK)[None],
                      np.where(keyset.interp[:, None], np.array(INTERP_COLOUR)[None], np.array(MISS_COLOUR)[None]))
    for r in range(K):  # faint row guides
        yy = top + r * row + row // 2
        cv2.line(img, (left, yy), (left + width, yy), (235, 235, 235), 1)
    # Consecutive frames on the same keyframe join into a bar; changes draw a thin vertical.
    for i in range(n):
        x0 = x[i] - max(1, width // (2 * n))
        x1 = x[i] + max(1, width // (2 * n))
        cv2.rectangle(img, (x0, y[i] - row // 3), (x1, y[i] + row // 3), tuple(int(c) for c in colour[i]), -1)
        if i and y[i] != y[i - 1]:
            cv2.line(img, (x[i], y[i - 1]), (x[i], y[i]), (190, 190, 190), 1)
    for k in range(K):  # keyframe positions in time, and row labels
        yy = top + rank[k] * row + row // 2
        cv2.circle(img, (int(left + (frames[k] + 0.5) * width / n), yy), max(2, row // 3), KEY_COLOUR, -1)
        cv2.putText(img, str(frames[k]), (4, yy + 4), _FONT, 0.35, INK, 1, cv2.LINE_AA)
    step = max(1, int(10 ** np.floor(np.log10(max(n, 10) / 5))))
    for f in range(0, n, step):
        xx = int(left + (f + 0.5) * width / n)
        cv2.line(img, (xx, h - bottom), (xx, h - bottom + 4), INK, 1)
        cv2.putText(img, str(f), (xx - 8, h - 8), _FONT, 0.35, INK, 1, cv2.LINE_AA)
    _write(img, path)
    return img


def contact_sheet(source, frames, head: np.ndarray, feet: np.ndarray, path=None, cell=(120, 180),
                  columns: int = 8, captions=None) -> np.ndarray:
    """The keyframes side by side, each cropped around the subject (paper Fig. 4).

    Parameters
    ----------
    source : FrameSource
        ``read(i)`` gives the frame (None: drawn grey with "no image").
    frames : array_like of shape (K,)
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    path : str or Path, optional
    cell : (w, h)
        Size of one thumbnail.
    columns : int
    captions : list of str, optional
        Extra text per keyframe (default: the frame number only).

    Returns
    -------
    image : ndarray, uint8 BGR
    """
    frames = [int(f) for f in frames]
    cw, ch = cell
    label_h = 16
    cols = max(1, min(columns, len(frames)))
    rows = max(1, int(np.ceil(len(frames) / cols)))
    sheet = np.full((rows * (ch + label_h), cols * cw, 3), 255, np.uint8)
    size = tuple(source.size)
    for n, f in enumerate(frames):
        r, c = divmod(n, cols)
        x, y = c * cw, r * (ch + label_h)
        image = source.read(f)
        thumb = np.full((ch, cw, 3), 200, np.uint8)
        if image is not None:
            x0, y0, x1, y1 = subject_box(head[f], feet[f], size)
            if x1 > x0 and y1 > y0:
                crop = image[y0:y1, x0:x1]
                s = min(cw / crop.shape[1], ch / crop.shape[0])
                small = cv2.resize(crop, (max(1, int(crop.shape[1] * s)), max(1, int(crop.shape[0] * s))),
                                   interpolation=cv2.INTER_AREA)
                oy, ox = (ch - small.shape[0]) // 2, (cw - small.shape[1]) // 2
                thumb[oy:oy + small.shape[0], ox:ox + small.shape[1]] = small
        else:
            cv2.putText(thumb, "no image", (8, ch // 2), _FONT, 0.4, INK, 1, cv2.LINE_AA)
        sheet[y:y + ch, x:x + cw] = thumb
        cv2.rectangle(sheet, (x, y), (x + cw - 1, y + ch - 1), (180, 180, 180), 1)
        text = str(f) if captions is None else f"{f} {captions[n]}"
        cv2.putText(sheet, text, (x + 4, y + ch + 12), _FONT, 0.4, INK, 1, cv2.LINE_AA)
    _write(sheet, path)
    return sheet
