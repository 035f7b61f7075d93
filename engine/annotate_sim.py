"""A simulated annotator: what a careful person would click on the frames asked for.

For tests, benchmarks and the demo it answers in the annotation format of
:mod:`engine.annotations`, from a scene's truth (``truth.npz``):

* **joints**: the truth's 2D joints plus Gaussian pixel noise, ``sigma_px`` at 640x360 and
  proportionally more on larger images (the person, and a click's slack, grow with the
  image: the factor is the ratio of image diagonals).  A person also marks joints they
  cannot see (hidden behind the body, truth ``visible`` False, or outside the picture),
  guessing from the limbs around them; such guesses get ``hidden_factor`` (3) times the
  noise, a few pixels at 640x360, about the size of a hidden joint's plausible region.
* **depth flags**: every link's "toward"/"away" from the truth's depth order (camera z of
  child against parent), which a person reads off the picture.
* **limb lengths**: not given (``null``), so the anthropometric table applies: a person
  does not know the subject's true bone lengths.
* **set-up marks** (:func:`setup_marks`): head centre and both shoe centres on one frame.

The noise of frame ``f`` depends only on ``(seed, f)``, so asking for more frames never
changes the answers already given.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from . import EngineError
from .annotations import Annotations, save
from .skeleton import J, JOINT_INDEX, JOINT_NAMES, LINKS

REFERENCE_SIZE = (640, 360)
HIDDEN_FACTOR = 3.0


def noise_scale(width: float, height: float, sigma_px: float = 2.0) -> float:
    """``sigma_px`` given at 640x360, scaled by the ratio of image diagonals."""
    return float(sigma_px) * float(np.hypot(width, height) / np.hypot(*REFERENCE_SIZE))


def _size(truth: dict) -> tuple:
    try:
        return int(np.asarray(truth["width"])), int(np.asarray(truth["height"]))
    except KeyError as exc:
        raise EngineError(f"truth lacks {exc.args[0]!r} (image size)") from None


def _require(truth: dict, keys) -> None:
    missing = [k for k in keys if k not in truth]
    if missing:
        raise EngineError(f"truth lacks {missing}")


def _frames(truth: dict, frames) -> np.ndarray:
    _require(truth, ("joints_2d",))
    n = np.asarray(truth["joints_2d"]).shape[0]
    try:
        arr = np.unique(np.asarray(list(frames), dtype=np.int64))
    except (TypeError, ValueError):
        raise EngineError(f"frames must be integers, got {frames!r}") from None
    bad = arr[(arr < 0) | (arr >= n)]
    if bad.size:
        raise EngineError(f"frame {int(bad[0])} is outside the truth's frames 0..{n - 1}")
    pts = np.asarray(truth["joints_2d"], np.float64)[arr]
    nonfinite = np.argwhere(~np.isfinite(pts).all(axis=-1))
    if nonfinite.size:
        k, j = nonfinite[0]
        raise EngineError(f"truth joints_2d is not finite at frame {int(arr[k])}, joint {JOINT_NAMES[j]}")
    return arr


def _rng(seed: int, frame: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(frame)])


def depth_flags(joints_cam: np.ndarray) -> np.ndarray:
    """Every link's depth flag from camera-frame joints.

    Parameters
    ----------
    joints_cam : ndarray of shape (..., J, 3)
        z away from the camera.

    Returns
    -------
    ndarray of shape (..., L), int8
        +1 where the child is deeper than the parent ("away"), else -1 ("toward"); a link
        exactly in the image plane gets "away" (either is right there).
    """
    joints_cam = np.asarray(joints_cam, np.float64)
    dz = joints_cam[..., LINKS[:, 1], 2] - joints_cam[..., LINKS[:, 0], 2]
    return np.where(dz >= 0, 1, -1).astype(np.int8)


def joint_bias(seed: int, bias: float) -> np.ndarray:
    """Systematic click offsets of one run: (J, 2), in units of the figure's height.

    Each joint's offset is a 2D normal draw of standard deviation ``bias`` per axis, fixed
    by ``seed`` for the whole run (a person places a hip low on every frame, not at random).
    """
    return float(bias) * np.random.default_rng([int(seed), 7919]).standard_normal((J, 2))


def simulate(truth: dict, frames, sigma_px: float = 2.0, seed: int = 0, parts=None,
             hidden_factor: float = HIDDEN_FACTOR, setup_frame=None, video: str = "",
             bias: float = 0.0, flags: str = "all", prior=None) -> Annotations:
    """Annotate ``frames`` of a scene as a careful person would.

    Parameters
    ----------
    truth : dict of arrays
        ``joints_2d (N, J, 2)`` px, ``joints_cam (N, J, 3)``, ``width``, ``height``;
        ``visible (N, J)`` optional (all visible without it); ``feet_2d (N, 2, 2)`` when
        ``setup_frame`` is given.
    frames : iterable of int
        0-based frames to annotate (duplicates ignored).
    sigma_px : float
        Click noise (standard deviation per axis) at 640x360.
    seed : int
    parts : None, list of str, or list of K lists of str
        Which keyframe sets chose each frame (``"upper"``/``"lower"``); None means both, a
        single list applies to every frame, otherwise one list per frame of sorted unique
        ``frames``.
    hidden_factor : float
        Noise multiplier for joints the person cannot see.
    setup_frame : int, optional
        Also place the set-up marks (:func:`setup_marks`) on this frame.
    video : str
        Written to the file as information.
    bias : float
        Systematic per-joint offsets (:func:`joint_bias`), as a share of the figure's height
        in the image (truth ``height_px``, else the 2D joints' extent); 0 = none.
    flags : {"all", "doubtful"}
        "all": every depth flag set from the truth.  "doubtful": the pose prior proposes the
        flags (:func:`engine.prior.propose.propose_from_clicks` on the noisy clicks) and the
        person sets only those below :data:`engine.prior.propose.DOUBTFUL`; the others stay as
        proposed, right or wrong, and are listed in ``Annotations.proposed``.
    prior : PosePrior or path, optional
        The prior of ``flags="doubtful"`` (default the committed one).

    Returns
    -------
    Annotations
    """
    _require(truth, ("joints_2d", "joints_cam"))
    frames = _frames(truth, frames)
    width, height = _size(truth)
    sigma = noise_scale(width, height, sigma_px)
    pts = np.asarray(truth["joints_2d"], np.float64)[frames]                 # (K, J, 2)
    visible = (np.asarray(truth["visible"], bool)[frames] if "visible" in truth
               else np.ones(pts.shape[:2], bool))
    inside = (pts >= 0).all(axis=-1) & (pts[..., 0] < width) & (pts[..., 1] < height)
    per_joint = np.where(visible & inside, sigma, sigma * hidden_factor)     # (K, J)
    noise = np.stack([_rng(seed, f).standard_normal((J, 2)) for f in frames]) if frames.size \
        else np.zeros((0, J, 2))
    marked = pts + noise * per_joint[..., None]
    if bias:
        tall = (np.asarray(truth["height_px"], np.float64)[frames] if "height_px" in truth
                else np.ptp(pts[..., 1], axis=1))
        marked = marked + joint_bias(seed, bias)[None] * tall[:, None, None]
    true_flags = depth_flags(np.asarray(truth["joints_cam"], np.float64)[frames])
    proposed, probability = {}, {}
    if flags == "doubtful" and frames.size:
        from .prior import model, propose
        from .skeleton import LINK_NAMES
        pp = prior if isinstance(prior, model.PosePrior) else model.load(prior)
        noise_k = 0.02 * np.ptp(marked[..., 1], axis=1)
        lengths = propose.lengths_from_clicks(marked)      # what the panel's proposals use
        guess, prob = propose.propose_from_clicks(pp, marked, lengths, noise_k)
        doubtful = prob < propose.DOUBTFUL
        set_now = np.where(doubtful, true_flags, 0)
        guess, _ = propose.propose_from_clicks(pp, marked, lengths, noise_k, set_now)
        true_flags = np.where(doubtful, true_flags, guess).astype(np.int8)
        proposed = {int(f): tuple(LINK_NAMES[i] for i in np.flatnonzero(~doubtful[k]))
                    for k, f in enumerate(frames)}
        probability = {int(f): {LINK_NAMES[i]: float(prob[k, i]) for i in np.flatnonzero(~doubtful[k])}
                       for k, f in enumerate(frames)}
    elif flags != "all":
        raise EngineError(f"flags must be 'all' or 'doubtful', got {flags!r}")
    flags = true_flags

    if parts is None:
        rows = [["upper", "lower"]] * frames.size
    elif all(isinstance(p, str) for p in parts):
        rows = [list(parts)] * frames.size
    else:
        rows = [list(p) for p in parts]
        if len(rows) != frames.size:
            raise EngineError(f"parts has {len(rows)} entries for {frames.size} frames")
    ann = Annotations(image_size=(width, height), video=video)
    for k, f in enumerate(frames):
        ann.set_keyframe(int(f), marked[k], flags[k], rows[k])
    ann.proposed = proposed
    ann.probability = probability if proposed else {}
    if setup_frame is not None:
        ann.setup = setup_marks(truth, setup_frame, sigma_px=sigma_px, seed=seed)
    return ann


def setup_marks(truth: dict, frame: int, sigma_px: float = 2.0, seed: int = 0) -> dict:
    """The set-up marks on one frame: head centre and both shoe centres, with click noise.

    Parameters
    ----------
    truth : dict of arrays
        ``joints_2d (N, J, 2)``, ``feet_2d (N, 2, 2)`` (left, right), ``width``, ``height``.
    frame : int
    sigma_px : float
        Click noise at 640x360 (scaled as in :func:`simulate`).
    seed : int

    Returns
    -------
    dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}``, the form
        :attr:`engine.annotations.Annotations.setup` takes.
    """
    frame = int(_frames(truth, [frame])[0])
    if "feet_2d" not in truth:
        raise EngineError("truth lacks 'feet_2d' (shoe centres) needed for the set-up marks")
    feet = np.asarray(truth["feet_2d"], np.float64)[frame]
    if feet.shape != (2, 2) or not np.isfinite(feet).all():
        raise EngineError(f"truth feet_2d at frame {frame} is not two finite points")
    sigma = noise_scale(*_size(truth), sigma_px)
    # A stream apart from the keyframe joints' so that marking the same frame twice
    # does not give the head exactly the keyframe's head.
    noise = np.random.default_rng([int(seed), frame, 1]).standard_normal((3, 2)) * sigma
    head = np.asarray(truth["joints_2d"], np.float64)[frame, JOINT_INDEX["head"]] + noise[0]
    return {"frame": frame,
            "head": tuple(float(v) for v in head),
            "l_foot": tuple(float(v) for v in feet[0] + noise[1]),
            "r_foot": tuple(float(v) for v in feet[1] + noise[2])}


def _parse_frames(text: str) -> list:
    try:
        return [int(t) for t in text.replace(" ", "").split(",") if t]
    except ValueError:
        raise EngineError(f"--frames must be comma-separated integers, got {text!r}") from None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m engine.annotate_sim",
                                     description="Simulated annotator: write annotations from a scene's truth.")
    parser.add_argument("--truth", required=True, help="truth.npz of a scene")
    parser.add_argument("--frames", required=True, help="comma-separated 0-based frames, e.g. 3,17,40")
    parser.add_argument("--out", required=True, help="annotation JSON to write (an existing one is backed up)")
    parser.add_argument("--setup-frame", type=int, help="also place the set-up marks on this frame")
    parser.add_argument("--sigma", type=float, default=2.0, help="click noise in px at 640x360 (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bias", type=float, default=0.0,
                        help="systematic per-joint offsets, share of the figure's height (e.g. 0.02)")
    parser.add_argument("--flags", choices=("all", "doubtful"), default="all",
                        help="set every depth flag, or only those the pose prior doubts")
    parser.add_argument("--video", default="", help="video name to record in the file")
    args = parser.parse_args(argv)
    from .evaluate import load_truth
    try:
        truth = load_truth(args.truth)
        ann = simulate(truth, _parse_frames(args.frames), sigma_px=args.sigma, seed=args.seed,
                       setup_frame=args.setup_frame, video=args.video, bias=args.bias, flags=args.flags)
        saved = save(ann, args.out)
    except EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({len(ann.frames)} keyframes" + (f", backup {saved}" if saved else "") + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
