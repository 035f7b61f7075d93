"""The fast radial symmetry transform of Loy & Zelinsky (IEEE PAMI 25(8), 2003).

Every pixel whose gradient is strong enough votes, for each radius n, at the two pixels
``n`` steps along and against its gradient direction (the positively and negatively
affected pixels).  The votes build an orientation projection ``O_n`` (counts) and a
magnitude projection ``M_n`` (gradient magnitudes); with ``O~_n = clip(O_n, -k_n, k_n)``

    F_n = (M_n / k_n) * (|O~_n| / k_n) ** alpha,    S_n = F_n * A_n,    S = mean_n S_n

where ``A_n`` is a Gaussian of sigma ``0.25 n`` and ``k_n = 8`` for ``n = 1``, else 9.9.
Bright radially symmetric blobs give positive ``S`` at their centre, dark ones negative.
Votes that would land outside the image are discarded (clamping them to the border piles
up false responses there).
"""
from __future__ import annotations

import cv2
import numpy as np

MODES = ("both", "bright", "dark")


def _gradient(image: np.ndarray):
    gray = np.asarray(image)
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray.astype(np.uint8) if gray.dtype != np.uint8 else gray, cv2.COLOR_BGR2GRAY)
    if gray.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {np.shape(image)}")
    # float32 gradients are exact to ~1e-7 relative; only the vote sums need float64.
    gray = gray.astype(np.float32, copy=False)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    return gx, gy


def symmetry_per_radius(image, radii, alpha: float = 2.0, beta: float = 0.1, mode: str = "both") -> np.ndarray:
    """The symmetry contribution ``S_n`` of each radius.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3)
        Grey levels (any real dtype) or a BGR uint8 image.
    radii : sequence of int
        Radii ``n`` in pixels, each >= 1.
    alpha : float
        Radial strictness (1 slack, 2 the paper's compromise, 3 strict).
    beta : float
        Gradient threshold as a fraction of the image's largest gradient magnitude:
        pixels with ``|g| <= beta * max|g|`` do not vote.
    mode : {"both", "bright", "dark"}
        ``"bright"`` uses only the positively affected pixels, ``"dark"`` only the
        negatively affected ones.

    Returns
    -------
    ndarray of shape (R, H, W), float32
        ``S_n`` for each radius, in the order given (accumulated in float64).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    radii = [int(n) for n in np.atleast_1d(radii)]
    if not radii or min(radii) < 1:
        raise ValueError(f"radii must be integers >= 1, got {radii}")
    gx, gy = _gradient(image)
    h, w = gx.shape
    # Not cv2.magnitude: its SIMD and scalar paths round differently, and which one a pixel
    # takes depends on the buffer's alignment, so the same frame gave values 6e-5 apart from
    # run to run.  numpy's multiply, add and sqrt are correctly rounded on every path.
    mag = np.sqrt(gx * gx + gy * gy)
    peak = float(mag.max())
    out = np.zeros((len(radii), h, w), np.float32)
    if peak <= 0:
        return out  # a flat image has no symmetry anywhere
    voters = cv2.findNonZero((mag > beta * peak).view(np.uint8))
    if voters is None:
        return out
    xs, ys = voters[:, 0, 0].astype(np.intp), voters[:, 0, 1].astype(np.intp)
    m = mag[ys, xs].astype(np.float64)
    ux, uy = gx[ys, xs] / m, gy[ys, xs] / m
    signs = {"both": (1, -1), "bright": (1,), "dark": (-1,)}[mode]
    for r, n in enumerate(radii):
        dx, dy = np.rint(n * ux).astype(np.intp), np.rint(n * uy).astype(np.intp)
        idx, wsign, wmag = [], [], []
        for sign in signs:
            px, py = xs + sign * dx, ys + sign * dy
            inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
            idx.append(py[inside] * w + px[inside])
            wsign.append(np.full(idx[-1].size, float(sign)))
            wmag.append(sign * m[inside])
        idx, wsign, wmag = np.concatenate(idx), np.concatenate(wsign), np.concatenate(wmag)
        O = np.bincount(idx, weights=wsign, minlength=h * w)
        M = np.bincount(idx, weights=wmag, minlength=h * w)
        k = 8.0 if n == 1 else 9.9
        # F vanishes where no vote landed: evaluate it at the voted pixels only
        # (a pixel voted twice is written twice with the same value).
        F = np.zeros(h * w, np.float32)
        F[idx] = (M[idx] / k) * (np.minimum(np.abs(O[idx]), k) / k) ** alpha  # |clip(O)| = min(|O|, k)
        out[r] = cv2.GaussianBlur(F.reshape(h, w), (0, 0), 0.25 * n, borderType=cv2.BORDER_CONSTANT)
    return out


def radial_symmetry(image, radii, alpha: float = 2.0, beta: float = 0.1, mode: str = "both") -> np.ndarray:
    """Fast radial symmetry transform ``S`` of an image, averaged over ``radii``.

    Parameters are those of :func:`symmetry_per_radius`.

    Returns
    -------
    ndarray of shape (H, W), float32
        Positive at the centres of bright symmetric regions, negative at dark ones.

    Examples
    --------
    >>> import numpy as np, cv2
    >>> disc = cv2.circle(np.zeros((41, 41), np.uint8), (20, 20), 6, 255, -1)
    >>> S = radial_symmetry(disc, [4, 6, 8])
    >>> np.unravel_index(S.argmax(), S.shape)
    (20, 20)
    """
    return symmetry_per_radius(image, radii, alpha, beta, mode).mean(axis=0)
