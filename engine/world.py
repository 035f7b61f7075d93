"""The grounded-motion stage in one call (issue 13): camera motion, then the world placement.

:func:`world_stage` is what the batch (and the add-on) call after :func:`engine.reconstruct`;
it never fails the run: a camera the rotation-and-zoom model does not explain, or no
background to measure, leaves the result in the camera frame with a note saying why.
"""
from __future__ import annotations

from . import EngineError
from .camera_motion import estimate_camera_motion
from .ground import DEFAULT_HEIGHT_M, metres_per_unit, world_arrays
from .progress import scaled


def world_stage(source, boxes, result, fps, height_m=DEFAULT_HEIGHT_M, focal_px=None,
                cache=None, progress=None, contact_refine=False, extra_terms=()):
    """World-frame arrays for a reconstruction, and notes for the person.

    Parameters
    ----------
    source : FrameSource
    boxes : ndarray of shape (N, 4)
        The person's box per frame (``Localisation.bbox``).
    result : dict
        :func:`engine.reconstruct.reconstruct`'s arrays.
    fps : float
    height_m : float
        The person's standing height (m): the metric scale.
    focal_px : float, optional
        The first frame's focal length (px), when known.
    cache : path, optional
        Camera motion cache (``.npz``).
    progress : callable, optional
    contact_refine : bool
        Refine the poses again with the feet held by the ground
        (:func:`engine.contact_refine.refine_with_contact`): the legs move too, not only the
        pelvis; ``arrays`` then also holds the refined ``joints_3d``, ``scale``, ``root``,
        ``link_quats`` and ``outlier``.
    extra_terms : sequence of Term
        With ``contact_refine``: the blocks the first refinement had (the pose prior).

    Returns
    -------
    arrays : dict
        ``joints_world``, ``camera_R``, ``camera_t``, ``focal_px``, ``contact``,
        ``camera_flagged``, ``person_height_m``; empty when the world cannot be placed.
    notes : list of str

    Raises
    ------
    EngineError
        A non-human ``height_m`` or a non-positive ``focal_px`` (bad options, not bad footage).
    engine.Cancelled
    """
    metres_per_unit(result["limb_lengths"], height_m)        # a bad height is the caller's error
    try:
        camera = estimate_camera_motion(source, boxes, focal_px=focal_px, cache=cache,
                                        progress=scaled(progress, 0.0, 0.95, len(source)))
    except EngineError as exc:
        if "focal length" in str(exc):
            raise
        return {}, [f"{exc}; world-frame arrays not written: the result stays in the camera frame"]
    notes = list(camera.warnings)
    if not camera.model_ok:
        notes.append("world-frame arrays not written: the result stays in the camera frame")
        return {}, notes
    refined = {}
    if contact_refine:
        from .contact_refine import refine_with_contact
        new = refine_with_contact(result, camera, fps, height_m, extra_terms=extra_terms,
                                  progress=scaled(progress, 0.95, 1.0, len(source)))
        refined = {key: new[key] for key in ("joints_3d", "scale", "root", "link_quats", "outlier")}
        result = new
    arrays = world_arrays(result, camera, fps, height_m)
    arrays.update(refined)
    n_contact = arrays["contact"].any(axis=1).mean()
    notes.append(f"world placement: a foot on the ground on {100 * n_contact:.0f}% of frames, "
                 f"person {height_m:.2f} m, focal length {camera.focal_source} "
                 f"({camera.focal_px[0]:.0f} px at the first frame)")
    return arrays, notes

