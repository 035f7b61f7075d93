"""Verification picture composition (pure numpy/OpenCV: no Blender needed)."""
import numpy as np
import pytest

from keypose.runner import compose
from keypose.engine.skeleton import J


def test_draw_joints_marks_each_joint_and_skips_missing_ones():
    img = np.zeros((120, 160, 3), np.uint8)
    joints = np.column_stack([np.linspace(10, 150, J), np.linspace(10, 110, J)])
    joints[4] = np.nan
    out = compose.draw_joints(img, joints, confidence=np.r_[np.ones(J - 1), 0.0])
    assert img.max() == 0                                   # the input is left alone
    for j in range(J):
        if j == 4:
            continue
        x, y = np.round(joints[j]).astype(int)
        assert out[y, x].max() == 255                       # a white dot on every marked joint
    x, y = np.round(joints[J - 1]).astype(int)
    ring = out[y - 7:y + 8, x - 7:x + 8]
    assert ((ring[..., 2] > 200) & (ring[..., 0] < 60)).any()   # red ring: low confidence


def test_side_by_side_and_contact_sheet_sizes():
    a = np.full((180, 320, 3), 10, np.uint8)
    b = np.full((90, 160, 3), 200, np.uint8)
    tile = compose.side_by_side([a, None, b], 180)
    assert tile.shape == (180, 640, 3)
    assert tile[:, :320].max() == 10 and tile[:, 320:].min() == 200
    sheet = compose.contact_sheet([tile] * 5, columns=2, width=800)
    assert sheet.shape == (3 * round(180 * 400 / 640), 800, 3)   # 3 rows of 400 px wide cells
    with pytest.raises(ValueError):
        compose.contact_sheet([])


def test_over_background_uses_alpha():
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[0, 0] = (0, 0, 255, 255)
    out = compose.over_background(rgba, colour=(1, 2, 3))
    assert tuple(out[0, 0]) == (0, 0, 255) and tuple(out[1, 1]) == (1, 2, 3)
