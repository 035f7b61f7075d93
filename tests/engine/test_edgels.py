"""Directed edge elements: orientation, spacing, alignment and matching on constructed shapes."""
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.edgels import Edgels, body_transform, contour_edgels, match_edgels


def square_with_hole():
    mask = np.zeros((80, 100), np.uint8)
    mask[10:70, 20:90] = 1    # outer square 70 x 60
    mask[30:50, 40:60] = 0    # hole 20 x 20
    return mask


def sample(mask, pts):
    x = np.clip(np.round(pts[:, 0]).astype(int), 0, mask.shape[1] - 1)
    y = np.clip(np.round(pts[:, 1]).astype(int), 0, mask.shape[0] - 1)
    return mask[y, x]


def test_interior_is_on_the_left_for_outer_boundary_and_hole():
    mask = square_with_hole()
    p, t = contour_edgels(mask, spacing=2.0)
    left = np.column_stack([t[:, 1], -t[:, 0]])  # y down: left of (tx, ty) is (ty, -tx)
    assert (sample(mask, p + 1.5 * left) == 1).all()
    assert (sample(mask, p - 1.5 * left) == 0).all()
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-6)
    # Perimeter (70+60)*2 + 20*4 = 340 px at spacing 2 -> about 170 samples.
    assert 160 <= len(p) <= 175
    # Points lie on the pixel-edge boundary: the top edge of the square is at y = 9.5.
    top = p[(p[:, 1] < 15) & (p[:, 0] > 30) & (p[:, 0] < 80)]
    np.testing.assert_allclose(top[:, 1], 9.5, atol=0.3)
    # On the top edge the interior (below, +y) is on the left: the tangent runs toward -x.
    assert (t[(p[:, 1] < 15) & (p[:, 0] > 30) & (p[:, 0] < 80), 0] < -0.9).all()


def test_region_touching_border_is_closed():
    mask = np.zeros((40, 40), np.uint8)
    mask[:, :20] = 1
    p, t = contour_edgels(mask, spacing=1.0)
    left = np.column_stack([t[:, 1], -t[:, 0]])
    inside = p + 1.5 * left
    keep = (inside >= 0).all(1) & (inside[:, 0] < 40) & (inside[:, 1] < 40)
    assert (sample(mask, inside[keep]) == 1).all()


def test_body_transform_maps_head_and_feet():
    head, feet = np.array([120.0, 40.0]), np.array([[100.0, 240.0], [160.0, 236.0]])
    A = body_transform(head, feet)
    apply = lambda q: np.asarray(q) @ A[:, :2].T + A[:, 2]  # noqa: E731
    np.testing.assert_allclose(apply(head), [0, 0], atol=1e-12)
    np.testing.assert_allclose(apply(feet.mean(0)), [0, 1], atol=1e-12)
    assert np.linalg.det(A[:, :2]) > 0
    with pytest.raises(EngineError, match="coincide"):
        body_transform([5, 5], [[5, 5], [5, 5]])


def random_edgels(rng, m=300):
    pts = rng.uniform(0, 200, (m, 2))
    ang = rng.uniform(0, 2 * np.pi, m)
    tan = np.column_stack([np.cos(ang), np.sin(ang)])
    return Edgels(pts.astype(np.float32), tan.astype(np.float32), rng.integers(0, 3, m).astype(np.int8),
                  rng.integers(0, 2, m).astype(np.int8))


def test_rotated_set_matches_itself_after_alignment():
    rng = np.random.default_rng(7)
    a = random_edgels(rng)
    head, feet = np.array([90.0, 20.0]), np.array([[80.0, 180.0], [110.0, 182.0]])
    a.transform = body_transform(head, feet)
    # The same subject seen rotated by 30 degrees, scaled 1.4 and shifted.
    th = np.deg2rad(30)
    S = 1.4 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    move = lambda q: q @ S.T + [40.0, -15.0]  # noqa: E731
    b = a.transformed(np.hstack([S, [[40.0], [-15.0]]]))
    b.transform = body_transform(move(head), move(feet))
    ia, da = match_edgels(a.in_body_frame(), b.in_body_frame())
    A_share = np.mean(ia >= 0)
    B_mean = da[ia >= 0].mean()
    assert A_share == 1.0 and B_mean == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_array_equal(ia, np.arange(len(a)))


def test_match_respects_label_angle_and_cutoff():
    pts = np.array([[0, 0], [1, 0], [3, 0], [10, 0]], np.float32)
    right, up = [1, 0], [0, -1]
    b = Edgels(pts, np.array([up, [np.cos(0.7), np.sin(0.7)], right, right], np.float32),
               np.array([0, 0, 1, 0], np.int8), np.zeros(4, np.int8))
    a = Edgels(np.array([[0, 0]], np.float32), np.array([right], np.float32),
               np.array([0], np.int8), np.zeros(1, np.int8))
    # Nearest of label 0 within 45 deg: index 1 is 0.7 rad = 40 deg away -> match at distance 1.
    idx, dist = match_edgels(a, b)
    assert idx[0] == 1 and dist[0] == pytest.approx(1.0)
    idx, dist = match_edgels(a, b, max_angle_deg=30)  # 40 deg too much: next is index 3 (label 0)
    assert idx[0] == 3 and dist[0] == pytest.approx(10.0)
    idx, dist = match_edgels(a, b, max_angle_deg=30, max_distance=5)
    assert idx[0] == -1 and np.isinf(dist[0])


def test_match_finds_far_neighbour_behind_many_wrong_angles():
    # 50 close elements with the opposite orientation hide the one valid match.
    n = 50
    pts = np.vstack([np.column_stack([np.linspace(0, 1, n), np.zeros(n)]), [[20, 0]]]).astype(np.float32)
    tan = np.vstack([np.tile([-1, 0], (n, 1)), [[1, 0]]]).astype(np.float32)
    b = Edgels(pts, tan, np.zeros(n + 1, np.int8), np.zeros(n + 1, np.int8))
    a = Edgels(np.zeros((1, 2), np.float32), np.array([[1, 0]], np.float32), np.zeros(1, np.int8), np.zeros(1, np.int8))
    idx, dist = match_edgels(a, b)
    assert idx[0] == n and dist[0] == pytest.approx(20.0)


def test_which_foot_is_which_does_not_change_the_features(small_scene):
    """The method uses the feet only through their midpoint and as a pair (alignment, hip line,
    core lines), so a localisation that swaps left and right gives the same edge elements and
    the same alignment: identity swaps cost the distance matrices and the transfer nothing."""
    import cv2
    from keypose.engine.edgels import extract_edgels
    from keypose.engine.regions import learn_regions
    from keypose.engine.transfer import align_head_feet
    truth = np.load(small_scene / "truth.npz")
    head = truth["joints_2d"][:, 0]
    feet = truth["feet_2d"]
    image0 = cv2.imread(str(sorted((small_scene / "main").glob("*.png"))[0]))
    model = learn_regions(image0, {"frame": 0, "head": head[0], "l_foot": feet[0, 0], "r_foot": feet[0, 1]})
    t = 40
    image = cv2.imread(str(sorted((small_scene / "main").glob("*.png"))[t]))
    a = extract_edgels(image, model, head[t], feet[t])
    b = extract_edgels(image, model, head[t], feet[t, ::-1])
    assert len(a) > 50
    for name in ("points", "tangents", "labels", "part", "transform"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_allclose(align_head_feet(head[0], feet[0], head[t], feet[t]),
                               align_head_feet(head[0], feet[0, ::-1], head[t], feet[t, ::-1]), atol=1e-9)
