"""Contact and the world solve on constructed cases with known answers."""
import numpy as np
import pytest
from scenes.cameras import look_at

from keypose.engine import EngineError
from keypose.engine import contact as ct
from keypose.engine import ground as gr
from keypose.engine.camera_motion import CameraMotion
from keypose.engine.skeleton import J, JOINT_INDEX, ROOT, default_limb_lengths

FPS = 30.0
LA, RA = JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]


def test_hysteresis_holds_between_thresholds_and_drops_short_runs():
    on = np.array([0, 1, 0, 0, 0, 0, 0, 1, 0, 0], bool)[:, None]
    off = np.array([1, 0, 0, 0, 1, 0, 0, 0, 1, 1], bool)[:, None]
    assert ct.hysteresis(on, off)[:, 0].astype(int).tolist() == [0, 1, 1, 1, 0, 0, 0, 1, 0, 0]
    assert ct.hysteresis(on, off, min_run=2)[:, 0].astype(int).tolist() == [0, 1, 1, 1, 0, 0, 0, 0, 0, 0]


def walking_feet(n=90):
    """Left foot planted on frames 0-29 and 60-89, swinging (fast, 10 cm up) on 30-59; the
    right foot the other way round."""
    t = np.arange(n)
    swing_l = (t >= 30) & (t < 60)
    speed = np.where(np.c_[swing_l, ~swing_l], 1.5, 0.02)
    phase = np.clip((t - 30) / 30.0, 0, 1)
    lift = 0.1 * np.sin(np.pi * phase)
    height = np.c_[np.where(swing_l, lift, 0.0), np.where(~swing_l, 0.1 * np.abs(np.sin(np.pi * t / 30)), 0.0)]
    truth = np.c_[~swing_l, swing_l]
    return speed, height, truth


def test_contact_on_a_constructed_walk_and_a_speed_spike_does_not_break_a_run():
    speed, height, truth = walking_feet()
    assert (ct.detect_contact(speed, height, FPS) == truth).all()
    # spikes between SPEED_ON and SPEED_OFF on two frames in a row, inside runs, on
    # planted feet: the 3-frame median cannot remove them, the hysteresis must hold
    noisy = speed.copy()
    spikes = np.zeros(len(speed), bool)
    spikes[[12, 13, 19, 20, 42, 43, 47, 48, 75, 76, 82, 83]] = True     # away from the onsets
    noisy[spikes & (speed[:, 0] < 0.1), 0] = 0.45
    noisy[spikes & (speed[:, 1] < 0.1), 1] = 0.45
    assert (ct.detect_contact(noisy, height, FPS) == truth).all()
    # over SPEED_OFF they do break it
    noisy[noisy == 0.45] = 0.8
    assert not (ct.detect_contact(noisy, height, FPS) == truth).all()
    with pytest.raises(EngineError, match="must both be"):
        ct.detect_contact(speed[:, :1], height, FPS)


def test_residuals_and_their_jacobians_match_finite_differences():
    rng = np.random.default_rng(1)
    W = rng.normal(size=(5, 2, 3))
    contact = np.array([[1, 0], [1, 1], [1, 1], [0, 1], [0, 0]], bool)
    r, rows = ct.stillness_residual(W, contact)
    assert rows.tolist() == [[1, 0], [2, 0], [2, 1], [3, 1]]     # consecutive contact frames
    assert np.allclose(r[0], W[1, 0] - W[0, 0])
    n = np.array([0.0, 0.6, 0.8])
    r, rows = ct.plane_residual(W, contact, n, 0.3)
    eps = 1e-6
    W2 = W.copy()
    W2[rows[0][0], rows[0][1]] += eps * n
    r2, _ = ct.plane_residual(W2, contact, n, 0.3)
    assert (r2[0] - r[0]) / eps == pytest.approx(n @ n)        # d r / d W = n
    pen, prow = ct.penetration_residual(W, n, 0.3)
    assert (pen < 0).all() and len(pen) == int((W @ n < 0.3).sum())


def standing_scene(n=120, pan_deg=6.0):
    """A person standing still (left foot planted throughout, right foot stepping once) in
    front of a panning camera, seen orthographically with pixel noise in the reconstruction."""
    height = 1.75
    lengths = default_limb_lengths(height)
    rng = np.random.default_rng(2)
    # world: z up, ground z = 0; body joints fixed except the right ankle's step
    body = np.zeros((n, J, 3))
    body[:, :, 2] = 1.0
    body[:, ROOT] = [0, 0, 1.0]
    body[:, JOINT_INDEX["neck"]] = [0, 0, 1.5]
    body[:, JOINT_INDEX["head"]] = [0, 0, 1.7]
    body[:, LA] = [-0.15, 0, 0.07]
    step = np.clip((np.arange(n) - 44) / 12.0, 0, 1)       # 0.5 m in 0.4 s, 15 cm up
    body[:, RA] = np.c_[0.15 + 0.5 * step, np.zeros(n), 0.07 + 0.15 * np.sin(np.pi * step)]
    # camera 15 m back, 2 m up, panning about its centre
    eye = np.array([0.0, -15.0, 2.0])
    pan = np.radians(pan_deg) * np.sin(np.linspace(0, np.pi, n))
    target = eye + np.c_[15 * np.tan(pan), np.full(n, 15.0), np.full(n, -1.0)]
    R = look_at(np.broadcast_to(eye, target.shape), target)
    f = 1500.0
    cam = np.einsum("nij,nmj->nmi", R, body - eye)
    # orthographic reconstruction in each camera: offsets from the pelvis, with jitter
    scale = f / cam[:, ROOT, 2]
    k = gr.metres_per_unit(lengths, height)
    rel = (cam - cam[:, ROOT:ROOT + 1]) / k + rng.normal(scale=0.004, size=cam.shape)
    rel[:, ROOT] = 0
    pp = np.array([320.0, 180.0])
    root_px = f * cam[:, ROOT, :2] / cam[:, ROOT, 2:3] + pp
    joints_3d = rel.copy()
    joints_3d[:, :, :2] += ((root_px - pp) / scale[:, None])[:, None]
    result = {"joints_3d": joints_3d, "scale": scale * (1 + rng.normal(scale=0.01, size=n)),
              "principal_point": pp, "limb_lengths": lengths}
    R0 = R @ R[0].T
    camera = CameraMotion(R=R0, focal_px=np.full(n, f), H=np.repeat(np.eye(3)[None], n, 0),
                          flagged=np.zeros(n, bool), residual_px=np.zeros(n), principal_point=pp)
    return result, camera, body


@pytest.mark.parametrize("pan_deg", [0.0, 6.0])
def test_world_solve_keeps_a_planted_foot_still_and_nothing_below_the_ground(pan_deg):
    result, camera, body = standing_scene(pan_deg=pan_deg)
    out = gr.world_arrays(result, camera, FPS, height_m=1.75)
    free = gr.world_arrays(result, camera, FPS, height_m=1.75, use_contact=False)
    jw, c = out["joints_world"], out["contact"]
    assert c[:, 0].mean() > 0.9                       # the left foot is planted throughout
    assert not c[47:54, 1].any()                      # the right foot is in the air mid-step
    assert c[70:, 1].all()                            # and planted again after it
    move = np.linalg.norm(np.diff(jw[:, LA], axis=0), axis=1)
    move_free = np.linalg.norm(np.diff(free["joints_world"][:, LA], axis=0), axis=1)
    # alone on the ground the planted foot is held (the pelvis takes up the pose's jitter);
    # with both feet down their independent jitter can only be shared
    alone = slice(47, 53)
    assert np.mean(move[alone]) < 0.3 * np.mean(move_free[alone])
    assert np.median(move) < 0.8 * np.median(move_free)
    assert np.ptp(jw[:, LA], axis=0).max() < 0.05      # stays within 5 cm over 4 s
    ankle = 0.039 * 1.75
    assert (jw[:, [LA, RA], 2] > ankle - 0.02).all()   # no foot 2 cm below the ground
    # z is up: the head is above the pelvis, and the standing pelvis about 1 m up
    assert (jw[:, JOINT_INDEX["head"], 2] > jw[:, ROOT, 2]).all()
    assert np.median(jw[:, ROOT, 2]) == pytest.approx(1.0, abs=0.1)
    # the camera arrays reproduce each frame's view: x_cam = R x_world + t
    cam = np.einsum("nij,nj->ni", out["camera_R"], jw[:, ROOT]) + out["camera_t"]
    px = out["focal_px"][:, None] * cam[:, :2] / cam[:, 2:3] + camera.principal_point
    root_px = result["scale"][:, None] * result["joints_3d"][:, ROOT, :2] + result["principal_point"]
    assert np.abs(px - root_px).max() < 5.0
    assert all(np.isfinite(v).all() for v in out.values())


def test_world_arrays_reject_bad_input():
    result, camera, _ = standing_scene(n=20)
    with pytest.raises(EngineError, match="standing height"):
        gr.world_arrays(result, camera, FPS, height_m=17.5)
    short = CameraMotion(R=camera.R[:5], focal_px=camera.focal_px[:5], H=camera.H[:5],
                         flagged=camera.flagged[:5], residual_px=camera.residual_px[:5],
                         principal_point=camera.principal_point)
    with pytest.raises(EngineError, match="camera motion has 5 frames"):
        gr.world_arrays(result, short, FPS)


def test_path_section_aligns_the_truth_path_onto_the_estimate():
    from keypose.engine.path_picture import world_path_section
    rng = np.random.default_rng(4)
    n = 50
    truth = np.zeros((n, J, 3))
    truth[:, :, :2] = np.c_[np.linspace(0, 4, n), np.sin(np.linspace(0, 3, n))][:, None]
    c, s = np.cos(0.7), np.sin(0.7)
    est = truth.copy()
    est[..., :2] = 1.3 * truth[..., :2] @ np.array([[c, -s], [s, c]]).T + [2.0, -1.0]
    est[..., :2] += rng.normal(scale=0.01, size=est[..., :2].shape)
    [(heading, note, figures)] = world_path_section({"joints_world": est, "contact": np.ones((n, 2), bool)},
                                                    {"joints_world": truth})
    assert figures[0][0].shape == (640, 640, 3)
    assert "median distance 0.0" in note           # a similarity away: the fit undoes it
    assert world_path_section({"joints_3d": est}) == []
