"""Limb lengths from the footage: constructed sequences of a known skeleton, fallbacks, wiring."""
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.annotations import Annotations
from keypose.engine.keyframes import KeyframeSet
from keypose.engine.lift import forward_kinematics
from keypose.engine.limb_lengths import estimate_from_2d
from keypose.engine.reconstruct import reconstruct
from keypose.engine.skeleton import J, L, LINK_INDEX, LINKS, SYMMETRIC_LINKS, default_limb_lengths

FPS = 30.0


def person(seed=0):
    """A skeleton unlike the table: arms 0.8x, legs 1.1x, every link a further +-8%, symmetric."""
    rng = np.random.default_rng(seed)  # seed: any
    scale = np.ones(L)
    for k, name in enumerate(LINK_INDEX):
        if "elbow" in name or "wrist" in name:
            scale[k] = 0.8
        elif "knee" in name or "ankle" in name:
            scale[k] = 1.1
    scale *= rng.uniform(0.92, 1.08, L)
    for a, b in SYMMETRIC_LINKS:
        scale[b] = scale[a]
    return default_limb_lengths() * scale


def smooth_directions(n, rng):
    """(n, L, 3) unit link directions wandering smoothly over the sphere (0.1-0.5 Hz)."""
    t = np.arange(n)[:, None] / FPS
    v = np.zeros((n, L, 3))
    for k in range(L):
        for _ in range(3):
            f = rng.uniform(0.1, 0.5, 3)
            v[:, k] += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def film(lengths, directions, noise_px, rng):
    """Orthographic projection with a slowly varying scale (+-20% over 10 s) and 2D noise."""
    n = len(directions)
    joints = forward_kinematics(np.zeros((n, 3)), directions, lengths)
    s = 120.0 * (1.0 + 0.2 * np.sin(2 * np.pi * np.arange(n) / (10 * FPS)))   # px per metre
    x2 = joints[..., :2] * s[:, None, None] + [320.0, 180.0]
    return x2 + rng.normal(scale=noise_px, size=x2.shape)


def relative_error(est, truth):
    """Per-link error after removing the common scale (lengths are relative)."""
    g = np.exp(np.median(np.log(est / truth)))
    return est / (g * truth) - 1.0


def test_recovers_the_relative_lengths_of_a_known_skeleton():
    rng = np.random.default_rng(1)  # seed: any
    truth = person()
    x2 = film(truth, smooth_directions(900, rng), 2.0, rng)    # 30 s, 2 px noise
    est, info = estimate_from_2d(x2, np.ones((900, J)), FPS)
    err = relative_error(est, truth)
    table_err = relative_error(default_limb_lengths(), truth)
    # A few percent per link (the hip, ~10 px long under 2 px noise, is the worst), the table
    # being 10-20% off.
    assert np.abs(err).max() < 0.07 and np.abs(err).mean() < 0.03, np.round(err, 3)
    assert np.abs(err).mean() < 0.3 * np.abs(table_err).mean()
    assert info["noise_px"] == pytest.approx(2.0, rel=0.25)     # the jitter is read from the data
    assert not info["fallback"].any() and (info["weight"] > 0.5).all()
    for a, b in SYMMETRIC_LINKS:
        assert est[a] == est[b]


def test_a_link_never_near_the_image_plane_falls_back_to_the_table():
    rng = np.random.default_rng(2)  # seed: any
    truth = person()
    d = smooth_directions(900, rng)
    forearms = [LINK_INDEX["r_elbow-r_wrist"], LINK_INDEX["l_elbow-l_wrist"]]
    # Both forearms always point 65-75 degrees out of the image plane (projected <= 0.42 l).
    az = rng.uniform(0, 2 * np.pi) + np.linspace(0, 6 * np.pi, 900)
    el = np.deg2rad(70 + 5 * np.sin(np.linspace(0, 8 * np.pi, 900)))
    for k in forearms:
        d[:, k] = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    x2 = film(truth, d, 2.0, rng)
    est, info = estimate_from_2d(x2, np.ones((900, J)), FPS)
    table = default_limb_lengths()
    assert info["implausible"][forearms].all() and info["fallback"][forearms].all()
    # The result is in the table's units (footage rescaled to a median ratio of 1 to it).
    np.testing.assert_allclose(est[forearms], table[forearms], rtol=1e-9)
    others = np.setdiff1d(np.arange(L), forearms)
    assert np.abs(relative_error(est[others], truth[others])).max() < 0.06


def test_links_without_confident_frames_take_the_table_and_thin_evidence_leans_on_it():
    rng = np.random.default_rng(3)  # seed: any
    truth = person()
    x2 = film(truth, smooth_directions(900, rng), 2.0, rng)
    conf = np.ones((900, J))
    wrists = [LINKS[LINK_INDEX["r_elbow-r_wrist"], 1], LINKS[LINK_INDEX["l_elbow-l_wrist"], 1]]
    conf[:, wrists] = 0.0
    x2[:, wrists] = np.nan
    ankle = LINKS[LINK_INDEX["r_knee-r_ankle"], 1]
    conf[:, ankle] = 0.0
    conf[::60, ankle] = 1.0            # one frame in 2 s on one side only: thin evidence
    est, info = estimate_from_2d(x2, conf, FPS)
    forearm = LINK_INDEX["r_elbow-r_wrist"]
    shank, thigh = LINK_INDEX["r_knee-r_ankle"], LINK_INDEX["r_hip-r_knee"]
    assert info["fallback"][forearm] and info["frames"][forearm] == 0
    assert est[forearm] == pytest.approx(default_limb_lengths()[forearm], rel=1e-9)
    # The left shank is seen every frame, so the pair still has strong evidence ...
    assert info["weight"][shank] > 0.5
    assert np.isfinite(est).all() and (est > 0).all()
    # ... and the estimate uses it: close to the truth, unlike the table.
    assert abs(relative_error(est, truth)[shank]) < 0.06
    assert info["weight"][thigh] >= info["weight"][shank]


def test_bad_input_is_named():
    with pytest.raises(EngineError, match="shape"):
        estimate_from_2d(np.zeros((10, J, 3)), np.ones((10, J)))
    with pytest.raises(EngineError, match="confidence"):
        estimate_from_2d(np.zeros((10, J, 2)), np.ones((9, J)))
    with pytest.raises(EngineError, match="both ends"):
        estimate_from_2d(np.zeros((10, J, 2)), np.zeros((10, J)))


def _keyed(n, step):
    frames = np.arange(0, n, step)
    assign = np.abs(np.arange(n)[:, None] - frames[None]).argmin(1)
    well = np.abs(np.arange(n) - frames[assign]) <= 1
    return KeyframeSet(frames=frames, assign=assign, well=well, interp=~well, beta=1.0, cost=0.0, T=step)


def test_reconstruct_lengths_option():
    rng = np.random.default_rng(4)  # seed: any
    truth = person()
    n = 300
    d = smooth_directions(n, rng)
    x2 = film(truth, d, 1.0, rng)
    joints = forward_kinematics(np.zeros((n, 3)), d, truth)
    dz = joints[:, LINKS[:, 1], 2] - joints[:, LINKS[:, 0], 2]
    flags = np.where(dz >= 0, 1, -1).astype(np.int8)
    ks = _keyed(n, 10)
    ann = Annotations(image_size=(640, 360))
    for f in ks.frames:
        ann.set_keyframe(int(f), x2[f], flags[f])
    conf = np.ones((n, J))
    keys = {"upper": ks, "lower": ks}
    foot = reconstruct(x2, conf, keys, ann, solver="none", fps=FPS)            # default: footage
    np.testing.assert_allclose(foot["limb_lengths"], estimate_from_2d(x2, conf, FPS)[0])
    table = reconstruct(x2, conf, keys, ann, solver="none", fps=FPS, lengths="table")
    np.testing.assert_allclose(table["limb_lengths"], default_limb_lengths())
    assert np.abs(relative_error(foot["limb_lengths"], truth)).mean() < \
        0.5 * np.abs(relative_error(table["limb_lengths"], truth)).mean()
    ann.limb_lengths = truth * 2.0                                             # the person's own
    given = reconstruct(x2, conf, keys, ann, solver="none", fps=FPS)
    np.testing.assert_allclose(given["limb_lengths"], truth * 2.0)
    with pytest.raises(EngineError, match="lengths"):
        reconstruct(x2, conf, keys, ann, solver="none", fps=FPS, lengths="guess")


def test_a_short_clip_is_thin_evidence_and_the_blend_beats_either_source():
    """A third of a second shows each limb in about one orientation: weights stay low, and the
    blend is closer to the truth than the table or the raw footage estimate alone."""
    rng = np.random.default_rng(5)  # seed: any
    truth = person()
    x2 = film(truth, smooth_directions(900, rng), 2.0, rng)
    short, info = estimate_from_2d(x2[:10], np.ones((10, J)), FPS)
    _, info_full = estimate_from_2d(x2, np.ones((900, J)), FPS)
    assert (info["weight"] < 0.35).all() and (info_full["weight"] > 0.5).all()
    err = lambda lengths: np.abs(relative_error(lengths, truth)).mean()
    assert err(short) < min(err(default_limb_lengths()), err(info["footage"]))
