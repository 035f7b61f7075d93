"""Subject localisation: constructed sequences with known head and feet, and the small scene."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from keypose.engine import Cancelled, EngineError
from keypose.engine import localise as L
from keypose.engine.frames import open_frames

SKIN, HAIR, SHIRT, SHORTS = (110, 150, 215), (30, 40, 70), (160, 70, 30), (60, 60, 60)
WHITE, GRASS = (245, 245, 245), (50, 140, 60)


def walker(t, size=(320, 180), height=100.0, seed=0):
    """A stick figure walking right on grass, with white court lines.

    Skin head with a hair cap, skin limbs, white shoes; the feet swing past each other every
    12 frames.  Returns the BGR image, the head centre (2,) and the shoe centres (2, 2)
    (left, right) in pixels.
    """
    w, h = size
    rng = np.random.default_rng(seed + t)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = GRASS
    img = np.clip(img.astype(int) + rng.integers(-6, 7, img.shape), 0, 255).astype(np.uint8)
    cv2.line(img, (0, int(h * 0.9)), (w, int(h * 0.9)), WHITE, 2)
    cv2.line(img, (int(w * 0.8), 0), (int(w * 0.8), h), WHITE, 2)
    H = height
    cx, ground, phase = 0.25 * w + 1.2 * t, 0.85 * h, 2 * np.pi * t / 24.0
    hip = np.array([cx, ground - 0.53 * H])
    neck = np.array([cx, ground - 0.82 * H])
    head = np.array([cx + 0.01 * H * np.sin(phase), ground - 0.935 * H + 0.01 * H * abs(np.sin(phase))])
    swing = 0.18 * H * np.sin(phase)
    feet = np.array([[cx + swing, ground - 0.03 * H], [cx - swing, ground - 0.03 * H]])
    feet[0, 1] -= 0.03 * H * max(0, np.sin(phase))
    feet[1, 1] -= 0.03 * H * max(0, -np.sin(phase))

    def P(p):
        return int(round(p[0])), int(round(p[1]))
    th = max(2, int(0.05 * H))
    for f in feet:
        knee = (hip + f) / 2 + [0.02 * H, 0]
        cv2.line(img, P(hip), P(knee), SKIN, th)
        cv2.line(img, P(knee), P(f), SKIN, th)
    cv2.line(img, P(hip), P(neck), SHIRT, int(0.18 * H))
    cv2.rectangle(img, P(hip - [0.09 * H, 0.02 * H]), P(hip + [0.09 * H, 0.1 * H]), SHORTS, -1)
    for s in (-1, 1):
        cv2.line(img, P(neck), P(neck + [s * 0.25 * H, 0.3 * H]), SKIN, th)
    r = 0.065 * H
    cv2.circle(img, P(head), int(round(r)), SKIN, -1, cv2.LINE_AA)
    cv2.ellipse(img, P(head - [0, 0.3 * r]), (int(r), int(0.75 * r)), 0, 180, 360, HAIR, -1, cv2.LINE_AA)
    for f in feet:
        cv2.ellipse(img, P(f), (int(round(0.06 * H)), int(round(0.03 * H))), 0, 0, 360, WHITE, -1, cv2.LINE_AA)
    return img, head, feet


N_FRAMES, SETUP_FRAME = 72, 6
OCCLUDED, BROKEN = range(40, 44), 60


def _write(folder: Path, damage: bool):
    heads, feet, heights = [], [], []
    for t in range(N_FRAMES):
        H = 100.0 * (1 + 0.25 * t / N_FRAMES)  # the camera zooms in by 25%
        img, head, f = walker(t, height=H)
        if damage and t in OCCLUDED:  # something the colour of the grass hides the head
            c = np.round(head).astype(int)
            cv2.rectangle(img, tuple(c - 12), tuple(c + 12), GRASS, -1)
        cv2.imwrite(str(folder / f"{t:05d}.png"), img)
        heads.append(head), feet.append(f), heights.append(H)
    if damage:
        (folder / f"{BROKEN:05d}.png").write_bytes(b"this frame does not decode")
    return np.array(heads), np.array(feet), np.array(heights)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    folder = tmp_path_factory.mktemp("walk")
    return (folder, *_write(folder, damage=False))


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    folder = tmp_path_factory.mktemp("damaged")
    return (folder, *_write(folder, damage=True))


def _setup(heads, feet, frame=SETUP_FRAME):
    return {"frame": frame, "head": tuple(heads[frame]), "l_foot": tuple(feet[frame, 0]),
            "r_foot": tuple(feet[frame, 1])}


def _check_shapes(loc, n):
    assert loc.head.shape == (n, 2) and loc.feet.shape == (n, 2, 2) and loc.bbox.shape == (n, 4)
    assert loc.confidence.shape == (n,) and loc.lost.shape == (n,) and loc.lost.dtype == bool
    for a in (loc.head, loc.feet, loc.bbox, loc.confidence, loc.scale):
        assert np.isfinite(a).all()
    assert ((loc.confidence >= 0) & (loc.confidence <= 1)).all()


def test_walker_head_and_feet_within_5_percent(walk):
    folder, heads, feet, heights = walk
    loc = L.localise(open_frames(folder), _setup(heads, feet))
    _check_shapes(loc, N_FRAMES)
    err_head = np.linalg.norm(loc.head - heads, axis=1) / heights
    err_feet = np.linalg.norm(loc.feet - feet, axis=2) / heights[:, None]
    assert err_head.max() < 0.05
    # Per foot, so a left/right swap where the feet pass each other would fail.
    assert err_feet.max() < 0.05
    assert not loc.lost.any()
    assert loc.feet_lost.mean() <= 0.05  # a foot may vanish where the feet merge into one blob
    # The bounding box holds head and feet; the scale follows the zoom.
    pts = np.concatenate([heads[:, None], feet], axis=1)
    assert (pts[..., 0] >= loc.bbox[:, None, 0]).all() and (pts[..., 0] <= loc.bbox[:, None, 2]).all()
    assert (pts[..., 1] >= loc.bbox[:, None, 1]).all() and (pts[..., 1] <= loc.bbox[:, None, 3]).all()
    assert np.abs(loc.scale / heights - 1).max() < 0.15
    assert loc.scale[-10:].mean() > 1.1 * loc.scale[:10].mean()


def test_occlusion_and_undecodable_frame_are_flagged_and_filled(damaged):
    folder, heads, feet, heights = damaged
    loc = L.localise(open_frames(folder), _setup(heads, feet))
    _check_shapes(loc, N_FRAMES)
    for t in list(OCCLUDED) + [BROKEN]:
        assert loc.head_lost[t] and loc.lost[t] and loc.confidence[t] == 0
    assert loc.feet_lost[BROKEN].all()
    # Filled in from the neighbours: the walk is smooth, so the fill is close.
    err_head = np.linalg.norm(loc.head - heads, axis=1) / heights
    assert err_head.max() < 0.05
    others = np.setdiff1d(np.arange(N_FRAMES), list(OCCLUDED) + [BROKEN])
    assert loc.lost[others].mean() < 0.1
    assert np.median(loc.confidence[others]) > 0.5


def test_learn_and_detect_on_one_frame():
    img, head, feet = walker(10)
    model = L.learn_head_feet(img, {"frame": 10, "head": head, "l_foot": feet[0], "r_foot": feet[1]})
    assert model.height == pytest.approx(100.0, rel=0.05)  # marks x body proportions
    c = L.detect_candidates(img, model, model.height)
    assert np.linalg.norm(c.head[0] - head) < 1.5
    assert np.isnan(c.head[~(c.head_score > 0)]).all()
    best_two = c.feet[np.argsort(-c.feet_score)[:2]]
    for f in feet:
        assert np.linalg.norm(best_two - f, axis=1).min() < 2.5
    # A window holding only the head finds the head and no foot there.
    win = (head[0] - 20, head[1] - 20, head[0] + 20, head[1] + 20)
    cw = L.detect_candidates(img, model, model.height, window=win)
    assert np.linalg.norm(cw.head[0] - head) < 1.5
    assert (cw.feet_score < 0.5).all()


def _cands(head_tracks, feet_tracks=None, k=4, scale=100.0):
    """FrameCandidates from per-frame lists of (x, y, score)."""
    out = []
    for t, hs in enumerate(head_tracks):
        c = L.FrameCandidates.empty(scale, k)
        for j, (x, y, s) in enumerate(hs):
            c.head[j], c.head_score[j] = (x, y), s
        for j, (x, y, s) in enumerate(feet_tracks[t] if feet_tracks else []):
            c.feet[j], c.feet_score[j] = (x, y), s
        out.append(c)
    return out


def test_track_prefers_the_consistent_path_over_strong_outliers():
    rng = np.random.default_rng(3)
    T = 40
    truth = np.stack([100 + 2.0 * np.arange(T), 50 + 0.5 * np.arange(T)], axis=1)
    heads, feet = [], []
    for t in range(T):
        hs = [(truth[t, 0], truth[t, 1], 0.7)]
        if t % 3 == 0:  # a stronger blob far away, somewhere new each time
            hs.insert(0, (rng.uniform(0, 300), rng.uniform(0, 40), 1.0))
        heads.append([] if t == 20 else hs)  # frame 20: nothing found at all
        feet.append([(truth[t, 0] - 10, 130, 0.8), (truth[t, 0] + 10, 135, 0.8)])
    setup = {"frame": 0, "head": truth[0], "l_foot": (truth[0, 0] - 10, 130), "r_foot": (truth[0, 0] + 10, 135)}
    loc = L.track(_cands(heads, feet), setup)
    assert np.abs(loc.head - truth).max() < 1e-6  # frame 20 is interpolated exactly
    assert loc.head_lost[20] and loc.lost[20] and loc.head_lost.sum() == 1
    assert np.allclose(loc.feet[:, 0, 0], truth[:, 0] - 10) and np.allclose(loc.feet[:, 1, 0], truth[:, 0] + 10)


def test_track_keeps_foot_identity_when_feet_cross():
    T = 30
    x_left = 100 + 3.0 * np.arange(T)       # left foot walks right
    x_right = np.full(T, 145.0)             # right foot planted
    feet = []
    for t in range(T):
        pts = [(x_left[t], 150, 0.9), (x_right[t], 150, 0.9)]
        if abs(x_left[t] - x_right[t]) < 5:
            pts = [((x_left[t] + x_right[t]) / 2, 150, 0.9)]  # merged into one blob
        feet.append(sorted(pts))             # candidate order says nothing about identity
    heads = [[(120 + 1.5 * t, 60, 0.9)] for t in range(T)]
    setup = {"frame": 0, "head": (120, 60), "l_foot": (100, 150), "r_foot": (145, 150)}
    loc = L.track(_cands(heads, feet), setup)
    assert np.abs(loc.feet[:, 0, 0] - x_left).max() < 5
    assert np.abs(loc.feet[:, 1, 0] - x_right).max() < 5


def test_track_keeps_foot_sides_when_feet_meet_and_part_again():
    # The feet close together slowly, stand merged in one blob for 10 frames and part on the
    # sides they came from (a closing step).  Holding both feet at the blob with their
    # approach velocities would send each out on the other's side.
    approach, together, part = 10, 10, 10
    half = np.concatenate([8 - 0.5 * np.arange(approach), np.full(together, 3.0),
                           3 + 1.0 * np.arange(1, part + 1)])     # half the separation, px
    T = len(half)
    xl, xr = 115 - half, 115 + half
    feet = []
    for t in range(T):
        pts = [(xl[t], 150, 0.9), (xr[t], 151, 0.9)]
        if 2 * half[t] < 2 * L.FOOT_RADIUS * 100:       # closer than a shoe's width: one blob
            pts = [(115, 150.5, 0.9)]
        feet.append(pts[::-1])                          # candidate order says nothing
    heads = [[(115, 60, 0.9)] for _ in range(T)]
    setup = {"frame": 0, "head": (115, 60), "l_foot": (xl[0], 150), "r_foot": (xr[0], 151)}
    loc = L.track(_cands(heads, feet), setup)
    assert np.abs(loc.feet[:, 0, 0] - xl).max() < 4
    assert np.abs(loc.feet[:, 1, 0] - xr).max() < 4


def test_hidden_foot_is_not_extrapolated_far_at_constant_speed():
    # The right foot swings at 3 px a frame, stops while hidden (frames 8-19) and is seen
    # again where it stopped; from then on a stray blob also sits where constant speed
    # through the gap would have led.  Velocity dies out while unseen, so the foot is
    # re-acquired where it is, not on the stray.
    T, hide = 30, range(8, 20)
    xr = np.minimum(150 + 3.0 * np.arange(T), 150 + 3.0 * 10)
    feet = []
    for t in range(T):
        pts = [(100, 150, 0.9)]
        if t not in hide:
            pts.append((xr[t], 150, 0.9))
        if t > hide[-1]:
            pts.append((150 + 3.0 * (hide[-1] + 1), 150, 0.9))
        feet.append(pts)
    heads = [[(125, 60, 0.9)] for _ in range(T)]
    setup = {"frame": 0, "head": (125, 60), "l_foot": (100, 150), "r_foot": (150, 150)}
    loc = L.track(_cands(heads, feet), setup)
    seen = np.array([t not in hide for t in range(T)])
    assert np.abs(loc.feet[seen, 1, 0] - xr[seen]).max() < 1e-6
    assert loc.feet_lost[list(hide), 1].all() and not loc.feet_lost[seen].any()
    assert np.abs(loc.feet[:, 0, 0] - 100).max() < 1e-6


def test_setup_marks_outside_the_image(walk):
    folder, heads, feet, _ = walk
    setup = _setup(heads, feet)
    setup["l_foot"] = (400.0, 10.0)
    with pytest.raises(EngineError, match=r"l_foot.*frame 6"):
        L.localise(open_frames(folder), setup)
    with pytest.raises(EngineError, match="set-up frame 99"):
        L.localise(open_frames(folder), {**_setup(heads, feet), "frame": 99})


def test_progress_and_cancel(walk):
    folder, heads, feet, _ = walk
    seen = []

    def stop_half_way(done, total, label):
        seen.append(done)
        return done < total // 2
    with pytest.raises(Cancelled):
        L.localise(open_frames(folder), _setup(heads, feet), progress=stop_half_way)
    assert seen[0] == 0 and max(seen) < N_FRAMES


def test_cache_reused_only_for_the_same_input(walk, tmp_path):
    folder, heads, feet, _ = walk
    cache = tmp_path / "loc.npz"
    calls = []
    first = L.localise(open_frames(folder, frames=(0, 30)), _setup(heads, feet), cache=cache)
    again = L.localise(open_frames(folder, frames=(0, 30)), _setup(heads, feet), cache=cache,
                       progress=lambda *a: calls.append(a))
    assert cache.exists() and not calls  # no frame was read the second time
    for name, value in first.arrays().items():
        assert np.array_equal(value, getattr(again, name)), name
    moved = _setup(heads, feet)
    moved["head"] = (heads[SETUP_FRAME, 0] + 1, heads[SETUP_FRAME, 1])
    L.localise(open_frames(folder, frames=(0, 30)), moved, cache=cache, progress=lambda *a: calls.append(a))
    assert calls  # another set-up: computed afresh


def _scene_accuracy(folder: Path, setup_frame: int):
    """Shares of frames with the head and each foot within 5% of the person's height."""
    truth = dict(np.load(folder / "truth.npz"))
    try:
        from keypose.engine.annotate_sim import setup_marks
        setup = setup_marks(truth, setup_frame)
    except ImportError:
        f = setup_frame
        setup = {"frame": f, "head": tuple(truth["joints_2d"][f, 0]),
                 "l_foot": tuple(truth["feet_2d"][f, 0]), "r_foot": tuple(truth["feet_2d"][f, 1])}
    src = open_frames(folder / "main", fps=float(truth["fps"]))
    loc = L.localise(src, setup)
    n = len(src)
    _check_shapes(loc, n)
    H = truth["height_px"][:n]
    head_ok = np.linalg.norm(loc.head - truth["joints_2d"][:n, 0], axis=1) < 0.05 * H
    feet_ok = np.linalg.norm(loc.feet - truth["feet_2d"][:n], axis=2) < 0.05 * H[:, None]
    return head_ok.mean(), feet_ok[:, 0].mean(), feet_ok[:, 1].mean()


def _fixture_or_skip(request, name, *args):
    pytest.importorskip("bpy")
    try:
        value = request.getfixturevalue(name)
    except pytest.FixtureLookupError:
        pytest.skip(f"no {name} fixture (scenes/ not built here)")
    return Path(value(*args) if args else value)


@pytest.mark.slow
def test_small_scene_within_5_percent_in_95_percent_of_frames(request):
    folder = _fixture_or_skip(request, "small_scene")
    assert min(_scene_accuracy(folder, 0)) >= 0.95


@pytest.mark.slow
def test_racket_and_noise_scene_with_setup_mid_sequence(request):
    # A racket in the hand (a round, pale blob like a shoe) and image noise; the set-up
    # frame in the middle, so the path is found backwards as well as forwards.
    folder = _fixture_or_skip(request, "scene_factory", "--bvh", "scenes/motion/cmu_002_07.bvh", "--frames",
                              "0:120", "--size", "320x180", "--camera", "broadcast", "--racket", "--noise", "4")
    assert min(_scene_accuracy(folder, 60)) >= 0.95
