"""Benchmark of the key poses alone (issue 12): Taylor, Bayesian Taylor, the MAP lift.

``python -m bench.keyposes [--scene out/bench/scenes/<clip>] [--every 7]``; ``run(scene)`` is
picked up by bench/run.py.

On a scene's truth: every ``every``-th frame is a keyframe, clicked by the simulated
annotator (:mod:`engine.annotate_sim`; 2 px; limb lengths not given, so the table's), and
lifted alone (no transfer, no refinement).  PA-MPJPE (mm) of the key poses for:

* the ablation: Taylor's exact rule, Bayesian Taylor (the landed lift), the MAP lift without
  prior, the MAP lift with the committed prior and with every candidate of
  ``out/prior_candidates`` (``python -m engine.prior.build --save-all out/prior_candidates``);
* the in-plane floor: the truth's depths with the clicked x, y (what no depth prior can beat);
* proposed flags: the share right on links leaving the image plane by > 10 degrees, the
  doubtful ones (p < 0.9) per keyframe, and the MAP lift when the person sets only those;
* no harm: on the keyframes where the prior-free Bayesian Taylor is within 30 mm, the error without and
  with the prior;
* a harder annotator: 4 px and per-joint offsets of 2% of the height;
* seconds of the MAP lift.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from keypose.engine import annotate_sim, metrics  # noqa: E402
from keypose.engine.keypose_map import map_lift  # noqa: E402
from keypose.engine.lift import lift  # noqa: E402
from keypose.engine.prior import model  # noqa: E402
from keypose.engine.reconstruct import CLICK_NOISE  # noqa: E402
from keypose.engine.skeleton import LINKS, default_limb_lengths  # noqa: E402

CANDIDATES = ROOT / "out" / "prior_candidates"
OUT_OF_PLANE = np.sin(np.radians(10.0))


def _per_frame(joints, truth):
    return metrics.pa_mpjpe(joints, truth).mean(axis=1)


def _pa(joints, truth):
    return float(np.mean(_per_frame(joints, truth)))


def _clicks(truth, frames, **kw):
    ann = annotate_sim.simulate(truth, frames, seed=0, **kw)
    x = ann.joints - 0.5 * np.array([int(truth["width"]), int(truth["height"])])
    return ann, x, CLICK_NOISE * np.ptp(x[..., 1], axis=1)


def _flag_figures(prior, x, lengths, noise, true_flags, cam) -> dict:
    """Proposed flags against the truth's: overall, by angle to the image plane, when sure."""
    from keypose.engine.lift import link_directions
    from keypose.engine.prior.propose import DOUBTFUL, propose_flags, propose_from_clicks
    flags, prob = propose_from_clicks(prior, x, lengths, noise)
    v = cam[:, LINKS[:, 1]] - cam[:, LINKS[:, 0]]
    angle = np.degrees(np.arcsin(np.abs(v[..., 2]) / np.linalg.norm(v, axis=-1)))
    right, out = flags == true_flags, angle > 10.0
    fig = {"proposed flags right, links > 10 deg out of plane": float(right[out].mean()),
           "proposed flags with p >= 0.9 right, > 10 deg": float(right[out & (prob >= DOUBTFUL)].mean())}
    for lo, hi in ((10, 20), (20, 45), (45, 90)):
        fig[f"proposed flags right, {lo}-{hi} deg out of plane"] = float(right[(angle > lo) & (angle <= hi)].mean())
    exact, _ = propose_flags(prior, link_directions(cam))
    fig["proposed flags right from the truth's own 3D directions, > 10 deg"] = float((exact == true_flags)[out].mean())
    fig["proposed flags right, all links"] = float(right.mean())
    fig["doubtful flags per keyframe (of 14)"] = float((prob < DOUBTFUL).sum(1).mean())
    return fig


def run(scene=None, every: int = 7) -> dict:
    scene = Path(scene or ROOT / "out" / "demo-scene")
    truth = dict(np.load(scene / "truth.npz"))
    n = len(truth["joints_2d"])
    frames = np.arange(0, n, every)
    cam = truth["joints_cam"][frames]
    lengths = default_limb_lengths()
    prior = model.load()
    fig = {"scene": f"{scene.name}: {len(frames)} keyframes (every {every}th of {n}), table lengths"}
    ann, x, noise = _clicks(truth, frames, sigma_px=2.0)

    fig["Taylor (mm)"] = _pa(lift(x, ann.depth, lengths)[0], cam)
    fig["Bayesian Taylor (mm)"] = _pa(lift(x, ann.depth, lengths, noise_px=noise)[0], cam)
    free = map_lift(x, ann.depth, lengths, noise, None)[0]
    fig["MAP, no prior (mm)"] = _pa(free, cam)
    t0 = time.perf_counter()
    with_prior, _, _, check = map_lift(x, ann.depth, lengths, noise, prior)
    fig["MAP seconds"] = time.perf_counter() - t0
    fig[f"MAP, committed prior {prior.kind} (mm)"] = _pa(with_prior, cam)
    # The person's proportions from the clicks alone (the whole method has the footage's).
    from keypose.engine.prior.propose import lengths_from_clicks
    clicked = lengths_from_clicks(ann.joints)
    fig["MAP + prior, lengths from the clicks (mm)"] = _pa(map_lift(x, ann.depth, clicked, noise, prior)[0], cam)
    true_len = np.median(np.linalg.norm(truth["joints_cam"][:, LINKS[:, 1]] - truth["joints_cam"][:, LINKS[:, 0]],
                                        axis=-1), axis=0)
    fig["MAP + prior, the truth's lengths (mm)"] = _pa(map_lift(x, ann.depth, true_len, noise, prior)[0], cam)
    fig["flags the prior contradicts (check this)"] = len(check)
    for path in sorted(CANDIDATES.glob("pose_prior_*.npz")):
        other = model.load(path)
        fig[f"MAP, prior {other.kind} (mm)"] = _pa(map_lift(x, ann.depth, lengths, noise, other)[0], cam)
    # In-plane floor: the truth's relative depths on the clicked image positions.
    s = np.median(truth["height_px"][frames] / truth["person_height"])
    floor = np.concatenate([x / s, (cam[..., 2:] - cam[:, 8:9, 2:])], axis=-1)
    fig["floor: truth depths, clicked x, y (mm)"] = _pa(floor, cam)

    # No harm: keyframes the prior-free lift (Bayesian Taylor, uniform directions) gets within 30 mm.
    bayes = lift(x, ann.depth, lengths, noise_px=noise)[0]
    err_free = _per_frame(bayes, cam)
    good = err_free <= 30.0
    fig["no harm: keyframes Bayesian Taylor gets within 30 mm"] = int(good.sum())
    if good.any():
        fig["no harm: their error Bayesian Taylor / MAP with prior (mm)"] = (
            f"{err_free[good].mean():.1f} / {_per_frame(with_prior, cam)[good].mean():.1f}")

    order = np.argsort(err_free)[: max(1, len(err_free) // 3)]
    fig["no harm: best third by Bayesian Taylor, its error / MAP with prior (mm)"] = (
        f"{err_free[order].mean():.1f} / {_per_frame(with_prior, cam)[order].mean():.1f}")
    eann, ex, enoise = _clicks(truth, frames, sigma_px=0.0)
    fig["exact clicks: Taylor / MAP with prior at the assumed click noise (mm)"] = (
        f"{_pa(lift(ex, eann.depth, lengths)[0], cam):.1f} / "
        f"{_pa(map_lift(ex, eann.depth, lengths, enoise, prior)[0], cam):.1f}")

    # Proposed flags.
    dz = cam[:, LINKS[:, 1], 2] - cam[:, LINKS[:, 0], 2]
    length3 = np.linalg.norm(cam[:, LINKS[:, 1]] - cam[:, LINKS[:, 0]], axis=-1)
    out = np.abs(dz) > OUT_OF_PLANE * length3
    fig.update(_flag_figures(prior, x, clicked, noise, ann.depth, cam))
    dann, dx, dnoise = _clicks(truth, frames, sigma_px=2.0, flags="doubtful", prior=prior)
    fig["flags wrong after setting only the doubtful, > 10 deg"] = int((dann.depth != ann.depth)[out].sum())
    fig["MAP, only doubtful flags set (mm)"] = _pa(map_lift(dx, dann.depth, lengths, dnoise, prior)[0], cam)
    fig["MAP, lengths from the clicks: all flags / only doubtful set (mm)"] = (
        f"{fig['MAP + prior, lengths from the clicks (mm)']:.1f} / "
        f"{_pa(map_lift(dx, dann.depth, lengths_from_clicks(dann.joints), dnoise, prior)[0], cam):.1f}")
    # What no lift can beat: the truth's depths on the clicked x, y, for each annotator.
    for label, kw in (("4 px", dict(sigma_px=4.0)), ("4 px + 2% bias", dict(sigma_px=4.0, bias=0.02))):
        _, fx, _ = _clicks(truth, frames, **kw)
        fig[f"floor at {label}: truth depths, clicked x, y (mm)"] = _pa(
            np.concatenate([fx / s, (cam[..., 2:] - cam[:, 8:9, 2:])], axis=-1), cam)

    # Harder annotator.
    hann, hx, hnoise = _clicks(truth, frames, sigma_px=4.0, bias=0.02)
    fig["4 px + 2% bias: Bayesian Taylor (mm)"] = _pa(lift(hx, hann.depth, lengths, noise_px=hnoise)[0], cam)
    fig["4 px + 2% bias: MAP with prior (mm)"] = _pa(map_lift(hx, hann.depth, lengths, hnoise, prior)[0], cam)
    fig["4 px + 2% bias: MAP with prior, lengths from the clicks (mm)"] = _pa(
        map_lift(hx, hann.depth, lengths_from_clicks(hann.joints), hnoise, prior)[0], cam)
    return fig


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.keyposes", description=__doc__.split("\n")[0])
    p.add_argument("--scene", help="scene folder with truth.npz (default out/demo-scene)")
    p.add_argument("--every", type=int, default=7)
    args = p.parse_args(argv)
    for k, v in run(args.scene, args.every).items():
        print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
