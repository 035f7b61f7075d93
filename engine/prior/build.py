"""``make prior``: read ../shared/data/prior, fit the candidate models, keep the best, write it.

``python -m engine.prior.build [--data DIR] [--out engine/data/pose_prior.npz] [--quick]``

1. Every training file (cgspeed and CMU-ASF BVH, CC_Base BVH, DeepMimic humanoid3d text) is
   read into the 15 canonical joints (:mod:`.bvh`, :mod:`.deepmimic`), turned into body-frame
   link directions (root-relative, facing and scale gone by construction), and a
   left/right-mirrored copy is added.
2. Model selection by leave-subjects-out: the CMU subjects are dealt into :data:`FOLDS`
   folds; each candidate is fitted on the other folds and scored on the held-out one by
   (a) the mean ``-log p`` of the held-out poses, (b) the share of depth flags the prior
   proposes right (:mod:`.propose`) for held-out poses seen from random views, on links
   leaving the image plane by more than 10 degrees, and (c) the PA-MPJPE of the MAP lift
   (:mod:`engine.keypose_map`) of held-out poses clicked with 2 px of noise (:func:`map_error`).
   The candidate with the best (c) (ties: (b)) is refitted on everything and written.
3. The figures go into the file's ``info`` and are printed (for BENCHMARKS.md).

Never pointed at ../shared/data/mocap: those are the evaluation clips.
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import EngineError
from ..skeleton import L, LINKS as LINKS_, bone_lengths, default_limb_lengths
from . import bvh, deepmimic, fit
from .features import directions_of, features, mirrored
from .model import DEFAULT_PATH, save
from .propose import propose_flags

ROOT = Path(__file__).resolve().parents[2]
DATA = next((p / "shared" / "data" / "prior" for p in ROOT.parents
             if (p / "shared" / "data" / "prior").is_dir()), ROOT.parent / "shared" / "data" / "prior")
"""``../shared/data/prior`` of the clone (or of a folder above it, for a git worktree)."""
FOLDS = 3
THIN = 2
"""Every THIN-th frame is used (the files are at about 30 fps: neighbours are near copies)."""
SEED = 0
CANDIDATES = ("gaussian", "ppca16", "gmm4")
OUT_OF_PLANE = np.sin(np.radians(10.0))


def _subject(path: Path, data: Path) -> int:
    rel = path.relative_to(data).as_posix()
    if rel.startswith("papagina"):
        group = rel.split("/")[-2]
        if group == "salsa":
            return 60 if int(re.findall(r"\d+", path.stem)[0]) <= 15 else 61
        return {"martial": 135, "indian": 94}[group]
    if rel.startswith("IClone"):
        return int(path.stem.split("_")[1])
    return int(path.parent.name)


def training_files(data: Path) -> list:
    """(path, subject) of every training file, sorted."""
    files = sorted(p for p in data.rglob("*.bvh"))
    files += sorted(p for p in (data / "arpspoof_Jump" / "data" / "vae" / "txt").rglob("*.txt"))
    if not files:
        raise EngineError(f"no training files (*.bvh, DeepMimic *.txt) under {data}")
    return [(p, _subject(p, data)) for p in files]


def read_all(data: Path, progress=print):
    """Joints of every training frame, thinned.

    Returns
    -------
    joints : ndarray of shape (N, J, 3)
    subject : ndarray of shape (N,), int
    log_ratio : ndarray of shape (M, L)
        Per file: log of each (symmetrised) link length over the table's, after the best
        common scale.
    """
    character = deepmimic.read_character(data / "arpspoof_Jump" / "data" / "characters" / "humanoid3d.txt")
    table = default_limb_lengths(1.0)
    out, subj, ratios = [], [], []
    for path, s in training_files(data):
        joints = (deepmimic.read_motion(path, character) if path.suffix == ".txt" else bvh.read_bvh(path))
        joints = joints[::THIN]
        out.append(joints)
        subj.append(np.full(len(joints), s))
        lens = np.median(bone_lengths(joints), axis=0)
        lens = 0.5 * (lens + lens[_MIRROR_LINKS])
        ratios.append(np.log(lens / table) - np.mean(np.log(lens / table)))
    progress(f"read {len(out)} files, {sum(map(len, out))} frames")
    return np.concatenate(out), np.concatenate(subj), np.array(ratios)


def _mirror_links():
    from ..skeleton import SYMMETRIC_LINKS
    m = np.arange(L)
    for a, b in SYMMETRIC_LINKS:
        m[a], m[b] = b, a
    return m


_MIRROR_LINKS = _mirror_links()


def random_views(directions, seed: int):
    """Directions seen by random cameras: any yaw, pitch -30..30 deg, roll -10..10 deg.

    The data is Y up; the camera frame is x right, y down, z away.
    """
    rng = np.random.default_rng(seed)
    n = len(directions)
    yaw = rng.uniform(-180, 180, n)
    pitch = rng.uniform(-30, 30, n)
    roll = rng.uniform(-10, 10, n)
    to_cam = np.diag([1.0, -1.0, -1.0])          # Y up, Z toward the viewer -> y down, z away
    rot = Rotation.from_euler("ZXY", np.stack([roll, pitch, yaw], 1), degrees=True)
    return np.einsum("nij,nlj->nli", to_cam @ rot.as_matrix(), directions)


def flag_accuracy(prior, directions, seed: int):
    """Share of flags proposed right on links leaving the image plane by > 10 degrees, and the
    mean number of doubtful flags (p < 0.9) per pose."""
    cam = random_views(directions, seed)
    flags, prob = propose_flags(prior, cam)
    truth = np.where(cam[..., 2] >= 0, 1, -1)
    out = np.abs(cam[..., 2]) > OUT_OF_PLANE
    return float((flags == truth)[out].mean()), float((prob < 0.9).sum(1).mean())


def map_error(prior, directions, seed: int, noise_px=2.0, figure_px=160.0):
    """PA-MPJPE (mm, 1.7 m person) of the MAP lift (:mod:`engine.keypose_map`) of held-out
    poses seen from random views, clicked with ``noise_px`` of noise on a ``figure_px`` figure,
    every flag given: the task the prior serves, on data it has not seen."""
    from ..keypose_map import map_lift
    from ..lift import forward_kinematics
    from ..metrics import pa_mpjpe
    lengths = default_limb_lengths()
    cam = forward_kinematics(np.zeros(3), random_views(directions, seed), lengths)
    flags = np.where(cam[:, LINKS_[:, 1], 2] >= cam[:, LINKS_[:, 0], 2], 1, -1)
    rng = np.random.default_rng([seed, 1])
    clicks = cam[..., :2] * (figure_px / 1.7) + rng.normal(0.0, noise_px, cam[..., :2].shape)
    noise = 0.02 * np.ptp(clicks[..., 1], axis=1)
    joints, *_ = map_lift(clicks, flags, lengths, np.maximum(noise, 0.5), prior)
    return float(np.mean(pa_mpjpe(joints, cam)))


def make(kind: str, x):
    if kind == "gaussian":
        return fit.gaussian(x)
    if kind.startswith("ppca"):
        return fit.ppca(x, int(kind[4:]))
    return fit.gmm(x, int(kind[3:]), seed=SEED)


def select(x, dirs, subject, candidates, progress=print, test_poses=600, map_every=6):
    """Leave-subjects-out figures of every candidate: {kind: {"nll", "flags", "doubtful"}}."""
    subjects = np.unique(subject)
    fold_of = {s: i % FOLDS for i, s in enumerate(subjects)}
    fold = np.array([fold_of[s] for s in subject])
    figures = {}
    for kind in candidates:
        nll, acc, doubt, err = [], [], [], []
        for f in range(FOLDS):
            train, test = fold != f, np.flatnonzero(fold == f)
            prior = make(kind, x[train])
            nll.append(float(prior.neg_log_density(x[test]).mean()))
            pick = test[np.linspace(0, len(test) - 1, test_poses).astype(int)]
            a, dd = flag_accuracy(prior, dirs[pick], SEED + f)
            acc.append(a)
            doubt.append(dd)
            err.append(map_error(prior, dirs[pick[::map_every]], SEED + f))
        figures[kind] = {"nll": float(np.mean(nll)), "flags": float(np.mean(acc)),
                         "doubtful": float(np.mean(doubt)), "map_mm": float(np.mean(err))}
        progress(f"{kind}: held-out -log p {figures[kind]['nll']:.2f}, flags right "
                 f"{figures[kind]['flags']:.3f}, doubtful per pose {figures[kind]['doubtful']:.1f}, "
                 f"MAP lift PA-MPJPE {figures[kind]['map_mm']:.1f} mm")
    return figures


def build(data=DATA, out=DEFAULT_PATH, candidates=CANDIDATES, progress=print, save_all=None):
    """Read, select, fit and write the prior; returns the written path.

    ``save_all``: a folder to write every candidate fitted to all the data as
    ``pose_prior_<kind>.npz`` too (for the bench's ablation; not committed).
    """
    t0 = time.perf_counter()
    data = Path(data)
    if not data.is_dir():
        raise EngineError(f"prior training data {data} not found")
    joints, subject, log_ratio = read_all(data, progress)
    both = np.concatenate([joints, mirrored(joints)])
    subject = np.concatenate([subject, subject])
    dirs = directions_of(both)
    x = features(dirs)
    figures = select(x, dirs, subject, candidates, progress)
    best = min(candidates, key=lambda k: (round(figures[k]["map_mm"], 1), -figures[k]["flags"]))
    if save_all is not None:
        Path(save_all).mkdir(parents=True, exist_ok=True)
        for kind in candidates:
            other = make(kind, x)
            other.length_log_ratio = np.array([log_ratio.mean(0), log_ratio.min(0), log_ratio.max(0)])
            other.length_log_std = np.maximum(log_ratio.std(0), 0.02)
            other.info = {"chosen": kind, "selection": figures}
            save(other, Path(save_all) / f"pose_prior_{kind}.npz")
    prior = make(best, x)
    prior.length_log_ratio = np.array([log_ratio.mean(0), log_ratio.min(0), log_ratio.max(0)])
    prior.length_log_std = np.maximum(log_ratio.std(0), 0.02)
    prior.info = {"data": "CMU mocap via ../shared/data/prior (see its README)",
                  "frames": int(len(joints)), "with_mirrored": int(len(both)), "thin": THIN,
                  "subjects": [int(s) for s in np.unique(subject)], "selection": figures,
                  "chosen": best, "folds": FOLDS}
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save(prior, out)
    progress(f"chose {best}; wrote {out} in {time.perf_counter() - t0:.0f} s")
    return Path(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m engine.prior.build", description=__doc__.split("\n")[0])
    p.add_argument("--data", default=str(DATA), help="training data folder (default ../shared/data/prior)")
    p.add_argument("--out", default=str(DEFAULT_PATH))
    p.add_argument("--candidates", default=",".join(CANDIDATES),
                   help=f"comma-separated models to compare (default {','.join(CANDIDATES)})")
    p.add_argument("--save-all", help="also write every candidate, fitted to all the data, into this folder")
    args = p.parse_args(argv)
    if "mocap" in Path(args.data).resolve().parts:
        print("error: the mocap folder holds the evaluation clips; never fit the prior to it", file=sys.stderr)
        return 2
    try:
        build(args.data, args.out, tuple(args.candidates.split(",")), save_all=args.save_all)
    except EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
