"""Homography alignment of an image onto a fixed template, on the template's textured pixels
(issue 13).

The background tracker (:mod:`engine.background_track`) aligns every frame to an *anchor*
frame that stays the same for many frames.  OpenCV's ``findTransformECC`` warps the whole image
and recomputes its gradients and an 8x8 Hessian over every pixel in each iteration.  Here the
anchor's textured pixels (court lines, edges; flat pixels carry no alignment information) are
chosen once per anchor, and each Gauss-Newton step (forward compositional, Baker & Matthews,
"Lucas-Kanade 20 Years On", IJCV 2004) samples the image and its gradients only there
(``cv2.remap``), fits a gain (ECC's photometric invariance) and solves one damped 8x8 system.
A soft prior holds the change of shear and aspect from the start (the prediction from the
frames before): a camera that turns and zooms has almost none, and a ground of straight lines
leaves those two directions nearly unobserved.

Examples
--------
>>> import cv2
>>> rng = np.random.default_rng(0)
>>> img = cv2.GaussianBlur((rng.random((120, 160)) * 255).astype(np.float32), (0, 0), 2)
>>> shift = np.array([[1, 0, 1.5], [0, 1, -0.75], [0, 0, 1.0]])
>>> moved = cv2.warpPerspective(img, shift, (160, 120), flags=cv2.INTER_LINEAR)
>>> tpl = Template(img, np.full(img.shape, 255, np.uint8))
>>> H, rho = tpl.align(moved, None, np.eye(3))
>>> bool(np.allclose(H[:2, 2], [1.5, -0.75], atol=0.05)), rho > 0.99
(True, True)
"""
from __future__ import annotations

import cv2
import numpy as np
import scipy.linalg

from .refine.blas import _single_threaded_blas

MAX_POINTS = 6000
"""Most template pixels used (the strongest gradients): the cost of an iteration grows with them."""
GRADIENT_SHARE = 0.25
"""Pixels kept: those with a gradient above this share of the 99th percentile's."""
BLUR = 5
"""Gaussian blur (pixels) of template and image, as ECC's ``gaussFiltSize``."""
SHAPE_SIGMA = 2e-2
"""Prior on the change of shear and aspect from the prediction (normalised units; 3 px at the
image edge at 640 px: a fast pan of 1 degree per frame changes the aspect by ~0.006 a frame)."""
SHAPE_PRIOR = "start"
"""Centre of the shape prior: "start" (the initial guess, a prediction from the frames before:
a pan of theta has an aspect change of theta^2 / 2, the focal length's signature) or "zero"."""
ITERATIONS = 12
EPS = 0.01
REL_TOL = 2e-3
"""Stop when a step lowers the cost by less than this share."""
MIN_POINTS = 200
"""Fewest template pixels inside the image for an alignment."""
"""Stop when the largest point moves less than this (pixels) in one iteration."""


def _blur(image):
    return cv2.GaussianBlur(image.astype(np.float32), (BLUR, BLUR), 0, borderType=cv2.BORDER_REPLICATE)


class Template:
    """A template image prepared for :meth:`align`.

    Parameters
    ----------
    image : ndarray of shape (H, W) uint8 or float
    mask : ndarray of shape (H, W) uint8
        Non-zero where the template may be used (background).
    """

    def __init__(self, image, mask):
        t = _blur(image)
        self.shape = t.shape
        self.overlap = 1.0                     # share of the pixels inside the last image aligned
        gx = cv2.Sobel(t, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8.0)
        gy = cv2.Sobel(t, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8.0)
        g = np.hypot(gx, gy)
        usable = cv2.erode((mask > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        usable[:2], usable[-2:], usable[:, :2], usable[:, -2:] = False, False, False, False
        if not usable.any():
            self.n = 0
            return
        ref = np.percentile(g[usable], 99)
        keep = usable & (g > GRADIENT_SHARE * ref) & (g > 1e-3)
        ys, xs = np.nonzero(keep)
        if len(xs) > MAX_POINTS:
            pick = np.argsort(-g[ys, xs], kind="stable")[:MAX_POINTS]
            pick.sort()
            ys, xs = ys[pick], xs[pick]
        self.n = len(xs)
        self.x, self.y = xs.astype(np.float64), ys.astype(np.float64)
        self.t = t[ys, xs].astype(np.float64)
        # normalised coordinates keep the 8x8 system well conditioned
        h, w = self.shape
        self.c, self.s = np.array([(w - 1) / 2.0, (h - 1) / 2.0]), 2.0 / max(w, h)
        self.N = np.array([[self.s, 0, -self.s * self.c[0]], [0, self.s, -self.s * self.c[1]], [0, 0, 1.0]])
        u, v = (self.x - self.c[0]) * self.s, (self.y - self.c[1]) * self.s
        gxn, gyn = gx[ys, xs] / self.s, gy[ys, xs] / self.s      # gradient per normalised unit
        z = np.zeros_like(u)
        dx = np.stack([u, v, np.ones_like(u), z, z, z, -u * u, -u * v], axis=1)
        dy = np.stack([z, z, z, u, v, np.ones_like(u), -u * v, -v * v], axis=1)
        self.sd = gxn[:, None] * dx + gyn[:, None] * dy                          # (n, 8)
        self.dx, self.dy = dx, dy
        self.pts = np.stack([self.x, self.y, np.ones_like(self.x)], axis=1)

    def align(self, image, mask, H0, iterations=ITERATIONS, eps=EPS, blurred=False):
        """Refine ``H0`` (template pixels -> image pixels) onto ``image``.

        Parameters
        ----------
        image : ndarray of shape (H, W)
        mask : ndarray of shape (H, W) uint8 or None
            Non-zero where the image may be used.
        H0 : ndarray of shape (3, 3)
        blurred : bool
            ``image`` is already float32 and blurred by :data:`BLUR` (:func:`prepare`).

        Returns
        -------
        H : ndarray of shape (3, 3) or None
        rho : float
            Correlation of template and warped image over the pixels used (0 on failure).
        """
        if self.n < MIN_POINTS:
            return None, 0.0
        # the sums over the pixels avoid BLAS (einsum): the same bits at any thread count
        with _single_threaded_blas():
            return self._align(image, mask, H0, iterations, eps, blurred)

    def _align(self, image, mask, H0, iterations, eps, blurred):
        img = image if blurred else _blur(image)
        gx_img = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8.0)
        gy_img = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8.0)
        h, w = img.shape
        H = np.asarray(H0, float) / H0[2, 2]
        Nn, Ni = self.N, np.linalg.inv(self.N)
        P = np.zeros((2, 8))                      # shape change: aspect, shear (see below)
        P[0, [0, 4]] = 1.0, -1.0
        P[1, [1, 3]] = 1.0, 1.0
        # A camera turning and zooming neither shears nor stretches one axis against the other
        # (to first order); line-only grounds leave those directions nearly unobserved, so a
        # soft prior holds them: a change of SHAPE_SIGMA costs as much as 1% of the template's
        # variance over its pixels (a correlation drop of about 0.005).
        w2 = 0.01 * self.n * float(np.var(self.t)) / SHAPE_SIGMA ** 2
        lam, best, system, rho = 0.0, None, None, 0.0
        self._shape0 = _shape(Nn @ H @ Ni) if SHAPE_PRIOR == "start" else np.zeros(2)
        for _ in range(iterations):
            ev = self._evaluate(img, gx_img, gy_img, mask, H, Nn, Ni)
            if ev is not None:
                err, sd, shape, rho_h = ev
                cost = _dot(err, err) + w2 * float(shape @ shape)
            if ev is None or (best is not None and cost > best[0]):
                if best is None:
                    return None, 0.0
                lam = max(1e-3, 10 * lam)             # back to the best point, shorter step
                H, rho = best[1], best[2]
                if lam > 1e-2:
                    return H, rho                     # no shorter step helps: at the minimum
            else:
                if best is not None and best[0] - cost < REL_TOL * best[0]:
                    return H, rho_h                   # at the noise floor (remap's 1/32 px)
                best, lam = (cost, H, rho_h), lam / 10
                rho = rho_h
                system = (np.einsum("ni,nj->ij", sd, sd) + w2 * P.T @ P,
                          np.einsum("ni,n->i", sd, err) + w2 * P.T @ shape)
            lhs, rhs = system
            try:
                dp = -scipy.linalg.solve(lhs + lam * np.diag(np.diag(lhs)), rhs, assume_a="pos")
            except np.linalg.LinAlgError:
                # the pixels fix no step in some direction (a background of parallel stripes):
                # this frame cannot be aligned, and the caller flags it
                return None, 0.0
            D = np.array([[1 + dp[0], dp[1], dp[2]], [dp[3], 1 + dp[4], dp[5]], [dp[6], dp[7], 1.0]])
            H_new = H @ Ni @ D @ Nn
            H_new /= H_new[2, 2]
            if not np.all(np.isfinite(H_new)):
                return None, 0.0
            moved = max(np.abs(dp[[2, 5]]).max(), 2 * np.abs(dp[[0, 1, 3, 4, 6, 7]]).max()) / self.s
            H = H_new
            if moved < eps:
                break
        if best is None:
            return None, 0.0
        ev = self._evaluate(img, gx_img, gy_img, mask, H, Nn, Ni)
        if ev is not None and _dot(ev[0], ev[0]) + w2 * float(ev[2] @ ev[2]) <= best[0]:
            return H, ev[3]
        return best[1], best[2]

    def _evaluate(self, img, gx_img, gy_img, mask, H, Nn, Ni):
        """Residuals, steepest-descent rows, shape change and correlation at ``H``, or None."""
        h, w = img.shape
        q = np.einsum("nj,ij->ni", self.pts, H)
        qx, qy = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
        ok = (qx >= 0) & (qx <= w - 1) & (qy >= 0) & (qy <= h - 1) & (q[:, 2] > 0)
        if mask is not None:
            xi, yi = np.clip(np.rint(qx), 0, w - 1).astype(int), np.clip(np.rint(qy), 0, h - 1).astype(int)
            ok &= mask[yi, xi] > 0
        self.overlap = float(ok.mean())
        if ok.sum() < MIN_POINTS:
            return None
        mx, my = qx[ok].astype(np.float32)[None], qy[ok].astype(np.float32)[None]
        sample, ix, iy = (cv2.remap(a, mx, my, cv2.INTER_LINEAR)[0].astype(np.float64)
                          for a in (img, gx_img, gy_img))
        t = self.t[ok]
        sc, tc = sample - sample.mean(), t - t.mean()
        ss = _dot(sc, sc)
        if ss <= 0:
            return None
        st = _dot(sc, tc)
        gain = st / ss
        rho = st / np.sqrt(ss * _dot(tc, tc) + 1e-300)
        err = gain * sc - tc                      # photometrically matched image minus template
        # forward compositional: the warped image's gradient in template coordinates
        wq, px, py = q[ok, 2], qx[ok], qy[ok]
        gxt = gain * (ix * (H[0, 0] - px * H[2, 0]) + iy * (H[1, 0] - py * H[2, 0])) / wq
        gyt = gain * (ix * (H[0, 1] - px * H[2, 1]) + iy * (H[1, 1] - py * H[2, 1])) / wq
        sd = (gxt / self.s)[:, None] * self.dx[ok] + (gyt / self.s)[:, None] * self.dy[ok]
        return err, sd, _shape(Nn @ H @ Ni) - self._shape0, rho


def _dot(a, b) -> float:
    """Sum of products without BLAS (whose threads split the sum differently: other bits)."""
    return float(np.einsum("n,n->", a, b))


def _shape(Hn):
    """Aspect change and shear of a homography in normalised coordinates."""
    A = Hn[:2, :2] / Hn[2, 2]
    return np.array([A[0, 0] - A[1, 1], A[0, 1] + A[1, 0]])


def prepare(image):
    """An image blurred once for several :meth:`Template.align` calls (``blurred=True``)."""
    return _blur(image)
