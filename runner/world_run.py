"""The world stage as a run calls it: camera motion, ground, the world-frame arrays and the
contact fit (:func:`engine.world.world_stage`), for the panel, the batch and the report's
old-lift comparison alike (:mod:`runner.phases` re-exports :func:`world_arrays`)."""
from __future__ import annotations


def world_arrays(source, analysis, arrays: dict, *, height_m: float, focal_px, cache, progress=None,
                 contact_fit: bool = True, solver: str = "lsq"):
    """Camera motion and the world-frame arrays (:func:`engine.world.world_stage`), for the
    panel and the batch: ``(arrays, notes)``.

    With ``contact_fit`` (and the lsq refinement) the poses are refined again with the
    contact feet held by the ground, beside the blocks the first refinement had (the pose
    prior, when the key poses used it), so the legs stop sliding too, not only the pelvis.
    """
    from ..engine.world import world_stage
    terms = ()
    if str(arrays.get("lift_method", "")) == "map":
        from ..engine.prior import model
        from ..engine.prior.term import PosePriorTerm
        terms = (PosePriorTerm(model.load(model.DEFAULT_PATH)),)
    return world_stage(source, analysis.localisation.bbox, arrays, source.fps, height_m=height_m,
                       focal_px=focal_px, cache=cache, progress=progress,
                       contact_refine=contact_fit and solver == "lsq", extra_terms=terms)


def run_world_arrays(state, arrays: dict, progress=None):
    """:func:`world_arrays` with a batch run's settings and camera cache: ``(arrays, notes)``."""
    st = state.settings
    return world_arrays(state.source, state.analysis, arrays, height_m=st.person_height, focal_px=st.focal_px,
                        cache=st.out / "cache" / "camera-motion.npz", progress=progress,
                        contact_fit=st.contact_fit, solver=st.solver)


def world_refined(state, arrays: dict) -> dict:
    """``arrays`` after the world stage (the contact fit may refine the poses again), its
    notes unlogged: the old lift's poses at the point the run's own are scored."""
    world, _notes = run_world_arrays(state, arrays)
    return {**arrays, **world}

