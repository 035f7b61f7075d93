"""The sparse photometric alignment (engine.align_ic) on constructed homographies with a known
answer: a textured plane seen by a camera that turns and zooms, and a court of thin lines."""
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine.align_ic import Template
from keypose.engine.camera_motion import intrinsics

W, H = 320, 200
PP = ((W - 1) / 2.0, (H - 1) / 2.0)


def _shift(Ha, Hb):
    ys, xs = np.mgrid[0:H:16, 0:W:16]
    p = np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)]
    qa, qb = p @ Ha.T, p @ Hb.T
    return np.linalg.norm(qa[:, :2] / qa[:, 2:] - qb[:, :2] / qb[:, 2:], axis=1).max()


def _texture(seed):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 255, size=(H // 6, W // 6)).astype(np.float32)
    return cv2.GaussianBlur(cv2.resize(t, (W, H), interpolation=cv2.INTER_CUBIC), (0, 0), 1.0)


def _court():
    img = np.full((H, W), 90, np.float32)
    for x in (20, 110, 210, 300):
        cv2.line(img, (x, 0), (x + 15, H - 1), 230, 2, cv2.LINE_AA)
    for y in (25, 100, 175):
        cv2.line(img, (0, y), (W - 1, y + 4), 230, 2, cv2.LINE_AA)
    return img


def _rotation_zoom(turn_deg, zoom, f=400.0):
    R = Rotation.from_euler("yxz", [turn_deg, -0.4 * turn_deg, 0.2 * turn_deg], degrees=True).as_matrix()
    K0, K1 = intrinsics([f, f * (1 + zoom)], PP)
    return K1 @ R @ np.linalg.inv(K0)


@pytest.mark.parametrize("image", ["texture", "court"])
def test_recovers_a_turning_zooming_camera(image):
    tpl_img = _texture(0) if image == "texture" else _court()
    G = _rotation_zoom(0.6, 0.01)
    moved = cv2.warpPerspective(tpl_img, G, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    moved = 1.1 * moved + 5.0                                # exposure change: gain and bias
    mask = np.full((H, W), 255, np.uint8)
    mask[60:150, 140:190] = 0                                # the person
    tpl = Template(tpl_img, mask)
    start = np.array([[1, 0, 0.6], [0, 1, -0.4], [0, 0, 1.0]]) @ G   # a prediction 0.7 px off
    Hest, rho = tpl.align(moved, mask, start)
    assert rho > 0.98
    assert _shift(Hest, G) < 0.1                             # px, anywhere in the image


def test_a_frame_it_cannot_align_is_refused_not_invented():
    tpl = Template(_texture(0), np.full((H, W), 255, np.uint8))
    Hest, rho = tpl.align(_texture(5), None, np.eye(3))
    assert Hest is None or rho < 0.6


def test_a_background_that_fixes_no_vertical_motion_is_refused_not_raised():
    """Vertical stripes give gradients along x only: the vertical shift is unobservable, the
    normal equations are singular, and the frame is refused (flagged by the caller) instead
    of a LinAlgError ending the run (it did, inside an 18,000-frame run)."""
    x = np.arange(W, dtype=np.float32)
    stripes = np.tile(128 + 80 * np.sin(x / 5.0), (H, 1)).astype(np.float32)
    template = Template(stripes, np.full((H, W), 255, np.uint8))
    H_out, rho = template.align(stripes, None, np.eye(3) + 1e-3)
    assert H_out is None and rho == 0.0
