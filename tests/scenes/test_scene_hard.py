"""``scenes.build --preset hard``: the same truth as the easy scene, the options it implies, dark
clothing with skin showing, and frames that are the H.264 encode's."""
import importlib.util
import json

import cv2
import numpy as np
import pytest

pytestmark = [pytest.mark.bpy, pytest.mark.slow,
              pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy")]

ARGS = ("--bvh", "scenes/motion/cmu_002_07.bvh", "--frames", "40:42", "--size", "192x108")


@pytest.fixture(scope="module")
def hard(scene_factory):
    return scene_factory(*ARGS, "--preset", "hard")


def _load(folder):
    with np.load(folder / "truth.npz") as d:
        return {k: d[k] for k in d.files}


def test_truth_is_the_easy_scenes(hard, scene_factory):
    easy = scene_factory(*ARGS, "--no-render")
    a, b = _load(hard), _load(easy)
    assert set(a) == set(b)
    for k in a:
        if a[k].dtype.kind == "f":
            np.testing.assert_allclose(a[k], b[k], atol=1e-9, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    opts = json.loads((hard / "scene.json").read_text())["options"]
    assert (opts["preset"], opts["engine"], opts["motion_blur"], opts["mp4"]) == ("hard", "cycles", True, True)


def test_dark_clothes_skin_head_and_frames_from_the_h264(hard):
    t = _load(hard)
    names = list(t["joint_names"])
    cap = cv2.VideoCapture(str(hard / "main.mp4"))
    for i in range(len(t["frames"])):
        ok, decoded = cap.read()
        assert ok
        png = cv2.imread(str(hard / "main" / f"{i:05d}.png"))
        # main/ holds the decoded H.264 frames themselves
        np.testing.assert_array_equal(png, decoded)
        px = t["joints_2d"][i]

        def colour(a, b, w=0.5):
            x, y = np.round((1 - w) * px[names.index(a)] + w * px[names.index(b)]).astype(int)
            return png[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3).mean(axis=0)
        # the torso and the thighs wear the dark clothing, the head stays skin
        assert colour("neck", "pelvis").max() < 90
        assert colour("l_hip", "l_knee").max() < 90
        # skin still shows round the head (face, neck or ears): reddish pixels, R - B > 40
        x, y = np.round(px[names.index("head")]).astype(int)
        r = max(2, int(0.08 * t["height_px"][i]))
        win = png[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1].reshape(-1, 3).astype(int)
        assert ((win[:, 2] - win[:, 0] > 40) & (win[:, 2] > 100)).sum() >= 2
    cap.release()
