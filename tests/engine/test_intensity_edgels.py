"""Intensity edge elements inside a one-colour subject: constructed images with known edges."""
import numpy as np
import pytest

from keypose.engine.intensity_edgels import intensity_edgels, interior_mask


def one_colour_figure(step=40):
    """A dark 'torso' block (one colour region) with a brighter 'arm' across it.

    Returns the image, the labels (the whole block is region 0) and the arm's rectangle.
    """
    img = np.full((120, 100, 3), 200, np.uint8)            # bright background
    img[20:100, 30:70] = 40                                  # torso, one colour
    img[50:62, 30:70] = 40 + step                            # the arm across it, shaded brighter
    labels = np.full((120, 100), -1, np.int8)
    labels[20:100, 30:70] = 0                                # the colour model sees one region
    return img, labels, (30, 50, 70, 62)


def test_interior_mask_keeps_clear_of_silhouette_and_colour_boundaries():
    lab = np.full((20, 30), -1, np.int8)
    lab[2:18, 2:14] = 0
    lab[2:18, 14:28] = 1
    m = interior_mask(lab, 2)
    assert not m[:, 12:16].any()                             # the 0|1 boundary, 2 px either side
    assert not m[:4].any() and not m[-4:].any()              # the silhouette
    assert m[9, 8] and m[9, 20]


def test_internal_edges_of_a_one_colour_region_are_found_and_directed():
    img, labels, (x0, y0, x1, y1) = one_colour_figure()
    p, t = intensity_edgels(img, labels, (0, 0), spacing=3.0)
    assert len(p) >= 16
    # Every element lies on the arm's top or bottom side (y0 - 0.5 or y1 - 0.5), within 1.5 px.
    d = np.minimum(np.abs(p[:, 1] - (y0 - 0.5)), np.abs(p[:, 1] - (y1 - 0.5)))
    assert (d <= 1.5).all()
    # None on the silhouette (x = 30 / 70, y = 20 / 100): the colour boundaries cover those.
    assert ((p[:, 0] > 31) & (p[:, 0] < 68)).all()
    # Brighter side (the arm) on the left: (ty, -tx) points into the arm.
    left = np.column_stack([t[:, 1], -t[:, 0]])
    probe = np.round(p + 3 * left).astype(int)
    assert (img[probe[:, 1], probe[:, 0], 0] == 40 + 40).all()
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-6)
    # About one element per 3 px along each 40 px side (cells of the spacing).
    top = np.abs(p[:, 1] - (y0 - 0.5)) <= 1.5
    assert 9 <= top.sum() <= 16 and 9 <= (~top).sum() <= 16


@pytest.mark.parametrize("step", [0, 2])
def test_flat_or_faint_shading_gives_no_elements(step):
    img, labels, _ = one_colour_figure(step)
    rng = np.random.default_rng(0)
    noisy = np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8)   # render noise
    p, _ = intensity_edgels(noisy, labels, (0, 0), spacing=3.0)
    assert len(p) == 0


def test_box_past_the_image_border_and_origin_offset():
    img, labels, (x0, y0, x1, y1) = one_colour_figure()
    # The same subject seen through a box whose origin lies 10 px left of the image.
    crop_labels = np.full((120, 60), -1, np.int8)
    crop_labels[:, 10:] = labels[:, :50]                    # box x = -10..50
    p, _ = intensity_edgels(img, crop_labels, (-10, 0), spacing=3.0)
    assert len(p) and ((p[:, 0] >= 31) & (p[:, 0] < 50)).all()


def test_extract_edgels_adds_them_under_their_own_label():
    from keypose.engine.edgels import extract_edgels
    from keypose.engine.regions import learn_regions
    img, _, _ = one_colour_figure(step=12)                  # shading, not a colour of its own
    img[8:20, 42:58] = (140, 170, 220)                      # a skin-coloured head on top
    img[100:108, 32:44] = img[100:108, 56:68] = 250          # shoes
    setup = {"frame": 0, "head": (50.0, 14.0), "l_foot": (38.0, 104.0), "r_foot": (62.0, 104.0)}
    model = learn_regions(img, setup)
    head, feet = np.array([50.0, 14.0]), np.array([[38.0, 104.0], [62.0, 104.0]])
    with_int = extract_edgels(img, model, head, feet, spacing=3.0, intensity=True)
    without = extract_edgels(img, model, head, feet, spacing=3.0, intensity=False)
    extra = with_int.labels == model.n_regions
    assert extra.sum() > 0 and (without.labels < model.n_regions).all()
    assert len(with_int) == len(without) + extra.sum()
    assert (np.abs(with_int.points[extra, 1] - 49.5) <= 1.5).any()  # the arm's top side


def test_by_default_only_a_subject_of_few_colours_gets_them(monkeypatch):
    """One-colour clothing (clothing, skin, shoes: few regions) gets the intensity edges by
    default; a subject whose colours already mark its limbs (more regions than
    INTENSITY_MAX_REGIONS) does not."""
    from keypose.engine import edgels as E
    from keypose.engine.regions import learn_regions
    img, _, _ = one_colour_figure(step=12)
    img[8:20, 42:58] = (140, 170, 220)
    img[100:108, 32:44] = img[100:108, 56:68] = 250
    setup = {"frame": 0, "head": (50.0, 14.0), "l_foot": (38.0, 104.0), "r_foot": (62.0, 104.0)}
    model = learn_regions(img, setup)
    assert model.n_regions <= E.INTENSITY_MAX_REGIONS
    head, feet = np.array([50.0, 14.0]), np.array([[38.0, 104.0], [62.0, 104.0]])
    assert (E.extract_edgels(img, model, head, feet, spacing=3.0).labels == model.n_regions).any()
    monkeypatch.setattr(E, "INTENSITY_MAX_REGIONS", model.n_regions - 1)    # as if it had more colours
    assert not (E.extract_edgels(img, model, head, feet, spacing=3.0).labels == model.n_regions).any()
