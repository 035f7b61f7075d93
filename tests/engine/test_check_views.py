"""The side and top check views show depth: a knee brought forward (toward the camera when the
person faces it) moves to the person's front in the side and top views, whichever way the
person is turned, and its height does not change."""
import cv2
import numpy as np
import pytest

from keypose.engine.check_views import check_picture, facing_axes, view_frames, write_check_views
from keypose.engine.skeleton import JOINT_INDEX

STAND = {"head": (0, -1.6, 5), "neck": (0, -1.45, 5), "r_shoulder": (-0.2, -1.45, 5), "r_elbow": (-0.25, -1.15, 5),
         "r_wrist": (-0.27, -0.9, 5), "l_shoulder": (0.2, -1.45, 5), "l_elbow": (0.25, -1.15, 5),
         "l_wrist": (0.27, -0.9, 5), "pelvis": (0, -0.95, 5), "r_hip": (-0.1, -0.95, 5), "r_knee": (-0.1, -0.5, 5),
         "r_ankle": (-0.1, -0.05, 5), "l_hip": (0.1, -0.95, 5), "l_knee": (0.1, -0.5, 5), "l_ankle": (0.1, -0.05, 5)}


def pose(knee_toward=0.0, turn_deg=0.0):
    X = np.array([STAND[n] for n in JOINT_INDEX], float)
    X[JOINT_INDEX["r_knee"], 2] -= knee_toward          # z away from the camera: toward is -z
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    centre = X[JOINT_INDEX["pelvis"]].copy()
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])    # about the vertical axis
    return (X - centre) @ R.T + centre


@pytest.mark.parametrize("turn", [0.0, 60.0, 150.0])
def test_a_knee_toward_the_camera_shows_in_the_side_and_top_views(turn):
    X = np.stack([pose(0.0, turn), pose(0.35, turn)])
    axes = facing_axes(X)
    views = view_frames(X, axes, 256)
    k = JOINT_INDEX["r_knee"]
    side0, side1 = views["side"](X[0])[k], views["side"](X[1])[k]
    top0, top1 = views["top"](X[0])[k], views["top"](X[1])[k]
    # The knee came forward by 0.35 of a 1.6 tall figure: to the right in the side view (the
    # person's front), down in the top view (front down); each view has its own scale.
    assert side1[0] - side0[0] > 20
    assert top1[1] - top0[1] > 20 and abs(top1[0] - top0[0]) < 1e-6
    assert abs(side1[1] - side0[1]) < 1e-6                    # no change in height


def test_pictures_are_written_with_a_sheet(tmp_path):
    class Source:
        size = (200, 160)

        def read(self, i):
            return np.full((160, 200, 3), 40 * (i % 5), np.uint8)
    n = 30
    X = np.stack([pose(0.3 * np.sin(i / 5)) for i in range(n)])
    x2d = X[..., :2] * 50 + 100
    out = write_check_views(Source(), x2d, X, tmp_path / "verify", every=10, first_frame=100)
    assert [p.name for p in out["frames"]] == ["check_00100.png", "check_00110.png", "check_00120.png"]
    pic = cv2.imread(str(out["frames"][0]))
    assert pic.shape == (160, 200 + 2 * 160, 3)
    assert cv2.imread(str(out["sheet"])) is not None
    # a frame that cannot be decoded still gets its views
    assert check_picture(None, x2d[0], X[0], view_frames(X, facing_axes(X), 256), 0).shape[0] == 256


@pytest.mark.parametrize("turn", [0.0, 60.0, 150.0])
def test_view_camera_sees_the_views_picture(turn):
    """The camera of each view (rows right, up, toward the viewer; right-handed) centred on its
    target with its width shows every joint where the view's tile draws it."""
    from keypose.engine.check_views import view_basis, view_camera
    X = np.stack([pose(0.0, turn), pose(0.35, turn)])
    axes = facing_axes(X)
    size = 200
    views = view_frames(X, axes, size)
    for view in ("side", "top"):
        cam = view_camera(X, axes, view)
        B = cam["basis"]
        assert np.allclose(B @ B.T, np.eye(3)) and np.linalg.det(B) == pytest.approx(1.0)
        assert np.allclose(B, view_basis(axes, view))
        q = (X[1] - cam["target"]) @ B[:2].T / cam["width"]          # -0.5 .. 0.5 across the camera
        want = views[view](X[1]) / size - 0.5
        assert np.allclose(q[:, 0], want[:, 0]) and np.allclose(q[:, 1], -want[:, 1])
    # the top view looks down: toward its viewer is up
    assert np.allclose(view_camera(X, axes, "top")["basis"][2], axes[1])
