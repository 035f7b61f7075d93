"""The 3D stage end to end: constructed motion with known answers, the small scene, bad input."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import Cancelled, EngineError
from keypose.engine.annotations import Annotations
from keypose.engine.keyframes import KeyframeSet
from keypose.engine.lift import link_directions
from keypose.engine.reconstruct import reconstruct
from keypose.engine.results import REST_DIRECTION, STATUS_NAMES, validate
from keypose.engine.skeleton import J, L, LINKS, bone_lengths, default_limb_lengths
from tests.engine import motion

FPS = 25.0
S = 150.0
CENTRE = np.array([320.0, 180.0])


def smooth_motion(n, seed=0):
    """A known smooth motion about a standing pose (< 0.6 Hz, swings up to 0.5 rad)."""
    return motion.smooth_motion(n, seed, FPS, amplitude=(0.1, 0.5), hz=(0.2, 0.6))


def project(joints):
    return joints[..., :2] * S + CENTRE


def flags(joints):
    dz = joints[:, LINKS[:, 1], 2] - joints[:, LINKS[:, 0], 2]
    return np.where(dz >= 0, 1, -1).astype(np.int8)


def every_few(n, step):
    """A keyframe set: keyframes every ``step`` frames, each frame assigned to the nearest."""
    frames = np.arange(0, n, step)
    assign = np.abs(np.arange(n)[:, None] - frames[None]).argmin(1)
    well = np.abs(np.arange(n) - frames[assign]) <= 1
    return KeyframeSet(frames=frames, assign=assign, well=well, interp=~well, beta=1.0, cost=0.0, T=step)


def annotate(truth, x2, frames):
    ann = Annotations(image_size=(640, 360))
    for f in frames:
        ann.set_keyframe(int(f), x2[f], flags(truth[[f]])[0])
    return ann


def rel(joints):
    return joints - joints[:, [8]]


def scene(n=60, step=6):
    truth = smooth_motion(n)
    x2 = project(truth)
    ks = every_few(n, step)
    return truth, x2, {"upper": ks, "lower": ks}, annotate(truth, x2, ks.frames)


@pytest.mark.parametrize("solver", ["none", "paper", "lsq"])
def test_result_is_complete_valid_and_consistent(solver):
    truth, x2, ks, ann = scene()
    conf = np.ones((60, J))
    conf[30, 4] = 0.0
    x2 = x2.copy()
    x2[30, 4] = np.nan                                # a missing joint in an ordinary frame
    res = reconstruct(x2, conf, ks, ann, solver=solver, fps=FPS)
    validate(res)
    for key in ("joints_3d", "link_quats", "root", "scale", "status", "initial_joints_3d",
                "keyframes_upper", "assign_lower", "limb_lengths", "confidence", "annotated_frames"):
        assert key in res
    assert np.isfinite(res["joints_3d"]).all() and np.isfinite(res["link_quats"]).all()
    assert np.isnan(res["joints_2d"][30, 4]).all() and res["confidence"][30, 4] == 0
    # link_quats rotate the rest direction onto every link of joints_3d.
    rot = Rotation.from_quat(res["link_quats"].reshape(-1, 4), scalar_first=True)
    np.testing.assert_allclose(rot.apply(REST_DIRECTION).reshape(60, L, 3), link_directions(res["joints_3d"]),
                               atol=1e-9)
    np.testing.assert_allclose(res["root"], res["joints_3d"][:, 8])
    np.testing.assert_allclose(bone_lengths(res["joints_3d"]), np.broadcast_to(res["limb_lengths"], (60, L)),
                               rtol=1e-9)
    names = [STATUS_NAMES[s] for s in res["status"]]
    assert names[0] == "control_point"
    assert ("refined" if solver != "none" else "interpolated") in names


def test_exact_data_is_reconstructed_and_refinement_helps():
    truth, x2, ks, ann = scene(n=60, step=10)
    # The motion is built with the table's lengths (lengths= the skeleton known, as in the oracle).
    none = reconstruct(x2, np.ones((60, J)), ks, ann, solver="none", fps=FPS, click_noise=0.0, lengths="table")
    lsq = reconstruct(x2, np.ones((60, J)), ks, ann, solver="lsq", fps=FPS, click_noise=0.0, lengths="table")
    err = lambda res: np.linalg.norm(rel(res["joints_3d"]) - rel(truth), axis=-1).mean()
    # Key poses are exact up to Taylor's scale ambiguity; in between only interpolation errs.
    keys = ks["upper"].frames
    assert np.linalg.norm(rel(none["joints_3d"])[keys] - rel(truth)[keys], axis=-1).mean() < 0.03
    assert err(lsq) < err(none)
    assert err(lsq) < 0.03                           # metres
    # The fit reprojects onto the 2D joints.
    px = lsq["scale"][:, None, None] * lsq["joints_3d"][..., :2] + lsq["principal_point"]
    assert np.median(np.linalg.norm(px - x2, axis=-1)) < 1.0


def test_frames_without_2d_fall_back_to_the_smooth_estimate():
    truth, x2, ks, ann = scene(n=80, step=8)
    conf = np.ones((80, J))
    conf[30:60] = 0.0
    res = reconstruct(np.where(conf[..., None] > 0, x2, np.nan), conf, ks, ann, fps=FPS)
    assert (res["status"][30:60] == STATUS_NAMES.index("missing_2d")).all()
    gap = slice(38, 52)                              # well inside the gap: the prior rules
    drift = np.linalg.norm(rel(res["joints_3d"])[gap] - rel(res["initial_joints_3d"])[gap], axis=-1).mean()
    assert drift < 0.02
    assert np.isfinite(res["joints_3d"]).all()


def test_outlier_frames_are_flagged_and_replaced():
    truth, x2, ks, ann = scene(n=80, step=8)
    rng = np.random.default_rng(5)
    bad = np.array([13, 14, 41, 67])                 # not keyframes
    clean = reconstruct(x2, np.ones((80, J)), ks, ann, fps=FPS, click_noise=0.0)
    x2 = x2.copy()
    x2[bad] = rng.uniform([0, 0], [640, 360], size=(len(bad), J, 2))
    res = reconstruct(x2, np.ones((80, J)), ks, ann, fps=FPS, click_noise=0.0)
    assert (res["status"][bad] == STATUS_NAMES.index("outlier_replaced")).all()
    assert res["outlier"][bad].mean() > 0.9
    err = lambda r: np.linalg.norm(rel(r["joints_3d"])[bad] - rel(truth)[bad], axis=-1).mean()
    assert err(res) < err(clean) + 0.01              # metres: the garbage was not followed


def test_progress_is_reported_and_cancels():
    truth, x2, ks, ann = scene()
    seen = []
    reconstruct(x2, np.ones((60, J)), ks, ann, fps=FPS, progress=lambda d, t, label: seen.append((d, t)))
    assert seen[-1][0] == seen[-1][1] and len(seen) >= 3
    with pytest.raises(Cancelled):
        reconstruct(x2, np.ones((60, J)), ks, ann, fps=FPS, progress=lambda d, t, label: d < 10)


def test_bad_inputs_name_what_is_wrong():
    truth, x2, ks, ann = scene()
    conf = np.ones((60, J))
    with pytest.raises(EngineError, match="unknown solver"):
        reconstruct(x2, conf, ks, ann, solver="magic")
    with pytest.raises(EngineError, match="confidence has shape"):
        reconstruct(x2, conf[:10], ks, ann)
    outside = every_few(60, 6)
    outside.frames = np.append(outside.frames, 75)
    with pytest.raises(EngineError, match="upper keyframe 75 is outside the video"):
        reconstruct(x2, conf, {"upper": outside, "lower": ks["lower"]}, ann)
    unannotated = every_few(60, 5)
    with pytest.raises(EngineError, match="keyframe 5 has no annotation"):
        reconstruct(x2, conf, {"upper": ks["upper"], "lower": unannotated}, ann)
    ann.joints[1, 6] = np.nan
    with pytest.raises(EngineError, match="keyframe 6: joint l_elbow is not marked"):
        reconstruct(x2, conf, ks, ann)
    ann.joints[1, 6] = 0.0
    ann.depth[2, 3] = 0
    with pytest.raises(EngineError, match="keyframe 12: link r_shoulder-r_elbow has no depth flag"):
        reconstruct(x2, conf, ks, ann)
    ann.depth[2, 3] = 1
    ann.limb_lengths = default_limb_lengths()
    ann.limb_lengths[8] = 0.0
    with pytest.raises(EngineError, match="limb length of pelvis-r_hip"):
        reconstruct(x2, conf, ks, ann)


@pytest.mark.slow
def test_small_scene_truth_2d(small_scene):
    """The 120-frame scene: truth 2D + 2 px noise on every frame, annotator on keyframes."""
    from keypose.engine import annotate_sim, keyframes as kf, metrics
    truth = dict(np.load(small_scene / "truth.npz"))
    fps = float(truth["fps"])
    x2 = truth["joints_2d"]
    n = len(x2)
    rng = np.random.default_rng(0)
    sigma = annotate_sim.noise_scale(truth["width"], truth["height"])
    noisy = x2 + rng.normal(scale=sigma, size=x2.shape)
    rel2 = x2 - x2[:, [8]]
    D = np.linalg.norm(rel2[:, None] - rel2[None], axis=-1).mean(-1).astype(np.float32)
    ks = kf.select_keyframes(D, fps=fps)
    ann = annotate_sim.simulate(truth, ks.frames)
    res = reconstruct(noisy, np.ones((n, J)), {"upper": ks, "lower": ks}, ann, fps=fps)
    validate(res)
    cam = truth["joints_cam"]
    assert metrics.bone_length_cv(res["joints_3d"]).max() < 0.005
    pa = np.nanmean(metrics.pa_mpjpe(res["joints_3d"], cam))
    pa0 = np.nanmean(metrics.pa_mpjpe(res["initial_joints_3d"], cam))
    px = lambda X: np.median(np.linalg.norm(res["scale"][:, None, None] * X[..., :2] + res["principal_point"]
                                            - x2, axis=-1))
    # Fitted to the 2D: closer to the true 2D than the smooth estimate, within the noise.
    assert px(res["joints_3d"]) < min(px(res["initial_joints_3d"]), 1.5 * sigma)
    # With independent 2D evidence on every frame, refinement is well under the smooth
    # key-pose interpolation: bench/reconstruct.py --run measured 0.71-0.78 of it on the
    # bench clips (truth 2D + 2 px); this scene 0.73.
    assert pa < 0.85 * pa0, (pa, pa0)
    assert pa < 250.0                                # mm: a human-shaped, roughly right motion


def test_exact_perspective_2d_is_not_rejected_as_outliers(small_scene):
    """The truth's own 2D (a perspective camera) on every frame: what the orthographic model
    cannot fit is the model's error, not outliers (refine.MODEL_ERROR)."""
    from keypose.engine import annotate_sim, keyframes as kf
    truth = dict(np.load(small_scene / "truth.npz"))
    fps = float(truth["fps"])
    x2 = truth["joints_2d"]
    rel2 = x2 - x2[:, [8]]
    D = np.linalg.norm(rel2[:, None] - rel2[None], axis=-1).mean(-1).astype(np.float32)
    ks = kf.select_keyframes(D, fps=fps)
    ann = annotate_sim.simulate(truth, ks.frames)
    res = reconstruct(x2, np.ones((len(x2), J)), {"upper": ks, "lower": ks}, ann, fps=fps)
    assert res["outlier"].mean() < 0.02, res["outlier"].mean()


def test_map_lift_option_reconstructs_exact_data_and_reports_itself():
    truth, x2, ks, ann = scene(n=60, step=10)
    res = reconstruct(x2, np.ones((60, J)), ks, ann, solver="none", fps=FPS, lengths="table", lift="map",
                      click_noise=0.0)
    validate(res)
    assert str(res["lift_method"]) == "map" and res["check_flags"].ndim == 1   # random motion: some doubted
    keys = ks["upper"].frames
    # Clicks declared exact (click_noise 0): the reprojection rules, the prior only breaks ties.
    assert np.linalg.norm(rel(res["joints_3d"])[keys] - rel(truth)[keys], axis=-1).mean() < 0.03
    with pytest.raises(EngineError, match="unknown lift"):
        reconstruct(x2, np.ones((60, J)), ks, ann, lift="magic")


def test_map_lift_with_a_missing_prior_falls_back_to_taylor(tmp_path):
    truth, x2, ks, ann = scene(n=60, step=10)
    with pytest.warns(RuntimeWarning, match="nowhere.npz"):
        res = reconstruct(x2, np.ones((60, J)), ks, ann, solver="none", fps=FPS, lift="map",
                          prior=tmp_path / "nowhere.npz")
    taylor = reconstruct(x2, np.ones((60, J)), ks, ann, solver="none", fps=FPS)
    assert str(res["lift_method"]) == "taylor" and "nowhere.npz" in str(res["lift_warning"])
    np.testing.assert_allclose(res["joints_3d"], taylor["joints_3d"])
