"""Camera motion on constructed cases: a camera turning and zooming about a fixed centre
over a textured plane (rendered by cv2.warpPerspective), a static camera, a moving centre."""
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import Cancelled, EngineError
from keypose.engine import camera_motion as cm

W, H = 320, 200
PP = np.array([(W - 1) / 2.0, (H - 1) / 2.0])


class ArraySource:
    """The FrameSource interface over a list of images."""

    def __init__(self, images, fps=30.0):
        self.images, self.fps, self.path, self.start = images, fps, "", 0
        self.size = (images[0].shape[1], images[0].shape[0])

    def __len__(self):
        return len(self.images)

    def read(self, i):
        return self.images[i]

    def __iter__(self):
        return iter(enumerate(self.images))


def texture(seed=0, size=(1400, 1000)):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 255, size=(size[1] // 8, size[0] // 8, 3)).astype(np.float32)
    t = cv2.resize(t, size, interpolation=cv2.INTER_CUBIC)
    t = cv2.GaussianBlur(t, (0, 0), 1.5)
    return np.clip(t, 0, 255).astype(np.uint8)


def render_rotating(n=40, f0=420.0, pan_deg=8.0, zoom=0.08, seed=0, person=True):
    """Frames of a camera turning about its centre; the texture is the image of a wide virtual
    camera at the same centre, so every frame is an exact homography of it."""
    tex = texture(seed)
    ft = 500.0
    Kt = np.array([[ft, 0, (tex.shape[1] - 1) / 2], [0, ft, (tex.shape[0] - 1) / 2], [0, 0, 1]])
    t = np.linspace(0, 1, n)
    angles = np.c_[pan_deg * np.sin(np.pi * t), -2.0 * t, 0.5 * np.sin(2 * np.pi * t)]
    R = Rotation.from_euler("yxz", angles, degrees=True).as_matrix()
    f = f0 * (1 + zoom * np.sin(np.pi * t))
    K = cm.intrinsics(f, PP)
    images, boxes = [], []
    rng = np.random.default_rng(seed + 1)
    for i in range(n):
        Hi = K[i] @ R[i] @ np.linalg.inv(Kt)
        img = cv2.warpPerspective(tex, Hi, (W, H), flags=cv2.INTER_LINEAR)
        box = np.array([140 + 20 * np.sin(i / 5), 40, 180 + 20 * np.sin(i / 5), 170])
        if person:   # a moving figure the estimate must ignore
            x0, y0, x1, y1 = box.astype(int)
            img[y0:y1, x0:x1] = rng.integers(0, 255, size=(y1 - y0, x1 - x0, 3), dtype=np.uint8)
        images.append(img)
        boxes.append(box)
    return images, np.array(boxes), R @ R[0].T, f


def rotation_error_deg(Ra, Rb):
    return np.degrees(Rotation.from_matrix(np.transpose(Ra, (0, 2, 1)) @ Rb).magnitude())


def test_decompose_recovers_rotation_and_zoom_exactly():
    R1 = Rotation.from_euler("yxz", [5.0, -3.0, 1.0], degrees=True).as_matrix()
    K0, K1 = cm.intrinsics([600.0, 690.0], PP)
    R, f = cm.decompose((K1 @ R1 @ np.linalg.inv(K0))[None] * 3.7, 600.0, PP)
    assert np.allclose(R[0], R1, atol=1e-9) and f[0] == pytest.approx(690.0)


def test_turning_zooming_camera_recovered_with_its_focal_length():
    images, boxes, R_true, f_true = render_rotating(pan_deg=20.0)     # enough turn to self-calibrate
    est = cm.estimate_camera_motion(ArraySource(images), boxes)
    assert est.focal_source == "self-calibrated"
    assert not est.flagged.any() and est.model_ok and not est.static
    assert np.median(rotation_error_deg(est.R, R_true)) < 0.1
    assert np.max(np.abs(est.focal_px / f_true - 1)) < 0.02


def test_given_focal_length_is_used_and_rotation_follows():
    images, boxes, R_true, f_true = render_rotating(pan_deg=1.0)
    est = cm.estimate_camera_motion(ArraySource(images), boxes, focal_px=420.0)
    assert est.focal_source == "given"
    assert np.max(rotation_error_deg(est.R, R_true)) < 0.05
    assert np.max(np.abs(est.focal_px / f_true - 1)) < 0.005


def test_static_camera_is_the_identity_and_says_so():
    tex = texture(3)[:H, :W]
    images = [tex.copy() for _ in range(10)]
    est = cm.estimate_camera_motion(ArraySource(images), np.full((10, 4), np.nan))
    assert est.static and np.allclose(est.R, np.eye(3)) and np.ptp(est.focal_px) == 0
    assert any("static camera" in w for w in est.warnings)


def test_frames_without_background_are_flagged_and_interpolated():
    images, boxes, R_true, _ = render_rotating(n=30, pan_deg=4.0)
    boxes[12:15] = [-10, -10, W + 10, H + 10]        # the person fills these frames
    est = cm.estimate_camera_motion(ArraySource(images), boxes, focal_px=420.0)
    assert est.flagged[12:15].all() and est.flagged.sum() == 3
    assert np.isfinite(est.R).all() and np.isfinite(est.focal_px).all()
    assert np.max(rotation_error_deg(est.R[12:15], R_true[12:15])) < 0.3
    assert any("interpolated" in w and "frame 12" in w for w in est.warnings)


def test_a_camera_moving_its_centre_over_a_near_plane_is_reported():
    # A plane 2 m away seen by a camera sliding 0.8 m sideways and turning: the image
    # motion is a plane homography, not a rotation-and-zoom one.
    tex = texture(5)
    n, f = 20, 400.0
    K = cm.intrinsics([f], PP)[0]
    # texture pixel (u, v) -> point (u / 300 - .., v / 300 - .., 2) on the plane, homogeneous
    X = np.array([[1 / 300, 0, -tex.shape[1] / 600], [0, 1 / 300, -tex.shape[0] / 600],
                  [0, 0, 2.0], [0, 0, 1.0]])
    images = []
    for i in range(n):
        R = Rotation.from_euler("x", -30 * i / n, degrees=True).as_matrix()
        C = np.array([0.8 * i / n, 0.0, 0.0])
        images.append(cv2.warpPerspective(tex, K @ np.c_[R, -R @ C] @ X, (W, H)))
    est = cm.estimate_camera_motion(ArraySource(images), np.full((n, 4), np.nan), focal_px=f)
    assert not est.model_ok
    assert any("does not move as a camera turning" in w for w in est.warnings)


def test_progress_cancel_cache_and_bad_input(tmp_path):
    images, boxes, _, _ = render_rotating(n=12, pan_deg=2.0)
    src = ArraySource(images)
    with pytest.raises(Cancelled):
        cm.estimate_camera_motion(src, boxes, progress=lambda d, t, l: False)
    with pytest.raises(EngineError, match="boxes have shape"):
        cm.estimate_camera_motion(src, boxes[:3])
    cache = tmp_path / "camera.npz"
    a = cm.estimate_camera_motion(src, boxes, focal_px=420.0, cache=cache)
    b = cm.estimate_camera_motion(src, boxes, focal_px=420.0, cache=cache,
                                  progress=lambda d, t, l: False)   # a hit never runs a frame
    assert np.array_equal(a.R, b.R) and a.warnings == b.warnings and a.static == b.static
