"""Metrics and the scoring command on constructed cases with known answers."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import EngineError, evaluate as ev, metrics as M, results
from keypose.engine.skeleton import J, JOINT_INDEX, JOINT_NAMES, LINKS, ROOT, default_limb_lengths

ROOT_DIR = Path(__file__).resolve().parents[2]
PELVIS_CAM = np.array([0.4, 0.2, 14.0])     # person ~14 m in front of a broadcast camera
PELVIS_REF = np.array([-0.3, 0.1, 11.0])


def random_poses(n, rng, planar=False):
    """(n, J, 3) pelvis-relative poses of the default skeleton with random link directions."""
    lengths = default_limb_lengths()
    dirs = rng.normal(size=(n, len(LINKS), 3))
    dirs[..., 1] -= 1.5  # mostly upright-ish
    if planar:
        dirs[..., 2] = 0.0
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    joints = np.zeros((n, J, 3))
    for i, (p, c) in enumerate(LINKS):
        joints[:, c] = joints[:, p] + lengths[i] * dirs[:, i]
    return joints


def project(K, x):
    h = np.einsum("nab,njb->nja", K, x)
    return h[..., :2] / h[..., 2:3]


def make_truth(rel, rng, fps=30.0, size=(640, 360), ref_angle_deg=75.0):
    """A consistent truth dict around pelvis-relative camera-frame poses ``rel (N, J, 3)``.

    The main camera's orientation varies per frame (a panning camera); the reference camera
    sits ``ref_angle_deg`` away about the vertical.  Projections are computed from the
    camera-frame joints, so every array agrees with every other exactly.
    """
    n = rel.shape[0]
    w, h = size
    f = 2.0 * w  # a long lens
    K = np.tile(np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]), (n, 1, 1))
    K_ref = K.copy()
    R = Rotation.from_rotvec(rng.normal(scale=0.3, size=(n, 3))).as_matrix()
    R_rel = Rotation.from_euler("y", ref_angle_deg, degrees=True).as_matrix()
    R_ref = np.einsum("ab,nbc->nac", R_rel, R)
    cam = rel + PELVIS_CAM
    cam_ref = np.einsum("ab,njb->nja", R_rel, rel) + PELVIS_REF
    t = PELVIS_CAM - np.einsum("nab,b->na", R, np.zeros(3))
    world = np.einsum("nba,njb->nja", R, cam - t[:, None])
    t_ref = PELVIS_REF - np.einsum("nab,nb->na", R_ref, world[:, ROOT])
    j2 = project(K, cam)
    return {
        "joint_names": np.array(JOINT_NAMES), "joints_world": world, "joints_cam": cam,
        "joints_cam_ref": cam_ref, "joints_2d": j2, "joints_2d_ref": project(K_ref, cam_ref),
        "visible": rng.random((n, J)) > 0.1, "K": K, "R": R, "t": t, "K_ref": K_ref, "R_ref": R_ref,
        "t_ref": t_ref, "feet_2d": j2[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]]] + [0, 4],
        "height_px": np.full(n, f * 1.70 / PELVIS_CAM[2]), "fps": np.float64(fps),
        "width": np.int64(w), "height": np.int64(h),
    }


def result_from(joints_3d, joints_2d, annotated=(0,), **extra):
    return {"joint_names": np.array(JOINT_NAMES), "joints_3d": np.asarray(joints_3d, float),
            "joints_2d": np.asarray(joints_2d, float), "annotated_frames": np.array(annotated), **extra}


@pytest.fixture
def rng():
    return np.random.default_rng(7)  # fixed seed: poses only, no threshold depends on it


@pytest.fixture
def truth(rng):
    return make_truth(random_poses(40, rng), rng)


def test_identical_inputs_give_zero(truth):
    out = ev.evaluate(truth, result_from(truth["joints_cam"], truth["joints_2d"], annotated=[0, 10, 20, 10]))
    for key in ("pa_mpjpe_mm", "mpjpe_mm", "error_2d_px", "ref_error_height", "ref_error_px",
                "accel_error_mm_per_frame2", "accel_error_m_per_s2", "bone_cv_mean", "bone_cv_max"):
        assert out[key] == pytest.approx(0.0, abs=1e-6), key
    assert out["global_scale"] == pytest.approx(1.0)
    assert out["pck_5"] == out["pck_10"] == out["ref_pck_5"] == 1.0
    assert out["depth_order_accuracy"] == 1.0 and out["depth_order_links_counted"] > 0
    assert out["annotated_frames"] == 3 and out["annotated_share"] == pytest.approx(3 / 40)
    json.dumps(out)  # JSON-ready: no numpy scalars, no NaN
    assert "nan" not in json.dumps(out).lower()


def test_similarity_transform_of_a_planar_pose_has_known_errors(rng):
    # Poses in the plane z = const: an in-plane rotation by phi about the camera axis,
    # a scale and a shift.  Procrustes undoes it exactly; the pelvis-aligned global-scale
    # fit finds scale cos(phi)/s and leaves |x| sin(phi) at each joint (|cos R u - u| = sin).
    rel = random_poses(30, rng, planar=True)
    truth = make_truth(rel, rng)
    phi, s = np.radians(25.0), 0.37
    Rz = Rotation.from_euler("z", phi).as_matrix()
    pred = s * np.einsum("ab,njb->nja", Rz, rel) + np.array([3.0, -1.0, 5.0])
    out = ev.evaluate(truth, result_from(pred, truth["joints_2d"]))
    assert out["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert out["global_scale"] == pytest.approx(np.cos(phi) / s)
    radius = np.linalg.norm(np.delete(rel, ROOT, axis=1), axis=-1)
    assert out["mpjpe_mm"] == pytest.approx(1000 * np.sin(phi) * radius.mean())
    assert out["error_2d_px"] == pytest.approx(0.0)


def test_any_3d_similarity_gives_zero_pa_mpjpe(truth):
    Rg = Rotation.from_euler("xyz", [40, -70, 15], degrees=True).as_matrix()
    pred = 2.5 * np.einsum("ab,njb->nja", Rg, truth["joints_cam"]) - 7.0
    assert np.nanmax(M.pa_mpjpe(pred, truth["joints_cam"])) < 1e-6
    assert ev.evaluate(truth, result_from(pred, truth["joints_2d"]))["mpjpe_mm"] > 50


def test_scale_and_translation_only_is_perfect_everywhere(truth):
    pred = 0.01 * truth["joints_cam"] + np.array([1.0, 2.0, -3.0])   # e.g. centimetres
    out = ev.evaluate(truth, result_from(pred, truth["joints_2d"]))
    assert out["global_scale"] == pytest.approx(100.0)
    for key in ("pa_mpjpe_mm", "mpjpe_mm", "ref_error_px", "accel_error_mm_per_frame2"):
        assert out[key] == pytest.approx(0.0, abs=1e-6), key


def test_depth_flipped_forearm_raises_mpjpe_but_not_2d_error(truth):
    cam = truth["joints_cam"]
    e, w = JOINT_INDEX["r_elbow"], JOINT_INDEX["r_wrist"]
    pred = cam.copy()
    pred[:, w, 2] = 2 * cam[:, e, 2] - cam[:, w, 2]   # mirror the wrist's depth about the elbow
    dz = np.abs(cam[:, w, 2] - cam[:, e, 2])
    # With the scale held at 1 the only error is at the wrist, exactly twice its depth offset.
    err = M.mpjpe_scaled(pred, cam, 1.0)
    assert err[:, w] == pytest.approx(2000 * dz)
    assert np.nansum(np.delete(err, w, axis=1)) == pytest.approx(0.0, abs=1e-9)
    out = ev.evaluate(truth, result_from(pred, truth["joints_2d"]))
    assert out["error_2d_px"] == pytest.approx(0.0)
    assert out["pck_5"] == 1.0
    assert out["mpjpe_mm"] > 5 and out["pa_mpjpe_mm"] > 1 and out["ref_error_px"] > 0.5
    assert out["depth_order_accuracy"] < 1.0


def test_whole_body_mirror_is_not_aligned_away(truth):
    cam = truth["joints_cam"]
    mirrored = cam * np.array([1.0, 1.0, -1.0])   # every depth flipped: a reflection
    assert np.nanmean(M.pa_mpjpe(mirrored, cam)) > 10
    aligned = M.procrustes_align(mirrored, cam, allow_reflection=True)
    assert np.abs(aligned - cam).max() < 1e-9


def test_procrustes_respects_mask(truth):
    cam = truth["joints_cam"]
    pred = cam.copy()
    pred[:, JOINT_INDEX["l_wrist"]] += 0.5       # one wild joint, masked out of the fit
    mask = np.ones(cam.shape[:2], bool)
    mask[:, JOINT_INDEX["l_wrist"]] = False
    err = M.pa_mpjpe(pred, cam, mask)
    assert np.isnan(err[:, JOINT_INDEX["l_wrist"]]).all()
    assert np.nanmax(err) < 1e-6


def test_pck_on_constructed_offsets(truth):
    h = truth["height_px"]
    n = h.size
    # values just either side of the thresholds (exact ties are at the mercy of rounding)
    frac = np.tile(np.array([0.0, 0.03, 0.0499, 0.0501, 0.07, 0.0999, 0.1001, 0.5] + [0.04] * 7), (n, 1))
    angle = np.random.default_rng(3).uniform(0, 2 * np.pi, frac.shape)
    offset = (frac * h[:, None])[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    pred2d = truth["joints_2d"] + offset
    err = M.pixel_errors(pred2d, truth["joints_2d"])
    assert err == pytest.approx(frac * h[:, None])
    # <= 5%: 0, .03, .0499 and the seven .04 -> 10 of 15; <= 10%: also .0501, .07, .0999 -> 13
    assert M.pck(err, h, 0.05) == pytest.approx(10 / 15)
    assert M.pck(err, h, 0.10) == pytest.approx(13 / 15)
    out = ev.evaluate(truth, result_from(truth["joints_cam"], pred2d))
    assert out["pck_5"] == pytest.approx(10 / 15) and out["pck_10"] == pytest.approx(13 / 15)


def test_missing_2d_is_left_out_and_counted(truth):
    pred2d = truth["joints_2d"].copy()
    conf = np.ones((pred2d.shape[0], J))
    pred2d[:5, JOINT_INDEX["head"]] = np.nan
    conf[:5, JOINT_INDEX["head"]] = 0
    pred2d[5:, JOINT_INDEX["head"]] += [3.0, 4.0]
    out = ev.evaluate(truth, result_from(truth["joints_cam"], pred2d, confidence=conf))
    assert out["coverage_2d"] == pytest.approx(1 - 5 / (40 * J))
    assert out["per_joint"]["error_2d_px"]["head"] == pytest.approx(5.0)
    assert out["error_2d_px"] == pytest.approx(5.0 * 35 / (40 * J - 5))


def test_reference_view_offset_parallel_to_its_image_plane(truth):
    # Move the left knee by d along the direction that the reference camera sees as its
    # image x axis: with the scale held at 1 it moves f * d / z pixels there, nothing else.
    cam = truth["joints_cam"]
    k = JOINT_INDEX["l_knee"]
    R_rel = np.einsum("nab,ncb->nac", truth["R_ref"], truth["R"])
    d = 0.08
    pred = cam.copy()
    pred[:, k] += d * R_rel[:, 0, :]              # R_rel^T e_x, per frame
    px = M.project_to_reference(pred, 1.0, truth["R"], truth["R_ref"], truth["joints_cam_ref"][:, ROOT],
                                truth["K_ref"])
    err = M.joint_errors(px, truth["joints_2d_ref"])
    f_ref = truth["K_ref"][:, 0, 0]
    assert err[:, k] == pytest.approx(f_ref * d / truth["joints_cam_ref"][:, k, 2])
    assert np.delete(err, k, axis=1).max() < 1e-6


def test_reference_height_follows_the_depth_ratio(truth):
    h_ref = M.reference_height(truth["height_px"], truth["joints_cam"], truth["K"],
                               truth["joints_cam_ref"], truth["K_ref"])
    assert h_ref == pytest.approx(truth["height_px"] * PELVIS_CAM[2] / PELVIS_REF[2])


def test_acceleration_error_of_a_known_quadratic():
    n, a = 20, 0.003
    t = np.arange(n, dtype=float)
    truth = np.zeros((n, J, 3))
    pred = truth.copy()
    pred[:, 4, 0] = a * t ** 2 + 0.5 * t + 1.0    # second difference is 2a everywhere
    err = M.acceleration_error(pred, truth)
    assert err.shape == (n - 2, J)
    assert err[:, 4] == pytest.approx(2 * a)
    assert np.delete(err, 4, axis=1).max() == 0.0
    mask = np.ones(n, bool)
    mask[10] = False
    assert np.isnan(M.acceleration_error(pred, truth, mask)[8:11]).all()


def test_acceleration_in_metres_per_second_squared(rng):
    # The truth's head swings along x with x(t) = a (t * fps)^2 + const relative to the
    # pelvis while the reconstruction holds it still; the motion is orthogonal to the head's
    # offset from the pelvis, so the global scale stays exactly 1.
    n, fps, a = 30, 25.0, 2e-4
    rel = np.zeros((n, J, 3))
    rel[:, :, 1] = -np.linspace(0.0, 1.0, J)[None]      # joints stacked straight up
    rel[:, ROOT] = 0.0
    moving = rel.copy()
    moving[:, JOINT_INDEX["head"], 0] = a * np.arange(n) ** 2
    truth = make_truth(moving, rng, fps=fps)
    out = ev.evaluate(truth, result_from(rel + 1.0, truth["joints_2d"]))
    assert out["global_scale"] == pytest.approx(1.0)
    assert out["per_joint"]["mpjpe_mm"]["head"] > 0
    # the pelvis (zero by construction after alignment) is left out of the mean
    assert out["accel_error_mm_per_frame2"] == pytest.approx(2 * a * 1000 / (J - 1))
    assert out["accel_error_m_per_s2"] == pytest.approx(2 * a * fps ** 2 / (J - 1))


def test_global_translation_with_acceleration_is_not_an_error(truth):
    n = truth["joints_cam"].shape[0]
    drift = (0.01 * np.arange(n) ** 2)[:, None, None] * np.array([1.0, 0.0, 0.5])
    out = ev.evaluate(truth, result_from(truth["joints_cam"] + drift, truth["joints_2d"]))
    assert out["accel_error_mm_per_frame2"] == pytest.approx(0.0, abs=1e-6)


def test_bone_length_cv_of_a_stretching_link(truth):
    cam = truth["joints_cam"].copy()
    n = cam.shape[0]
    a, k = JOINT_INDEX["l_knee"], JOINT_INDEX["l_ankle"]
    stretch = np.where(np.arange(n) % 2 == 0, 0.9, 1.1)      # length alternates 0.9x / 1.1x
    cam[:, k] = cam[:, a] + stretch[:, None] * (cam[:, k] - cam[:, a])
    cv = M.bone_length_cv(cam)
    link = [i for i, (p, c) in enumerate(LINKS) if (p, c) == (a, k)][0]
    assert cv[link] == pytest.approx(0.1)                      # std 0.1 L, mean L
    assert np.delete(cv, link).max() < 1e-9


def test_mismatched_frames_or_joints_are_clear_errors(truth):
    short = result_from(truth["joints_cam"][:-1], truth["joints_2d"][:-1])
    with pytest.raises(EngineError, match="39 frames.*40"):
        ev.evaluate(truth, short)
    bad_names = result_from(truth["joints_cam"], truth["joints_2d"])
    bad_names["joint_names"] = np.array(list(JOINT_NAMES[::-1]))
    with pytest.raises(EngineError, match="joint_names"):
        ev.evaluate(truth, bad_names)
    with pytest.raises(EngineError, match="annotated frame 40"):
        ev.evaluate(truth, result_from(truth["joints_cam"], truth["joints_2d"], annotated=[3, 40]))
    broken = dict(truth)
    del broken["joints_cam_ref"]
    with pytest.raises(EngineError, match="joints_cam_ref"):
        ev.evaluate(broken, result_from(truth["joints_cam"], truth["joints_2d"]))
    broken = dict(truth, joints_2d=truth["joints_2d"].copy())
    broken["joints_2d"][6, JOINT_INDEX["l_elbow"]] = np.nan
    with pytest.raises(EngineError, match="frame 6, joint l_elbow"):
        ev.evaluate(broken, result_from(truth["joints_cam"], truth["joints_2d"]))


def test_cli_prints_table_writes_json_and_exits_2_on_bad_input(truth, tmp_path, capsys):
    np.savez(tmp_path / "truth.npz", **truth)
    results.save(tmp_path / "result.npz", joints_3d=truth["joints_cam"], joints_2d=truth["joints_2d"],
                 annotated_frames=np.array([0, 5]))
    assert ev.main(["--truth", str(tmp_path / "truth.npz"), "--result", str(tmp_path / "result.npz"),
                    "--json", str(tmp_path / "m.json"), "--per-frame"]) == 0
    printed = capsys.readouterr().out
    assert "PA-MPJPE" in printed and "reference-view error" in printed
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6) and len(doc["per_frame"]["mpjpe_mm"]) == 40

    assert ev.main(["--truth", str(tmp_path / "nope.npz"), "--result", str(tmp_path / "result.npz")]) == 2
    assert "nope.npz" in capsys.readouterr().err
    results.save(tmp_path / "short.npz", joints_3d=truth["joints_cam"][:10], joints_2d=truth["joints_2d"][:10],
                 annotated_frames=np.array([0]))
    assert ev.main(["--truth", str(tmp_path / "truth.npz"), "--result", str(tmp_path / "short.npz")]) == 2
    assert "10 frames" in capsys.readouterr().err


def test_cli_runs_as_a_module(truth, tmp_path):
    np.savez(tmp_path / "truth.npz", **truth)
    results.save(tmp_path / "result.npz", joints_3d=truth["joints_cam"], joints_2d=truth["joints_2d"],
                 annotated_frames=np.array([0]))
    run = subprocess.run([sys.executable, "-m", "engine.evaluate", "--truth", str(tmp_path / "truth.npz"),
                          "--result", str(tmp_path / "missing.npz")], cwd=ROOT_DIR, capture_output=True, text=True)
    assert run.returncode == 2 and "missing.npz" in run.stderr
    run = subprocess.run([sys.executable, "-m", "engine.evaluate", "--truth", str(tmp_path / "truth.npz"),
                          "--result", str(tmp_path / "result.npz")], cwd=ROOT_DIR, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "MPJPE" in run.stdout


def test_ray_frame_takes_the_pelvis_ray_onto_the_axis(rng):
    cam = random_poses(5, rng) + np.array([3.0, -1.0, 12.0])
    Rr = M.ray_frame_rotation(cam)
    ray = cam[:, ROOT] / np.linalg.norm(cam[:, ROOT], axis=-1, keepdims=True)
    np.testing.assert_allclose(np.einsum("nab,nb->na", Rr, ray), np.tile([0, 0, 1.0], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nab,ncb->nac", Rr, Rr), np.tile(np.eye(3), (5, 1, 1)), atol=1e-12)
    on_axis = random_poses(2, rng) + np.array([0.0, 0.0, 9.0])
    np.testing.assert_allclose(M.ray_frame_rotation(on_axis), np.tile(np.eye(3), (2, 1, 1)), atol=1e-12)
    # the off-axis angle is the rotation's angle
    angle = Rotation.from_matrix(Rr).magnitude()
    assert np.degrees(angle) == pytest.approx(M.off_axis_angle(cam))


def test_a_reconstruction_in_the_ray_frame_scores_zero_there_only(rng):
    # A person 12 degrees off to the right: a weak-perspective fit sees them turned by that
    # angle about the vertical.  MPJPE in the camera frame counts the turn; the ray-frame
    # figure and PA-MPJPE do not.
    rel = random_poses(20, rng)
    truth = make_truth(rel, rng)
    theta = np.radians(12.0)
    pelvis = np.array([np.sin(theta), 0.0, np.cos(theta)]) * 14.0
    truth["joints_cam"] = rel + pelvis
    tilted = np.einsum("ab,njb->nja", Rotation.from_euler("y", -theta).as_matrix(), rel)
    out = ev.evaluate(truth, result_from(tilted, truth["joints_2d"]))
    assert out["mpjpe_ray_mm"] == pytest.approx(0.0, abs=1e-6)
    assert out["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert out["mpjpe_mm"] > 20
    assert out["off_axis_deg_mean"] == pytest.approx(12.0)
