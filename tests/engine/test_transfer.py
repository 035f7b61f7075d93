"""Stage 6, joint transfer: constructed figures with known joints, and the small scene.

The constructed figure is a flat-coloured stick person (each colour one region) drawn from a
known pose; its edge elements come straight from the region boundaries, so the frame's true
joints are exactly the pose it was drawn from.
"""
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from keypose.engine import EngineError, Cancelled
from keypose.engine import transfer as T
from keypose.engine.annotations import Annotations
from keypose.engine.frames import open_frames
from keypose.engine.keyframes import KeyframeSet
from keypose.engine.skeleton import J, JOINT_INDEX as JI, L, LINKS, bone_lengths

POSE = {"head": (160, 40), "neck": (160, 62), "r_shoulder": (140, 68), "r_elbow": (126, 100),
        "r_wrist": (118, 132), "l_shoulder": (180, 68), "l_elbow": (196, 98), "l_wrist": (212, 126),
        "pelvis": (160, 130), "r_hip": (150, 132), "r_knee": (145, 175), "r_ankle": (141, 214),
        "l_hip": (170, 132), "l_knee": (178, 175), "l_ankle": (183, 214)}
COLOURS = {1: (40, 60, 200), 2: (150, 190, 230), 3: (60, 160, 60), 4: (200, 120, 40),
           5: (120, 40, 120), 6: (30, 200, 200)}
LOWER_LABELS = (4, 5)
SIZE = (320, 240)


def pose_array(pose=POSE):
    a = np.full((J, 2), np.nan)
    for name, xy in pose.items():
        a[JI[name]] = xy
    return a


def head_feet(joints):
    """Head centre and shoe centres of the drawn figure (shoes just below the ankles)."""
    return joints[JI["head"]].copy(), joints[[JI["l_ankle"], JI["r_ankle"]]] + (0.0, 6.0)


def draw(joints, size=SIZE):
    """(H, W, 3) uint8 picture and (H, W) region labels of a stick figure with these joints."""
    w, h = size
    img = np.full((h, w, 3), 110, np.uint8)
    lab = np.zeros((h, w), np.uint8)

    def P(name):
        return tuple(int(round(v)) for v in joints[JI[name]])

    def paint(fn, label):
        m = np.zeros((h, w), np.uint8)
        fn(m)
        lab[m > 0] = label
    for s in "rl":
        paint(lambda m: cv2.line(m, P(s + "_hip"), P(s + "_knee"), 255, 12), 4)
        paint(lambda m: cv2.line(m, P(s + "_knee"), P(s + "_ankle"), 255, 10), 5)
    torso = np.array([P("r_shoulder"), P("l_shoulder"), P("l_hip"), P("r_hip")], np.int32)
    paint(lambda m: cv2.fillConvexPoly(m, torso, 255), 1)
    paint(lambda m: cv2.circle(m, P("head"), 13, 255, -1), 2)
    for s in "rl":
        paint(lambda m: cv2.line(m, P(s + "_shoulder"), P(s + "_elbow"), 255, 9), 3)
        paint(lambda m: cv2.line(m, P(s + "_elbow"), P(s + "_wrist"), 255, 8), 6)
    for k, c in COLOURS.items():
        img[lab == k] = c
    return img, lab


def labels_of(image):
    lab = np.zeros(image.shape[:2], np.uint8)
    for k, c in COLOURS.items():
        lab[(image == np.array(c, np.uint8)).all(axis=2)] = k
    return lab


def edgels_from_labels(lab, step=3):
    """Directed edge elements of every region boundary, interior on the left, every ``step`` px."""
    pts, tans, labs = [], [], []
    for k in np.unique(lab):
        if k == 0:
            continue
        m = (lab == k).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        for c in contours:
            c = c[:, 0, :].astype(float)
            if len(c) < 8:
                continue
            t = np.roll(c, -2, 0) - np.roll(c, 2, 0)
            t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
            sel = np.arange(0, len(c), step)
            p, t = c[sel], t[sel]
            left = np.round(p + 2.0 * np.column_stack([t[:, 1], -t[:, 0]])).astype(int)
            left[:, 0] = left[:, 0].clip(0, lab.shape[1] - 1)
            left[:, 1] = left[:, 1].clip(0, lab.shape[0] - 1)
            t[m[left[:, 1], left[:, 0]] == 0] *= -1
            pts.append(p)
            tans.append(t)
            labs.append(np.full(len(p), k))
    labs = np.concatenate(labs)
    return SimpleNamespace(points=np.vstack(pts), tangents=np.vstack(tans), labels=labs,
                           part=np.isin(labs, LOWER_LABELS).astype(np.int64))


def figure_edgels(joints):
    img, lab = draw(joints)
    return img, edgels_from_labels(lab)


# ----------------------------------------------------------------------------- alignment
def test_align_head_feet_recovers_a_similarity():
    rng = np.random.default_rng(3)
    head, feet = np.array([100.0, 50.0]), np.array([[90.0, 250.0], [120.0, 248.0]])
    ang, s, t = 0.2, 1.3, np.array([12.0, -7.0])
    M = s * np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    A = T.align_head_feet(head, feet, M @ head + t, feet @ M.T + t)
    pts = rng.uniform(0, 300, (20, 2))
    np.testing.assert_allclose(T.apply_affine(A, pts), pts @ M.T + t, atol=1e-9)
    assert T.align_head_feet(head, np.array([head, head]), head, feet) is None
    assert T.align_head_feet(head, feet, np.array([np.nan, 1.0]), feet) is None


# ----------------------------------------------------------------------------- transfer
def test_transfer_recovers_translation_and_a_moved_limb():
    key = pose_array()
    img_k, ek = figure_edgels(key)
    truth = key + (10.0, 5.0)
    truth[JI["l_wrist"]] += (0.0, -9.0)          # the forearm swings up: only the wrist moves
    img_f, ef = figure_edgels(truth)
    kh, kf = head_feet(key)
    # The localisation is 4 px off in x and 3 in y: the edges must correct it.
    fh, ff = kh + (6.0, 2.0), kf + (6.0, 2.0)
    model = T.keyframe_model(0, img_k, ek, key, kh, kf)
    copy, _ = T.transfer_frame(model, model, img_f, ef, fh, ff, method="copy")
    moved, _ = T.transfer_frame(model, model, img_f, ef, fh, ff, method="transfer")
    err_copy = np.linalg.norm(copy - truth, axis=1)
    err = np.linalg.norm(moved - truth, axis=1)
    assert np.all(err_copy >= 4.9)                # the aligned copy carries the localisation error
    others = np.setdiff1d(np.arange(J), [JI["l_wrist"], JI["l_elbow"]])
    assert np.all(err[others] < 1.0), err
    assert err[JI["l_wrist"]] < 2.0, err
    assert err[JI["l_elbow"]] < 2.0, err


def test_transfer_is_robust_to_wrong_correspondences():
    """Clutter of the wrist's colour near it must not drag the wrist (robust, not a mean)."""
    key = pose_array()
    img_k, ek = figure_edgels(key)
    truth = key + (3.0, 2.0)
    img_f, lab_f = draw(truth)
    cv2.circle(lab_f, (235, 112), 5, 6, -1)       # a blob of forearm colour beside the wrist
    ef = edgels_from_labels(lab_f)
    kh, kf = head_feet(key)
    model = T.keyframe_model(0, img_k, ek, key, kh, kf)
    fh, ff = head_feet(key)                        # localisation 3.6 px off
    out, conf = T.transfer_frame(model, model, None, ef, fh, ff, method="transfer")
    err = np.linalg.norm(out - truth, axis=1)
    assert np.all(err < 1.0), err
    assert np.all((conf > 0) & (conf <= 1))


def test_nearest_link_assigns_points_to_their_segment():
    key = pose_array()
    mid = 0.5 * (key[LINKS[:, 0]] + key[LINKS[:, 1]])   # middle of each link
    np.testing.assert_array_equal(T.nearest_link(mid, key), np.arange(L))


# ----------------------------------------------------------------------------- appearance
def test_ncc_recovers_a_known_subpixel_shift():
    rng = np.random.default_rng(7)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (200, 200, 3)).astype(np.float32), (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    shift = np.array([3.4, -2.6])
    M = np.array([[1.0, 0, shift[0]], [0, 1.0, shift[1]]])
    frame = cv2.warpAffine(base, M, (200, 200), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    key_pts = np.array([[80.0, 90.0], [120.0, 60.0], [100.0, 130.0]])
    A = np.hstack([np.eye(2), np.zeros((2, 1))])
    refined, score, _ = T.refine_ncc(base, (0, 0), A, key_pts, frame, key_pts, half=8, search=6)
    np.testing.assert_allclose(refined, key_pts + shift, atol=0.3)
    assert np.all(score > 0.9)


def test_ncc_does_not_slide_along_a_straight_edge():
    img = np.full((120, 120, 3), 40, np.uint8)
    img[60:] = 200                                   # one horizontal edge: x is not observable
    A = np.hstack([np.eye(2), np.zeros((2, 1))])
    start = np.array([[60.0, 57.0]])
    refined, score, _ = T.refine_ncc(img, (0, 0), A, np.array([[60.0, 60.0]]), img, start, half=6, search=6)
    np.testing.assert_allclose(refined, [[60.0, 60.0]], atol=0.5)   # y found, x kept


def test_ncc_flat_patch_gives_no_evidence():
    img = np.full((80, 80, 3), 90, np.uint8)
    A = np.hstack([np.eye(2), np.zeros((2, 1))])
    p = np.array([[40.0, 40.0]])
    refined, score, _ = T.refine_ncc(img, (0, 0), A, p, img, p + 2, half=5, search=4)
    np.testing.assert_array_equal(refined, p + 2)
    assert score[0] == 0


# ----------------------------------------------------------------------------- limb ratios
def test_limb_ratio_enforcement_moves_the_doubtful_end():
    key = pose_array()
    target = bone_lengths(key)
    bad = key.copy()
    bad[JI["l_wrist"]] += (25.0, 10.0)               # a stray wrist: forearm far too long
    conf = np.full(J, 0.9)
    conf[JI["l_wrist"]] = 0.1
    out = T.enforce_limb_ratios(bad, target, conf, tolerance=0.1)
    ratio = bone_lengths(out) / target
    assert np.all((ratio > 0.9 - 1e-6) & (ratio < 1.1 + 1e-6)), ratio
    # The confident elbow barely moves; the wrist comes back toward the elbow along the forearm.
    assert np.linalg.norm(out[JI["l_elbow"]] - key[JI["l_elbow"]]) < 0.15 * np.linalg.norm(bad[JI["l_wrist"]] - key[JI["l_wrist"]])
    assert np.linalg.norm(out[JI["l_wrist"]] - key[JI["l_wrist"]]) < np.linalg.norm(bad[JI["l_wrist"]] - key[JI["l_wrist"]])
    # Lengths already within the tolerance are left exactly alone.
    np.testing.assert_array_equal(T.enforce_limb_ratios(key, target * 1.05, conf, tolerance=0.1), key)


# ----------------------------------------------------------------------------- missing joints
def test_missing_and_outside_joints_are_nan_with_zero_confidence():
    key = pose_array()
    img_k, ek = figure_edgels(key)
    marked = key.copy()
    marked[JI["r_wrist"]] = np.nan                   # not annotated
    marked[JI["l_knee"]] = (-5.0, 175.0)             # annotated outside the keyframe image
    kh, kf = head_feet(key)
    model = T.keyframe_model(0, img_k, ek, marked, kh, kf)
    # Frame: the figure moved so far left that its right arm leaves the picture.
    truth = key + (-135.0, 0.0)
    img_f, ef = figure_edgels(truth)
    fh, ff = head_feet(truth)
    out, conf = T.transfer_frame(model, model, img_f, ef, fh, ff)
    gone = [JI["r_wrist"], JI["l_knee"]]
    assert np.isnan(out[gone]).all() and np.all(conf[gone] == 0)
    assert truth[JI["r_elbow"], 0] < 0 and np.isnan(out[JI["r_elbow"]]).all() and conf[JI["r_elbow"]] == 0
    present = np.isfinite(out).all(axis=1)
    assert np.all(conf[present] > 0) and present.sum() >= 10
    assert np.all(np.isnan(out) == (conf == 0)[:, None])
    # No keyframe at all for a part: that part is missing.
    out, conf = T.transfer_frame(None, model, img_f, ef, fh, ff)
    assert np.isnan(out[T.UPPER_BODY]).all() and np.all(conf[T.UPPER_BODY] == 0)


# ----------------------------------------------------------------------------- whole video
def _video(tmp_path, poses):
    folder = tmp_path / "video"
    folder.mkdir()
    for i, p in enumerate(poses):
        cv2.imwrite(str(folder / f"{i:05d}.png"), draw(p)[0])
    return open_frames(folder)


def _moving_poses(n=8):
    poses = []
    for i in range(n):
        p = pose_array() + (4.0 * i, 1.0 * np.sin(i))
        p[JI["l_wrist"]] += (0.0, -1.5 * i)           # the left forearm rises steadily
        p[JI["r_ankle"]] += (1.0 * i, 0.0)
        poses.append(p)
    return poses


def _edgels_of(i, image):
    return edgels_from_labels(labels_of(image))


def _kset(frames, assign):
    n = len(assign)
    return KeyframeSet(frames=np.array(frames), assign=np.array(assign), well=np.ones(n, bool),
                       interp=np.zeros(n, bool), beta=1.0, cost=0.0)


def test_transfer_arrays_streams_a_video(tmp_path):
    poses = _moving_poses()
    src = _video(tmp_path, poses)
    n = len(poses)
    hf = [head_feet(p) for p in poses]
    head = np.array([h for h, _ in hf])
    feet = np.array([f for _, f in hf])
    lost = np.zeros(n, bool)
    lost[5] = True
    upper = _kset([0, 6], [0, 0, 0, 0, 1, 1, 1, 1])
    lower = _kset([2], [0] * n)
    ann = Annotations(image_size=SIZE)
    for f in (0, 2, 6):
        ann.set_keyframe(f, poses[f], np.zeros(L, np.int8))
    calls = []
    joints, conf = T.transfer_arrays(src, head, feet, lost, upper, lower, ann, _edgels_of,
                                     progress=lambda d, t, s: calls.append((d, t)))
    assert joints.shape == (n, J, 2) and conf.shape == (n, J)
    assert np.isnan(joints[5]).all() and np.all(conf[5] == 0)
    ok = np.arange(n) != 5
    err = np.linalg.norm(joints[ok] - np.array(poses)[ok], axis=2)
    assert np.nanmax(err) < 3.0, err
    assert np.all(np.isnan(joints) == (conf == 0)[..., None])
    assert calls[-1] == (n, n)
    # Cancelling stops the stage.
    with pytest.raises(Cancelled):
        T.transfer_arrays(src, head, feet, lost, upper, lower, ann, _edgels_of, progress=lambda d, t, s: False)


def test_transfer_arrays_unannotated_keyframe_and_bad_input(tmp_path):
    poses = _moving_poses(4)
    src = _video(tmp_path, poses)
    head = np.array([head_feet(p)[0] for p in poses])
    feet = np.array([head_feet(p)[1] for p in poses])
    lost = np.zeros(4, bool)
    upper = _kset([0, 3], [0, 0, 1, 1])
    lower = _kset([0], [0, 0, 0, 0])
    ann = Annotations(image_size=SIZE)
    ann.set_keyframe(0, poses[0], np.zeros(L, np.int8))       # keyframe 3 is not annotated
    joints, conf = T.transfer_arrays(src, head, feet, lost, upper, lower, ann, _edgels_of)
    assert np.isnan(joints[2:, T.UPPER_BODY]).all() and np.all(conf[2:, T.UPPER_BODY] == 0)
    assert np.isfinite(joints[2:, T.LOWER_BODY]).all() and np.all(conf[2:, T.LOWER_BODY] > 0)
    with pytest.raises(EngineError, match="annotate keyframes 0, 3"):
        T.transfer_arrays(src, head, feet, lost, upper, lower, Annotations(image_size=SIZE), _edgels_of)
    with pytest.raises(EngineError, match="video has 4"):
        T.transfer_arrays(src, head[:3], feet[:3], lost[:3], upper, lower, ann, _edgels_of)
    with pytest.raises(EngineError, match="640x360"):
        T.transfer_arrays(src, head, feet, lost, upper, lower, Annotations(image_size=(640, 360)), _edgels_of)
    with pytest.raises(EngineError, match="method"):
        T.transfer_arrays(src, head, feet, lost, upper, lower, ann, _edgels_of, method="magic")


def test_propose_from_the_nearest_annotated_keyframe(tmp_path):
    poses = _moving_poses()
    src = _video(tmp_path, poses)
    n = len(poses)
    head = np.array([head_feet(p)[0] for p in poses])
    feet = np.array([head_feet(p)[1] for p in poses])
    ann = Annotations(image_size=SIZE)
    for f in (0, 7):
        ann.set_keyframe(f, poses[f], np.zeros(L, np.int8))
    t = np.arange(n, dtype=float)
    D = np.abs(t[:, None] - t[None, :])
    # Frame 2 is nearer to 0 than to 7; a D that says otherwise picks 7 for the upper body.
    near, conf = T.propose_arrays(2, src, head, feet, D, D, ann, _edgels_of)
    assert np.all(np.linalg.norm(near - poses[2], axis=1) < 2.0)
    assert np.all(conf > 0)
    far_copy, _ = T.propose_arrays(2, src, head, feet, -D, D, ann, _edgels_of, method="copy")
    expected = T.apply_affine(T.align_head_feet(*head_feet(poses[7]), head[2], feet[2]), poses[7])
    np.testing.assert_allclose(far_copy[T.UPPER_BODY], expected[T.UPPER_BODY], atol=1e-9)
    with pytest.raises(EngineError, match="frame 9"):
        T.propose_arrays(9, src, head, feet, D, D, ann, _edgels_of)
    lonely = Annotations(image_size=SIZE)
    lonely.set_keyframe(2, poses[2], np.zeros(L, np.int8))
    with pytest.raises(EngineError, match="no other keyframe"):
        T.propose_arrays(2, src, head, feet, D, D, lonely, _edgels_of)


# ----------------------------------------------------------------------------- the small scene
@pytest.fixture(scope="module")
def analysed_small(small_scene, tmp_path_factory):
    from keypose.engine import annotate_sim
    from keypose.engine.analyse import analyse
    truth = dict(np.load(small_scene / "truth.npz"))
    src = open_frames(small_scene / "main")
    an = analyse(src, annotate_sim.setup_marks(truth, 0), cache_dir=tmp_path_factory.mktemp("analysis"),
                 pictures=False)
    return truth, src, an


def _pck(joints, truth, fraction):
    err = np.linalg.norm(joints - truth["joints_2d"], axis=2)
    err = np.where(np.isfinite(err), err, np.inf)          # a missing joint is a miss
    return float((err <= fraction * truth["height_px"][:, None]).mean())


@pytest.mark.slow
def test_small_scene_transfer_accuracy(analysed_small):
    from keypose.engine import annotate_sim
    truth, src, an = analysed_small
    ann = annotate_sim.simulate(truth, an.keyframe_frames())
    joints, conf = T.transfer(src, an, ann)
    n = len(src)
    assert joints.shape == (n, J, 2) and conf.shape == (n, J)
    assert np.all((conf >= 0) & (conf <= 1))
    assert np.all(np.isnan(joints).any(axis=2) == (conf == 0))
    # Measured 97.6% / 88.7% (bench figures are on the 300-frame scene); bands below that.
    assert _pck(joints, truth, 0.10) >= 0.94
    assert _pck(joints, truth, 0.05) >= 0.82
    # On a keyframe the transfer returns (nearly) the annotation itself.
    k = an.keyframe_frames()
    both = [f for f in k if f in an.upper.frames and f in an.lower.frames]
    if both:
        err = np.linalg.norm(joints[both] - ann.joints[[ann.index_of(f) for f in both]], axis=2)
        assert np.nanmedian(err) < 1.0
    copy, _ = T.transfer(src, an, ann, method="copy")
    assert _pck(joints, truth, 0.05) >= _pck(copy, truth, 0.05) - 0.01


@pytest.mark.slow
def test_small_scene_proposals(analysed_small):
    from keypose.engine import annotate_sim
    truth, src, an = analysed_small
    frames = an.keyframe_frames()
    hits = []
    for f in frames[1:-1]:   # each inner keyframe proposed from all the others
        rest = annotate_sim.simulate(truth, [g for g in frames if g != f])
        joints, conf = T.propose(int(f), src, an, rest)
        err = np.linalg.norm(joints - truth["joints_2d"][f], axis=1)
        hits.append(np.where(np.isfinite(err), err, np.inf) <= 0.05 * truth["height_px"][f])
    assert np.mean(hits) >= 0.6
    with pytest.raises(EngineError, match="no other keyframe"):
        T.propose(int(frames[0]), src, an, annotate_sim.simulate(truth, [frames[0]]))


def test_joint_without_correspondences_keeps_the_aligned_copy():
    """A limb whose colour region is absent in the frame gives no evidence: no shift, no error."""
    key = pose_array()
    img_k, ek = figure_edgels(key)
    img_f, lab_f = draw(key + (2.0, 1.0))
    lab_f[lab_f == 6] = 9                          # forearms and hands in a colour the keyframe lacks
    ef = edgels_from_labels(lab_f)
    kh, kf = head_feet(key)
    model = T.keyframe_model(0, img_k, ek, key, kh, kf)
    copy, _ = T.transfer_frame(model, model, None, ef, kh, kf, method="copy")
    moved, conf = T.transfer_frame(model, model, None, ef, kh, kf, method="transfer")
    w = [JI["l_wrist"], JI["r_wrist"]]
    np.testing.assert_allclose(moved[w], copy[w], atol=1e-6)
    assert np.all(conf[w] > 0) and np.all(conf[w] < conf[JI["head"]])
    assert np.linalg.norm(moved[JI["neck"]] - (key[JI["neck"]] + (2.0, 1.0))) < 1.0


def test_candidate_keyframes_rank_by_distance():
    t = np.arange(10, dtype=float)
    D = np.abs(t[:, None] - t[None, :])
    kset = KeyframeSet(frames=np.array([1, 5, 8]), assign=np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 2]),
                       well=np.ones(10, bool), interp=np.zeros(10, bool), beta=2.0, cost=0.0)
    frames, prior = T.candidate_keyframes(kset, D, 2)
    np.testing.assert_array_equal(frames[:, 0], [1, 1, 1, 1, 5, 5, 5, 8, 8, 8])
    np.testing.assert_array_equal(frames[[3, 6, 9], 1], [5, 8, 5])
    np.testing.assert_allclose(prior[3], [1.0, np.exp(-(2 - 2) / 2.0)])   # frame 3: 1 and 5 both 2 away
    np.testing.assert_allclose(prior[9], [1.0, np.exp(-(4 - 1) / 2.0)])
    frames1, prior1 = T.candidate_keyframes(kset, None, 3)
    assert frames1.shape == (10, 1) and np.all(prior1 == 1)


def test_two_keyframes_average_their_annotation_errors():
    key = pose_array()
    img_k, ek = figure_edgels(key)
    kh, kf = head_feet(key)
    off = np.zeros((J, 2))
    off[JI["l_elbow"]] = (2.0, -1.5)               # a click error on one keyframe ...
    a = T.keyframe_model(0, img_k, ek, key + off, kh, kf)
    b = T.keyframe_model(1, img_k, ek, key - off, kh, kf)   # ... and the opposite on its twin
    truth = key + (3.0, 0.0)
    img_f, ef = figure_edgels(truth)
    fh, ff = head_feet(truth)
    one, _ = T.transfer_frame(a, a, img_f, ef, fh, ff, method="transfer")
    both, conf = T.transfer_frame([(a, 1.0), (b, 1.0)], [(a, 1.0), (b, 1.0)], img_f, ef, fh, ff, method="transfer")
    e = JI["l_elbow"]
    assert np.linalg.norm(one[e] - truth[e]) > 2.0
    assert np.linalg.norm(both[e] - truth[e]) < 0.5
    # A zero prior leaves the second keyframe out.
    only_a, _ = T.transfer_frame([(a, 1.0), (b, 0.0)], None, img_f, ef, fh, ff, method="transfer")
    np.testing.assert_allclose(only_a[T.UPPER_BODY], one[T.UPPER_BODY])
