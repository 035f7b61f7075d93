"""Fast radial symmetry transform on shapes with known centres and radii."""
import cv2
import numpy as np
import pytest

from keypose.engine.frst import radial_symmetry, symmetry_per_radius


def _disc(size, centre, r, inside=255, outside=0):
    img = np.full((size, size), outside, np.uint8)
    return cv2.circle(img, centre, r, inside, -1)


@pytest.mark.parametrize("r", [3, 6, 10])
def test_bright_disc_peaks_at_centre(r):
    img = _disc(64, (30, 35), r)
    S = radial_symmetry(img, [max(1, r - 2), r, r + 2])
    assert np.unravel_index(S.argmax(), S.shape) == (35, 30)
    assert S.max() > 0


@pytest.mark.parametrize("r", [4, 8])
def test_dark_disc_gives_minimum_at_centre(r):
    img = _disc(64, (28, 33), r, inside=30, outside=200)
    S = radial_symmetry(img, [r - 1, r, r + 1])
    assert np.unravel_index(S.argmin(), S.shape) == (33, 28)
    assert S.min() < 0 and abs(S.min()) > 10 * max(S.max(), 1e-9)


def test_response_strongest_at_the_disc_radius():
    r = 7
    img = _disc(64, (32, 32), r)
    radii = list(range(1, 15))
    at_centre = symmetry_per_radius(img, radii)[:, 32, 32]
    assert abs(radii[int(at_centre.argmax())] - r) <= 1


def test_ellipse_peaks_near_its_centre():
    # An ellipse's strongest votes meet at its centres of curvature, which straddle the
    # centre along the major axis; the peak stays in the inner half and the response is
    # balanced about the centre.
    img = cv2.ellipse(np.zeros((80, 80), np.uint8), (40, 38), (12, 8), 30, 0, 360, 255, -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    S = radial_symmetry(img, [6, 8, 10])
    y, x = np.unravel_index(S.argmax(), S.shape)
    assert np.hypot(x - 40, y - 38) < 12 / 2
    inside = cv2.ellipse(np.zeros_like(img), (40, 38), (12, 8), 30, 0, 360, 1, -1).astype(bool)
    assert S[~inside].max() < 0.5 * S.max()
    w = np.where(inside, np.clip(S, 0, None), 0)
    ys, xs = np.mgrid[0:80, 0:80]
    assert np.hypot((w * xs).sum() / w.sum() - 40, (w * ys).sum() / w.sum() - 38) < 1.0


def test_modes_select_polarity():
    bright, dark = _disc(48, (24, 24), 6), _disc(48, (24, 24), 6, inside=0, outside=255)
    assert radial_symmetry(bright, [5, 6, 7], mode="bright").min() >= 0
    assert radial_symmetry(dark, [5, 6, 7], mode="dark").max() <= 0
    # A dark disc has no bright symmetry at its centre, and vice versa.
    assert radial_symmetry(dark, [6], mode="bright")[24, 24] == pytest.approx(0, abs=1e-9)
    assert radial_symmetry(bright, [6], mode="dark")[24, 24] == pytest.approx(0, abs=1e-9)


def test_two_discs_of_different_size_select_by_radius():
    img = _disc(96, (25, 48), 4)
    img = cv2.circle(img, (70, 48), 12, 255, -1)
    S_small = radial_symmetry(img, [4])
    S_big = radial_symmetry(img, [12])
    assert S_small[48, 25] > S_small[48, 70]
    assert S_big[48, 70] > S_big[48, 25]


def test_gradient_threshold_and_flat_image():
    flat = np.full((20, 30), 7.0)
    assert not radial_symmetry(flat, [2, 3]).any()
    disc = _disc(40, (20, 20), 5)
    assert not radial_symmetry(disc, [5], beta=1.0).any()  # nothing exceeds max |g|


def test_votes_outside_the_image_are_discarded():
    # A disc whose centre lies outside the image: its votes fall outside and must not pile
    # up on the border (clamping would put a strong response on the edge).
    img = _disc(40, (-3, 20), 8)[:, :]
    S = radial_symmetry(img, [8])
    inside = _disc(40, (20, 20), 8)
    S_ref = radial_symmetry(inside, [8])
    assert S[:, 0].max() < 0.25 * S_ref.max()


def test_colour_input_and_bad_arguments():
    img = cv2.cvtColor(_disc(40, (20, 20), 5), cv2.COLOR_GRAY2BGR)
    S = radial_symmetry(img, [5])
    assert np.unravel_index(S.argmax(), S.shape) == (20, 20)
    with pytest.raises(ValueError, match="mode"):
        radial_symmetry(img, [5], mode="up")
    with pytest.raises(ValueError, match="radii"):
        radial_symmetry(img, [0])


@pytest.mark.parametrize("offset", range(8))
def test_the_same_image_gives_the_same_bits_wherever_it_lies_in_memory(offset):
    # cv2.magnitude rounded differently on its SIMD and scalar paths, chosen by the buffer's
    # alignment: the same frame gave values 6e-5 apart from run to run (issue 17).
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (90, 157)).astype(np.uint8)   # odd width: rows straddle SIMD lanes
    reference = radial_symmetry(image, [3, 5])
    buf = np.empty(image.size + 64, np.uint8)
    moved = buf[offset:offset + image.size].reshape(image.shape)
    moved[:] = image
    assert np.array_equal(radial_symmetry(moved, [3, 5]), reference)
    as_float = np.empty(image.size + 16, np.float32)[offset % 4:offset % 4 + image.size].reshape(image.shape)
    as_float[:] = image
    assert np.array_equal(radial_symmetry(as_float, [3, 5]), reference)
