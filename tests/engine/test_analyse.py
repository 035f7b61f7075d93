"""The analysis stage end to end: constructed videos with known poses, caching, bad input,
and the small synthetic scene's truth."""
import shutil

import cv2
import numpy as np
import pytest

from keypose.engine import Cancelled, EngineError
from keypose.engine.analyse import analyse, load_analysis, localisation_from_points
from keypose.engine.frames import open_frames

BG, SHIRT, SHORTS, SKIN = (140, 90, 50), (40, 40, 200), (60, 30, 20), (150, 190, 230)
HEAD, FEET = np.array([160.0, 60.0]), np.array([[145.0, 250.0], [175.0, 250.0]])
SETUP = {"frame": 0, "head": tuple(HEAD), "l_foot": tuple(FEET[0]), "r_foot": tuple(FEET[1])}


def draw(arms_up: bool, seed: int) -> np.ndarray:
    img = np.zeros((300, 320, 3), np.uint8)
    img[:] = BG
    cv2.circle(img, (160, 60), 14, SKIN, -1)
    cv2.rectangle(img, (138, 78), (182, 150), SHIRT, -1)
    cv2.rectangle(img, (138, 150), (182, 185), SHORTS, -1)
    cv2.line(img, (148, 185), (145, 250), SKIN, 12)
    cv2.line(img, (172, 185), (175, 250), SKIN, 12)
    for sx in (138, 182):
        end = (sx + (sx - 160), 20) if arms_up else (sx + (sx - 160) // 2, 150)
        cv2.line(img, (sx, 85), end, SKIN, 8)
    rng = np.random.default_rng(seed)  # sensor noise differs per frame
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


POSES = np.array([0] * 15 + [1] * 15 + [0] * 15 + [1] * 15)  # arms down / up, repeated


@pytest.fixture
def video(tmp_path):
    folder = tmp_path / "video"
    folder.mkdir()
    for i, up in enumerate(POSES):
        cv2.imwrite(str(folder / f"{i:05d}.png"), draw(bool(up), i))
    return folder


def still_localisation(n, lost=None):
    return localisation_from_points(np.tile(HEAD, (n, 1)), np.tile(FEET, (n, 1, 1)), (320, 300), lost=lost)


class Labels:
    """Progress callback recording the labels it is given."""

    def __init__(self, stop_at=None):
        self.labels, self.stop_at = [], stop_at

    def __call__(self, done, total, label):
        self.labels.append(label)
        return False if self.stop_at is not None and label == self.stop_at else None


def test_keyframes_of_repeated_poses(video, tmp_path):
    src = open_frames(video, fps=25)
    a = analyse(src, SETUP, cache_dir=tmp_path / "cache", localisation=still_localisation(60))
    assert a.n_frames == 60 and a.size == (320, 300) and a.fps == 25
    up = a.upper
    # Both arm poses have an upper keyframe, and each frame is assigned one of its own pose.
    assert set(POSES[up.frames]) == {0, 1}
    np.testing.assert_array_equal(POSES[up.frames[up.assign]], POSES)
    # Legs never move: one or two lower keyframes of its own represent everything.
    assert len(a.lower.own_frames) <= 2 and a.lower.covered.mean() >= 0.95
    assert up.covered.mean() >= 0.95
    # Each part draws on every keyframe: the frames to annotate are the union of the own ones.
    union = np.union1d(up.own_frames, a.lower.own_frames)
    for ks in (up, a.lower):
        np.testing.assert_array_equal(ks.frames, union)
    np.testing.assert_array_equal(a.keyframe_frames(), union)
    assert a.keyframe_parts() == {int(f): [p for p, ks in (("upper", up), ("lower", a.lower)) if f in ks.own_frames]
                                  for f in union}
    # One selection for both parts needs no more frames, and each part still meets alpha.
    s = analyse(src, SETUP, cache_dir=tmp_path / "cache", localisation=still_localisation(60), shared=True,
                pictures=False)
    assert len(s.keyframe_frames()) <= len(union)
    assert set(POSES[s.upper.frames]) == {0, 1}
    assert s.upper.covered.mean() >= 0.95 and s.lower.covered.mean() >= 0.95
    for part in ("upper", "lower"):
        assert "A" not in a.matrices[part] and "B" not in a.matrices[part]      # not kept
        for m in "CD":
            M = np.asarray(a.matrices[part][m])
            assert M.shape == (60, 60) and M.dtype == np.float32 and np.isfinite(M).all()
    # Same pose is near, other pose far, in the upper matrix.
    D = np.asarray(a.matrices["upper"]["D"])
    same = POSES[:, None] == POSES[None, :]
    assert D[same].mean() < 0.5 * D[~same].mean()
    for name, path in a.pictures.items():
        img = cv2.imread(path)
        assert img is not None and img.size, name
    assert not a.warnings and not a.flagged()


def test_second_run_is_loaded_from_the_cache(video, tmp_path):
    src = open_frames(video, fps=25)
    loc = still_localisation(60)
    first = analyse(src, SETUP, cache_dir=tmp_path / "c", localisation=loc)
    rec = Labels()
    again = analyse(src, SETUP, cache_dir=tmp_path / "c", localisation=loc, progress=rec)
    assert rec.labels == ["analysis (cached)"]
    for part in ("upper", "lower"):
        np.testing.assert_array_equal(again.keyframes(part).frames, first.keyframes(part).frames)
        np.testing.assert_array_equal(np.asarray(again.matrices[part]["D"]), first.matrices[part]["D"])
    np.testing.assert_array_equal(again.edgels.points, first.edgels.points)
    # A new alpha reuses the features (no edge element extraction) but selects again.
    rec = Labels()
    other = analyse(src, SETUP, cache_dir=tmp_path / "c", localisation=loc, progress=rec, alpha=0.5)
    assert "edge elements" not in rec.labels and "keyframes" in rec.labels
    assert len(other.upper.frames) <= len(first.upper.frames)
    # A changed input (one frame rewritten) is recomputed.
    cv2.imwrite(str(video / "00003.png"), draw(True, 99))
    rec = Labels()
    analyse(open_frames(video, fps=25), SETUP, cache_dir=tmp_path / "c", localisation=loc, progress=rec)
    assert "edge elements" in rec.labels
    assert load_analysis(tmp_path / "c", "no-such-key") is None


def test_cache_keeps_what_can_be_used_and_no_more(video, tmp_path):
    from keypose.engine.analyse import KEEP_SELECTIONS
    src = open_frames(video, fps=25)
    loc = still_localisation(60)
    cache = tmp_path / "c"
    alphas = [0.95, 0.9, 0.85, 0.8, 0.75, 0.7]
    cache.mkdir()
    (cache / "scratch-0123456789abcdef-count.npy").write_bytes(b"left by a killed run")
    for alpha in alphas:
        analyse(src, SETUP, cache_dir=cache, localisation=loc, alpha=alpha, pictures=False)
    # Only the most recently used selections stay, each whole.
    assert len(list(cache.glob("analysis-*.json"))) == KEEP_SELECTIONS
    assert len(list(cache.glob("keyframes-*.npz"))) == KEEP_SELECTIONS
    assert not list(cache.glob("matrix-*-D.npy"))       # D is not stored: a function of C and beta
    assert not list(cache.glob("scratch-*"))
    for alpha in alphas[-KEEP_SELECTIONS:]:
        rec = Labels()
        analyse(src, SETUP, cache_dir=cache, localisation=loc, alpha=alpha, pictures=False, progress=rec)
        assert rec.labels == ["analysis (cached)"], alpha
    # Another video in the same folder is left alone...
    other = tmp_path / "other"
    shutil.copytree(video, other)
    # (The cache is keyed on content: a byte-identical copy is the same video, so change a frame.)
    cv2.imwrite(str(other / "00007.png"), draw(False, 1007))
    analyse(open_frames(other, fps=25), SETUP, cache_dir=cache, localisation=loc, pictures=False)
    # ...and new features of this video (another set-up) replace its old ones and their selections.
    moved = dict(SETUP, head=(HEAD[0] + 1.0, HEAD[1]))
    analyse(src, moved, cache_dir=cache, localisation=loc, pictures=False)
    assert len(list(cache.glob("features-*.json"))) == 2
    assert len(list(cache.glob("analysis-*.json"))) == 2
    assert len(list(cache.glob("matrix-*-C.npy"))) == 2 * 2
    rec = Labels()
    analyse(open_frames(other, fps=25), SETUP, cache_dir=cache, localisation=loc, pictures=False, progress=rec)
    assert rec.labels == ["analysis (cached)"]


def test_cancel_then_resume(video, tmp_path):
    src = open_frames(video, fps=25)
    loc = still_localisation(60)
    with pytest.raises(Cancelled):
        analyse(src, SETUP, cache_dir=tmp_path / "c", localisation=loc, progress=Labels(stop_at="edge elements"))
    a = analyse(src, SETUP, cache_dir=tmp_path / "c", localisation=loc)
    assert len(a.upper.frames) >= 2


def test_bad_frames_are_flagged_and_never_keyframes(video, tmp_path):
    (video / "00007.png").write_bytes(b"not a png")   # decode failure
    lost = np.zeros(60, bool)
    lost[20:23] = True                                 # subject lost (e.g. occluded)
    for shared in (False, True):
        a = analyse(open_frames(video, fps=25), SETUP, cache_dir=tmp_path / "c",
                    localisation=still_localisation(60, lost=lost), shared=shared)
        assert a.flagged() == {7: ["decode_failure"], 20: ["subject_lost"], 21: ["subject_lost"], 22: ["subject_lost"]}
        assert any("decode failure: 7" in w for w in a.warnings)
        assert any("subject lost: 20, 21, 22" in w for w in a.warnings)
        for part in ("upper", "lower"):
            ks = a.keyframes(part)
            assert not np.isin(ks.frames, [7, 20, 21, 22]).any()
            assert not ks.well[[7, 20, 21, 22]].any()
            # A flagged frame takes the keyframe of its nearest measured neighbour.
            np.testing.assert_array_equal(ks.assign[[20, 21, 22]], ks.assign[[19, 19, 23]])
            for m in "CD":
                assert np.isfinite(np.asarray(a.matrices[part][m])).all()
        assert len(a.edgels[7]) == 0 and len(a.edgels[8]) > 0


def test_short_video_and_bad_setup(video, tmp_path):
    short = tmp_path / "short"
    short.mkdir()
    for i in range(5):
        shutil.copy(video / f"{i:05d}.png", short / f"{i:05d}.png")
    a = analyse(open_frames(short, fps=25), SETUP, cache_dir=tmp_path / "c1", localisation=still_localisation(5))
    assert any("fewer than T = 10" in w for w in a.warnings)
    assert len(a.upper.frames) >= 1
    src = open_frames(video, fps=25)
    with pytest.raises(EngineError, match="outside"):
        analyse(src, dict(SETUP, frame=99), cache_dir=tmp_path / "c2", localisation=still_localisation(60))
    with pytest.raises(EngineError, match="set-up"):
        analyse(src, None, cache_dir=tmp_path / "c3")
    # Marks off the image: the engine's localisation refuses, naming the mark.
    with pytest.raises(EngineError, match="head"):
        analyse(src, dict(SETUP, head=(500.0, -40.0)), cache_dir=tmp_path / "c4")
    # Every frame undecodable: nothing to go on from.
    for f in video.iterdir():
        if f.name != "00000.png":
            f.write_bytes(b"")
    with pytest.raises(EngineError, match="no frame could be measured|decoded"):
        analyse(open_frames(video, fps=25), dict(SETUP), cache_dir=tmp_path / "c5",
                localisation=still_localisation(60, lost=np.r_[True, np.zeros(59, bool)]))


@pytest.mark.slow
def test_small_scene_keyframes_represent_the_truth(small_scene, tmp_path):
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from bench.keyframes import representativeness  # the benchmark's figure (a), numpy only
    from keypose.engine.annotate_sim import setup_marks

    truth = dict(np.load(small_scene / "truth.npz"))
    src = open_frames(small_scene / "main", fps=float(truth["fps"]))
    a = analyse(src, setup_marks(truth, 0), cache_dir=tmp_path / "c")   # engine localisation
    rep = representativeness(truth["joints_2d"], truth["feet_2d"], {"upper": a.upper, "lower": a.lower})
    # 120 frames of a person 80 px tall: most frames' keyframe beats a random frame
    # (the >= 90 % target is measured on the 300-frame 640x360 scene, bench/keyframes.py).
    assert rep["both"]["beats_random_expected"] > 0.8
    assert rep["both"]["median_px"] < 0.05 * np.median(truth["height_px"])
    assert a.annotation_share() < 0.2
