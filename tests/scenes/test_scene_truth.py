"""The truth of a built scene checked against its own pixels and against geometry.

The scene is built once per session by the ``small_scene`` fixture (a subprocess, cached).
Pixels are classified by the scene's flat palette, which the renderer is independent of.
"""
import json

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from keypose.engine import skeleton  # noqa: E402
from scenes import palette  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

# Links whose two ends hang on one rigid bone chain in the CC_Base skeleton; the spine,
# neck and clavicle joints bend in the source motion, so their links may stretch a little.
RIGID = [skeleton.LINK_INDEX[n] for n in (
    "r_shoulder-r_elbow", "r_elbow-r_wrist", "l_shoulder-l_elbow", "l_elbow-l_wrist",
    "pelvis-r_hip", "r_hip-r_knee", "r_knee-r_ankle",
    "pelvis-l_hip", "l_hip-l_knee", "l_knee-l_ankle")]


@pytest.fixture(scope="module")
def truth(small_scene):
    with np.load(small_scene / "truth.npz") as d:
        return {k: d[k] for k in d.files}


def _labels(img_bgr):
    """(H, W) index into palette.COLOURS of each pixel's nearest colour."""
    names = list(palette.COLOURS)
    pal = np.array([palette.COLOURS[n][::-1] for n in names], float)
    d = ((img_bgr[:, :, None, :].astype(float) - pal) ** 2).sum(-1)
    return d.argmin(-1), names


def _body_mask(img_bgr):
    lab, names = _labels(img_bgr)
    return np.isin(lab, [names.index(n) for n in palette.BODY])


def test_contract_shapes(truth, small_scene):
    n, J = len(truth["joints_world"]), skeleton.J
    assert n == 120
    assert tuple(truth["joint_names"]) == skeleton.JOINT_NAMES
    shapes = {"joints_world": (n, J, 3), "joints_cam": (n, J, 3), "joints_cam_ref": (n, J, 3),
              "joints_2d": (n, J, 2), "joints_2d_ref": (n, J, 2), "visible": (n, J),
              "K": (n, 3, 3), "R": (n, 3, 3), "t": (n, 3), "K_ref": (n, 3, 3),
              "R_ref": (n, 3, 3), "t_ref": (n, 3), "feet_2d": (n, 2, 2), "height_px": (n,)}
    for key, shape in shapes.items():
        assert truth[key].shape == shape, key
        assert np.all(np.isfinite(truth[key])), key
    assert truth["visible"].dtype == bool
    assert (int(truth["width"]), int(truth["height"]), float(truth["fps"])) == (320, 180, 30.0)
    for view in ("main", "reference"):
        files = sorted((small_scene / view).glob("*.png"))
        assert [f.name for f in files] == [f"{i:05d}.png" for i in range(n)]
        assert cv2.imread(str(files[0])).shape == (180, 320, 3)
    # rotations are rotations
    for key in ("R", "R_ref"):
        R = truth[key]
        assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(R), 1.0)


def test_camera_frames_and_projection(truth):
    for cam, px, K, R, t in (("joints_cam", "joints_2d", "K", "R", "t"),
                             ("joints_cam_ref", "joints_2d_ref", "K_ref", "R_ref", "t_ref")):
        X = truth["joints_world"]
        expect_cam = np.einsum("nij,nkj->nki", truth[R], X) + truth[t][:, None]
        assert np.allclose(truth[cam], expect_cam, atol=1e-9)
        uvw = np.einsum("nij,nkj->nki", truth[K], truth[cam])
        assert np.allclose(truth[px], uvw[..., :2] / uvw[..., 2:], atol=1e-9)
        assert np.all(truth[cam][..., 2] > 1.0)            # in front of the camera
    # OpenCV frame: image y points down, so the head is above the ankles in the picture
    head, ankles = skeleton.JOINT_INDEX["head"], [skeleton.JOINT_INDEX[j] for j in ("l_ankle", "r_ankle")]
    for px in ("joints_2d", "joints_2d_ref"):
        assert np.all(truth[px][:, head, 1] < truth[px][:, ankles, 1].min(axis=1))


def test_pixel_convention_against_the_rendered_baseline(truth, small_scene):
    """The court's near baseline, projected with the truth's K, R, t, runs through the
    centre of the white band Blender drew (pixel centres at integer coordinates: a
    half-pixel slip in the principal point would show as 0.5 px)."""
    court = np.array(palette.COLOURS["court"][::-1], float)
    white = np.array(palette.COLOURS["lines"][::-1], float)
    xs = np.linspace(-palette.COURT_DOUBLES / 2, palette.COURT_DOUBLES / 2, 2000)
    line = np.stack([xs, np.full_like(xs, palette.BASELINE_Y), np.full_like(xs, palette.LINE_HEIGHT)], 1)
    width = int(truth["width"])
    errors = []
    for i in range(0, len(truth["K"]), 10):
        img = cv2.imread(str(small_scene / "main" / f"{i:05d}.png")).astype(float)
        cam = line @ truth["R"][i].T + truth["t"][i]
        uv = cam @ truth["K"][i].T
        uv = uv[:, :2] / uv[:, 2:]
        person = truth["joints_2d"][i, :, 0]
        for u in range(3, width - 3):
            if person.min() - 15 < u < person.max() + 15 or not uv[0, 0] + 3 < u < uv[-1, 0] - 3:
                continue
            v = np.interp(u, uv[:, 0], uv[:, 1])
            rows = np.arange(int(v) - 4, int(v) + 6)
            share = np.clip((img[rows, u] - court) @ (white - court) / ((white - court) @ (white - court)), 0, 1)
            errors.append((share * rows).sum() / share.sum() - v)
    assert len(errors) > 500
    assert abs(np.mean(errors)) < 0.25 and np.percentile(np.abs(errors), 95) < 0.5


def test_joints_inside_rendered_silhouette_both_views(truth, small_scene):
    """Every projected joint lands on the person's pixels (1 px tolerance for edges)."""
    kernel = np.ones((3, 3), np.uint8)
    for view, key in (("main", "joints_2d"), ("reference", "joints_2d_ref")):
        misses = []
        for i in range(0, len(truth[key]), 3):
            img = cv2.imread(str(small_scene / view / f"{i:05d}.png"))
            mask = cv2.dilate(_body_mask(img).astype(np.uint8), kernel) > 0
            xy = np.rint(truth[key][i]).astype(int)
            assert np.all((xy >= 0) & (xy < [img.shape[1], img.shape[0]])), (view, i)
            inside = mask[xy[:, 1], xy[:, 0]]
            misses += [(i, skeleton.JOINT_NAMES[j]) for j in np.flatnonzero(~inside)]
        assert not misses, f"{view}: joints off the silhouette: {misses[:10]}"


def test_person_height_and_feet_match_pixels(truth, small_scene):
    lab_names = list(palette.COLOURS)
    for i in range(0, len(truth["height_px"]), 10):
        img = cv2.imread(str(small_scene / "main" / f"{i:05d}.png"))
        lab, names = _labels(img)
        body = np.isin(lab, [names.index(n) for n in palette.BODY if n != "shoes"])
        ys = np.flatnonzero(body.any(axis=1))
        # the body without the white shoes (court lines are white too) is a little shorter
        extent = ys.max() - ys.min() + 1
        assert extent <= truth["height_px"][i] + 2
        assert extent >= 0.85 * truth["height_px"][i]
        # shoe centres fall on white (the shoes) or on the other leg hiding the shoe
        for x, y in np.rint(truth["feet_2d"][i]).astype(int):
            near = {lab_names[k] for k in lab[y - 1:y + 2, x - 1:x + 2].ravel()}
            assert near & {"shoes", "lines", "skin"}, (i, x, y, near)


def test_visible_flags_agree_with_pixels(truth, small_scene):
    """A wrist the ray cast calls visible shows skin (forearm/hand) within a pixel (limbs are
    3 px wide here, edges blend); a hidden one mostly shows the shirt or shorts in front."""
    seen, hidden = [], []
    for i in range(len(truth["visible"])):
        img = cv2.imread(str(small_scene / "main" / f"{i:05d}.png"))
        lab, names = _labels(img)
        skin = lab == names.index("skin")
        for j in (skeleton.JOINT_INDEX["l_wrist"], skeleton.JOINT_INDEX["r_wrist"]):
            x, y = np.rint(truth["joints_2d"][i, j]).astype(int)
            if truth["visible"][i, j]:
                seen.append(skin[y - 1:y + 2, x - 1:x + 2].any())
            else:
                hidden.append(skin[y, x])
    assert len(seen) > 10 and len(hidden) > 10       # the clip has both cases
    assert np.mean(seen) > 0.95
    assert np.mean(hidden) < 0.5


def test_bone_lengths_constant(truth):
    lengths = skeleton.bone_lengths(truth["joints_world"])
    rel = lengths.std(axis=0) / lengths.mean(axis=0)
    assert np.all(rel[RIGID] < 1e-4), dict(zip(skeleton.LINK_NAMES, rel))
    assert np.all(rel < 0.03), dict(zip(skeleton.LINK_NAMES, rel))
    # the mannequin keeps the source skeleton: left and right limbs about equal
    for left, right in skeleton.SYMMETRIC_LINKS:
        assert abs(lengths[0, left] - lengths[0, right]) < 0.02 * lengths[0, right]


def test_broadcast_camera_moves_and_reference_is_60_to_90_degrees_away(truth, small_scene):
    z = truth["R"][:, 2]                                # optical axes in the world
    pan = np.degrees(np.arccos(np.clip((z[1:] * z[:-1]).sum(-1), -1, 1))).sum()
    assert pan > 0.5                                    # it follows and shakes
    f = truth["K"][:, 0, 0]
    assert f.max() / f.min() > 1.001                    # it zooms
    centre = -np.einsum("nji,nj->ni", truth["R"], truth["t"])
    centre_ref = -np.einsum("nji,nj->ni", truth["R_ref"], truth["t_ref"])
    pelvis = truth["joints_world"][:, skeleton.ROOT]
    a, b = (centre - pelvis)[:, :2], (centre_ref - pelvis)[:, :2]
    ang = np.degrees(np.arccos((a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)))
    assert np.all((ang > 60) & (ang < 90))
    # the main camera is high and far: broadcast distance, looking down
    dist = np.linalg.norm(centre - pelvis, axis=1)
    assert np.all((dist > 15) & (dist < 25)) and np.all(centre[:, 2] > 3)
    info = json.loads((small_scene / "scene.json").read_text())
    assert info["options"]["camera"] == "broadcast" and info["frames"]["count"] == 120


OPTIONS_SCENE = ("--bvh", "scenes/motion/cmu_002_07.bvh", "--frames", "40:52", "--size", "192x108",
                 "--camera", "static", "--racket", "--noise", "4", "--mp4")


def _court_residual(img):
    """Robust sigma (1.4826 MAD) of the court pixels about the court colour (edges blend)."""
    lab, names = _labels(img)
    court = lab == names.index("court")
    res = img[court].astype(float) - palette.COLOURS["court"][::-1]
    return 1.4826 * np.median(np.abs(res - np.median(res, axis=0)))


def test_options_racket_noise_mp4_static(scene_factory, small_scene):
    scene = scene_factory(*OPTIONS_SCENE)
    with np.load(scene / "truth.npz") as d:
        t = {k: d[k] for k in d.files}
    n = len(t["joints_2d"])
    assert n == 12 and list(t["frames"]) == list(range(40, 52))
    # static camera: one pose and one focal length for the whole clip
    assert np.allclose(t["R"], t["R"][0]) and np.allclose(t["t"], t["t"][0])
    assert np.allclose(t["K"], t["K"][0])
    # the MP4 decodes with OpenCV, one frame per PNG, showing the same picture
    cap = cv2.VideoCapture(str(scene / "main.mp4"))
    decoded = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        decoded.append(frame)
    assert len(decoded) == n
    png = cv2.imread(str(scene / "main" / "00005.png"))
    assert decoded[5].shape == png.shape
    assert np.abs(decoded[5].astype(float) - png).mean() < 6
    # seeded Gaussian noise of sigma 4 on the flat court; none without --noise
    assert 3.0 < _court_residual(png) < 5.0
    assert _court_residual(cv2.imread(str(small_scene / "main" / "00005.png"))) < 1.0
    # the racket's strings show in the reference view
    shown = 0
    for i in range(n):
        lab, names = _labels(cv2.imread(str(scene / "reference" / f"{i:05d}.png")))
        shown += (lab == names.index("strings")).sum() > 5
    assert shown >= n // 2
