"""2D-joint providers: where every frame's 2D joints come from, chosen once by name.

A provider is ``provide(source, analysis, annotations, progress=None) -> (joints_2d (N, J, 2)
px, confidence (N, J) in [0, 1])``, NaN only where the confidence is 0, rows those of
``source``.  :func:`runner.phases.reconstruct_arrays` (the panel's Reconstruct and the
batch alike) calls the one named in ``Settings.joints_2d`` / ``--joints-2d``.  The paper's
joint transfer from the annotated keyframes (:func:`engine.transfer.transfer`) is
``"transfer"``; a 2D detector would be one more function and one more entry in
:data:`PROVIDERS`.
"""
from __future__ import annotations

from ..engine import EngineError


def transfer(source, analysis, annotations, progress=None):
    """The keyframes' clicked joints transferred to every frame (Loy et al. section 3)."""
    from ..engine.transfer import transfer as transfer_joints
    return transfer_joints(source, analysis, annotations, progress=progress)


PROVIDERS = {"transfer": transfer}
NAMES = tuple(PROVIDERS)


def get(name: str):
    """The provider called ``name``; EngineError naming the known ones otherwise."""
    try:
        return PROVIDERS[name]
    except KeyError:
        raise EngineError(f"2D joints: no provider {name!r}; known: {', '.join(NAMES)}") from None
