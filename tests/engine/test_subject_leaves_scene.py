"""A rendered person who leaves the picture and comes back (the small scene's frames shifted
sideways, as by a camera panning away): the frames without the person are flagged, none is a
keyframe, and the person is found again, within 5% of the height, after coming back."""
import cv2
import numpy as np

from keypose.engine.analyse import analyse
from keypose.engine.annotate_sim import setup_marks
from keypose.engine.frames import open_frames


def shift(i: int, width: int) -> float:
    """Sideways shift (px) of frame i: out to the right over 30-49 (0.055 of the width a frame,
    a person ~0.2 of their height a frame), gone 50-64, back over 65-84."""
    if 30 <= i < 50:
        return (i - 29) * 0.055 * width
    if 50 <= i < 65:
        return 1.2 * width
    if 65 <= i < 85:
        return (85 - i) * 0.055 * width
    return 0.0


def test_person_leaving_a_rendered_scene_is_flagged_and_found_again(small_scene, tmp_path):
    truth = dict(np.load(small_scene / "truth.npz"))
    src = open_frames(small_scene / "main", fps=float(truth["fps"]))
    w, h = src.size
    folder = tmp_path / "v"
    folder.mkdir()
    dx = np.array([shift(i, w) for i in range(len(src))])
    for i, image in src:
        A = np.float32([[1, 0, dx[i]], [0, 1, 0]])
        # The court beyond the old edge: its edge column repeated (no person in it).
        cv2.imwrite(str(folder / f"{i:05d}.png"), cv2.warpAffine(image, A, (w, h), borderMode=cv2.BORDER_REPLICATE))
    joints_x = truth["joints_2d"][:, :, 0] + dx[:, None]
    gone = np.flatnonzero((joints_x > w + 0.05 * truth["height_px"][:, None]).all(axis=1))
    assert len(gone) >= 15                                  # the constructed case has the person out

    a = analyse(open_frames(folder, fps=float(truth["fps"])), setup_marks(truth, 0), cache_dir=tmp_path / "c",
                pictures=False)
    flagged = set(a.flagged())
    assert set(gone) <= flagged, sorted(set(gone) - flagged)
    for part in ("upper", "lower"):
        ks = a.keyframes(part)
        assert not np.isin(ks.frames, list(flagged)).any()
        assert len(ks.frames) >= 2
    assert any("subject lost" in w for w in a.warnings)
    # Found again once back in the picture (the rest goes on).
    back = np.arange(95, len(src))              # 10 frames (1/3 s) after the return
    head = a.localisation.head[back]
    err = np.linalg.norm(head - truth["joints_2d"][back, 0], axis=1) / truth["height_px"][back]
    assert np.mean(err < 0.05) >= 0.9, np.round(err, 3)
    assert not a.localisation.lost[back].any()
