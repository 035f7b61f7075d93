"""The set-up check on real footage: learn the subject from the marks, say what is weak.

:func:`engine.localise.learn_head_feet` learns each target's colours against the whole frame
and wants a round blob of them at every mark.  Broadcast video defeats both: dark shoes are
the colour of a banner's lettering and of the barbell's plates, so no colour is the shoes'
alone over the frame.  What the tracker needs is the target against what surrounds it (it
searches near the last position), so when the frame-wide model finds no blob at a mark,
:func:`learn_subject` learns again against the *local surround* (a disc of
:data:`SURROUND` x height around the marks, plus the rest of the subject) and takes the
reference responses from a search window around the marks.  A mark with still no round blob
is accepted as the person placed it, and named as weak.  When, in addition, OpenCV's people
detector finds nobody at the marks, the set-up frame is refused with the weak mark named and
better frames proposed (:mod:`engine.person`).
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from . import localise as loc
from .localise import colour, support

SURROUND = 0.25
"""Radius (x the person's height) of the surround each target's colours are learnt against."""
WINDOW = 0.25
"""Half-size (x height) of the window around the marks the reference responses come from."""
PROPOSALS = 3
"""Other set-up frames named when the set-up frame is refused."""


def _local_model(image: np.ndarray, setup: dict) -> "loc.HeadFeetModel":
    """Colour models of head and feet against their local surround and the rest of the subject."""
    import cv2
    height = loc.estimate_height(setup)
    bins = colour._bin_index(cv2.cvtColor(image, cv2.COLOR_BGR2Lab))
    body = colour._body_strip(image.shape, setup, height) > 0
    hists = []
    for marks, radius in (([setup["head"]], loc.HEAD_RADIUS * height),
                          ([setup["l_foot"], setup["r_foot"]], loc.FOOT_RADIUS * height)):
        keep = colour._disc_mask(image.shape, marks, 1.5 * radius) == 0
        near = colour._disc_mask(image.shape, marks, SURROUND * height) > 0
        hists.append(colour._ratio_histogram(bins, colour._kernel_weights(image.shape, marks, radius),
                                          [(keep & near).astype(float), (keep & body).astype(float)]))
    return loc.HeadFeetModel(hists[0], hists[1], height, 1.0, 1.0, dict(setup), (image.shape[1], image.shape[0]))


def _window(points, height: float):
    p = np.asarray(points, float).reshape(-1, 2)
    m = WINDOW * height
    return (p[:, 0].min() - m, p[:, 1].min() - m, p[:, 0].max() + m, p[:, 1].max() + m)


def _references(image: np.ndarray, model) -> tuple:
    """Set each target's reference response from blobs near its marks; the targets with none."""
    s = model.setup
    marks = {"head": np.asarray([s["head"]], float), "feet": np.asarray([s["l_foot"], s["r_foot"]], float)}
    cand = loc.detect_candidates(image, model, model.height, head_window=_window(marks["head"], model.height),
                                 feet_window=_window(marks["feet"], model.height))
    weak = []
    for name, radius in (("head", loc.HEAD_RADIUS * model.height), ("feet", 2 * loc.FOOT_RADIUS * model.height)):
        pos, score = getattr(cand, name), getattr(cand, name + "_score")
        d = np.linalg.norm(pos[None, :, :] - marks[name][:, None, :], axis=2)
        near = np.where(d < radius, score[None, :], 0.0).max(axis=1)
        if np.any(near > 0):
            setattr(model, name + "_ref", float(near[near > 0].mean()))
        else:
            # Accept the marks: scores become shares of the best blob around them, so the
            # tracker's "missing" threshold keeps its meaning.
            best = float(np.nanmax(score)) if np.any(score > 0) else 1.0
            setattr(model, name + "_ref", best)
            weak.append(name)
    return model, weak


def learn_subject(image: np.ndarray, setup: dict):
    """Head and feet models from the set-up frame, falling back to the local surround.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
        The set-up frame.
    setup : dict
        ``{"frame", "head", "l_foot", "r_foot"}`` px.

    Returns
    -------
    model : HeadFeetModel
    notes : list of str
        What was weak, for the analysis' warnings (empty when the frame-wide model held).
    weak : list of str
        Targets (``"head"``, ``"feet"``) with no round blob at their marks even locally.

    Raises
    ------
    EngineError
        Marks outside the image or too close together (:func:`engine.localise.learn_head_feet`).
    """
    try:
        return loc.learn_head_feet(image, setup), [], []
    except EngineError as exc:
        if "no round" not in str(exc):
            raise
    model, weak = _references(image, _local_model(image, setup))
    if support.ENABLED:   # the head guard (engine/localise/support.py), off: see there
        colour.attach_torso(model, image)
    frame = setup.get("frame")
    notes = [f"set-up frame {frame}: the head and feet colours are learnt against their surroundings "
             "(over the whole frame, other things share them)"]
    for name in weak:
        notes.append(f"set-up frame {frame}: no round {name}-coloured blob at the marked {name}; your marks are "
                     f"used as placed, and the {name} tracking may be weak")
    return model, notes, weak


def check_setup(source, setup: dict, progress=None) -> list:
    """Check the set-up marks on their frame; refuse it only when the person is not found there.

    Parameters
    ----------
    source : FrameSource
    setup : dict
        ``{"frame", "head", "l_foot", "r_foot"}`` px, ``frame`` indexing ``source``.
    progress : callable, optional

    Returns
    -------
    list of str
        Warnings (weak marks accepted).

    Raises
    ------
    EngineError
        A mark with no blob where, in addition, no person is detected at the marks: names
        the weak mark and proposes other set-up frames.
    """
    from .person import detect_people, rank_frames

    frame = int(setup["frame"])
    image = source.read(frame)
    _, notes, weak = learn_subject(image, setup)
    if not weak:
        return notes
    centre = np.mean([setup["head"], setup["l_foot"], setup["r_foot"]], axis=0)
    marks = [setup["head"], setup["l_foot"], setup["r_foot"]]
    if any(all(p.contains(m) for m in marks) for p in detect_people(image, faces=False)):
        return notes + [f"set-up frame {frame}: a person is detected at the marks, so they are accepted"]
    ranked = [r for r in rank_frames(source, near=centre, progress=progress) if r[0] != frame][:PROPOSALS]
    where = getattr(source, "path", "video")
    others = (f"frames where a person stands clear: {', '.join(str(f) for f, _, _ in ranked)}" if ranked
              else "no frame sampled shows a person clearly: choose one where the head and both feet are in plain view")
    raise EngineError(f"{where}: set-up frame {frame}: the {' and the '.join(weak)} mark"
                      f"{'s are' if len(weak) > 1 else ' is'} weak (no round {'/'.join(weak)}-coloured blob at "
                      f"the mark) and no person is detected there; check the marks, or choose another set-up "
                      f"frame ({others})")


def propose_setup(source, frame=None, progress=None):
    """A set-up frame and marks to propose, from OpenCV's people detector.

    Parameters
    ----------
    source : FrameSource
    frame : int, optional
        Propose marks on this frame only; default the frame where the person is most clearly
        visible and upright (:func:`engine.person.propose_setup_frame`).
    progress : callable, optional

    Returns
    -------
    (frame, marks) or None
        ``marks`` ``{"head", "l_foot", "r_foot"}`` px (local frame numbering); None when
        nobody is found.
    """
    from .person import propose_marks, propose_setup_frame, rank_frames
    if frame is None:
        return propose_setup_frame(source, progress=progress)
    ranked = rank_frames(source, frames=[int(frame)])
    return None if not ranked else (int(frame), propose_marks(ranked[0][2]))


def draw_marks(image: np.ndarray, marks: dict, path) -> None:
    """Write ``image`` with ``marks`` drawn (head circle, feet: l green, r red), enlarged x2."""
    import cv2
    from .fileio import atomic_write_bytes
    big = cv2.resize(image, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    colours = {"head": (255, 255, 0), "l_foot": (0, 220, 0), "r_foot": (0, 0, 255)}
    for name, (x, y) in marks.items():
        c = (int(round(2 * x + 0.5)), int(round(2 * y + 0.5)))
        cv2.circle(big, c, 9, colours.get(name, (255, 255, 255)), 2)
        cv2.putText(big, name, (c[0] + 10, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colours.get(name, (255,) * 3), 1)
    ok, buf = cv2.imencode(".png", big)
    if ok:
        atomic_write_bytes(path, buf.tobytes())


def person_gate(model, notes: list, size):
    """The person region gating the tracker's candidates, on footage that needed the local
    surround (the frame-wide colours recur in the background), else None (unchanged tracking).

    Returns
    -------
    engine.person_gate.PersonGate or None
    """
    if not notes:
        return None
    from .person_gate import PersonGate
    return PersonGate(model.setup, model.height, size)
