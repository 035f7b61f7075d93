"""The keyframe selection does not collapse when many frames are flagged (the tai-chi case),
and says why whenever one keyframe is chosen for a clip of a moving person."""
import numpy as np
import pytest

from keypose.engine.analyse import analyse, localisation_from_points
from keypose.engine.annotate_sim import setup_marks
from keypose.engine.frames import open_frames
from keypose.engine.keyframes import choose_beta, select_keyframes
from keypose.engine.selection_checks import collapse_warnings


def test_choose_beta_ignores_flagged_frames():
    # A steady motion: C grows with the time between frames; flagged frames sit at the cap.
    t = np.arange(200.0)
    C = np.abs(t[:, None] - t[None, :]) / 200.0
    valid = np.ones(200, bool)
    valid[::4] = False
    valid[100:140] = False
    C[~valid] = C[:, ~valid] = 1.0
    clean = choose_beta(np.abs(t[:, None] - t[None, :]) / 200.0)
    assert choose_beta(C) == 1.0                       # what the flagged frames did to beta
    assert choose_beta(C, valid=valid) == pytest.approx(clean)


def test_one_keyframe_for_a_moving_person_is_explained():
    t = np.arange(100.0)
    C = np.abs(t[:, None] - t[None, :]) / 100.0
    valid = np.ones(100, bool)
    one = select_keyframes(C, beta=2.0)
    assert len(one.frames) == 1
    (msg,) = collapse_warnings({"upper": one}, {"upper": C}, valid, 25.0, beta_given=True)
    assert "one keyframe" in msg and "lower beta" in msg
    valid[:30] = False
    (msg,) = collapse_warnings({"upper": one}, {"upper": C}, valid, 25.0)
    assert "30 of 100 frames are flagged" in msg and "set-up frame" in msg
    # A still subject: one keyframe is right, nothing to say.
    noise = np.random.default_rng(0).uniform(0.0, 0.01, (100, 100))
    still = 0.5 * (noise + noise.T)
    np.fill_diagonal(still, 0.0)
    ks = select_keyframes(still, beta=0.5)
    assert collapse_warnings({"upper": ks}, {"upper": still}, np.ones(100, bool), 25.0) == []
    # Several keyframes: nothing to say.
    many = select_keyframes(C)
    assert len(many.frames) > 1 and collapse_warnings({"upper": many}, {"upper": C}, np.ones(100, bool), 25.0) == []


def test_flagged_frames_do_not_collapse_the_selection(small_scene, tmp_path):
    """The tai-chi case on a scene: the subject lost on a third of the frames (every 4th and a
    20-frame stretch), as a set-up frame showing the head from behind did on real footage."""
    truth = dict(np.load(small_scene / "truth.npz"))
    n, fps = len(truth["frames"]), float(truth["fps"])
    lost = np.zeros(n, bool)
    lost[::4] = True
    lost[40:60] = True
    loc = localisation_from_points(truth["joints_2d"][:, 0], truth["feet_2d"], (int(truth["width"]), int(truth["height"])),
                                   lost=lost)
    a = analyse(open_frames(small_scene / "main", fps=fps), setup_marks(truth, 1), cache_dir=tmp_path / "c",
                localisation=loc, pictures=False)
    seconds_of_motion = (~lost).sum() / fps
    for part in ("upper", "lower"):
        ks = a.keyframes(part)
        assert len(ks.own_frames) > seconds_of_motion, (part, ks.frames, a.beta)
        assert not np.isin(ks.frames, np.flatnonzero(lost)).any()
        # beta comes from the measured frames, far below the cap the flagged frames sit at
        assert a.beta[part] < 0.5 * float(np.asarray(a.matrices[part]["C"]).max())
    assert not any("one keyframe" in w for w in a.warnings)
