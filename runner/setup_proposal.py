"""The batch's set-up proposal: which frame to mark and where the marks probably go (bpy-free).

With no ``--setup-frame``, the frame where OpenCV's people detector sees the person most
clearly, upright and facing the camera (:func:`engine.setup_check.propose_setup`); the marks
it proposes go into ``DIR/setup_proposal.json`` and ``DIR/setup_proposal.png`` for the person
to check and copy, never into the annotation file unconfirmed.
"""
from __future__ import annotations

from ..engine import EngineError
from ..engine.fileio import atomic_write_json


def propose(source, settings, setup_frame: int, progress=None):
    """(set-up frame in video numbering, a sentence for the message naming the proposal)."""
    from ..engine.setup_check import draw_marks, propose_setup
    start = int(getattr(source, "start", 0))
    try:
        found = propose_setup(source, None if settings.setup_frame is None else setup_frame - start,
                              progress=progress)
    except EngineError:
        found = None
    if found is None:
        return setup_frame, ""
    frame, marks = found
    frame += start
    out = settings.out
    atomic_write_json(out / "setup_proposal.json", {"frame": int(frame),
                                                    **{k: [round(v, 1) for v in xy] for k, xy in marks.items()}})
    image = source.read(frame - start)
    if image is not None:
        draw_marks(image, marks, out / "setup_proposal.png")
    shown = ", ".join(f"{k} ({xy[0]:.0f}, {xy[1]:.0f})" for k, xy in marks.items())
    return frame, (f"; proposed from the people detector: frame {frame}, {shown} "
                   f"({out / 'setup_proposal.png'}; check them: they are a guess)")
