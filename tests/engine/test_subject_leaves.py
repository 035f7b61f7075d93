"""A person who leaves the picture: those frames are flagged, never keyframes, and the analysis
goes on with the rest (the engine's own localisation, a constructed video)."""
import cv2
import numpy as np

from keypose.engine.analyse import analyse
from keypose.engine.frames import open_frames

BG, SHIRT, SHORTS, SKIN = (140, 90, 50), (40, 40, 200), (60, 30, 20), (150, 190, 230)
N = 60
OUT = range(28, 44)     # frames with the person wholly outside the picture


def offset(i: int) -> int:
    if i < 20 or i >= 50:
        return 0
    if i < 28:
        return 45 * (i - 19)          # walks off to the right
    if i < 44:
        return 400                    # gone
    return 60 * (50 - i)              # walks back in


def draw(i: int) -> np.ndarray:
    img = np.zeros((300, 320, 3), np.uint8)
    img[:] = BG
    dx = offset(i)
    arms_up = (i // 8) % 2 == 1
    cx = 160 + dx
    cv2.circle(img, (cx, 60), 14, SKIN, -1)
    cv2.rectangle(img, (cx - 22, 78), (cx + 22, 150), SHIRT, -1)
    cv2.rectangle(img, (cx - 22, 150), (cx + 22, 185), SHORTS, -1)
    cv2.line(img, (cx - 12, 185), (cx - 15, 250), SKIN, 12)
    cv2.line(img, (cx + 12, 185), (cx + 15, 250), SKIN, 12)
    for sx in (cx - 22, cx + 22):
        end = (sx + (sx - cx), 20) if arms_up else (sx + (sx - cx) // 2, 150)
        cv2.line(img, (sx, 85), end, SKIN, 8)
    rng = np.random.default_rng(i)
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


def test_frames_without_the_person_are_flagged_and_the_rest_goes_on(tmp_path):
    folder = tmp_path / "v"
    folder.mkdir()
    for i in range(N):
        cv2.imwrite(str(folder / f"{i:05d}.png"), draw(i))
    setup = {"frame": 0, "head": (160.0, 60.0), "l_foot": (175.0, 250.0), "r_foot": (145.0, 250.0)}
    a = analyse(open_frames(folder, fps=25), setup, cache_dir=tmp_path / "c", pictures=False)
    flagged = set(a.flagged())
    assert set(OUT) <= flagged, sorted(set(OUT) - flagged)
    for part in ("upper", "lower"):
        ks = a.keyframes(part)
        assert not np.isin(ks.frames, list(OUT)).any()
        assert len(ks.frames) >= 2            # arms up and down, before and after
    assert any("subject lost" in w for w in a.warnings)
