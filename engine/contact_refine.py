"""The refinement again, with the feet held by the ground (issue 13, part 3).

:func:`refine_with_contact`: a first world solve (:func:`engine.ground.ground_solve`) gives the
pelvis path, the contact runs and the plane; the lsq refinement is then run again from the same
smooth estimate with :class:`engine.contact_term.ContactTerm` added, so the legs (not only the
pelvis) move to keep a contact foot still in the world and on the plane and every foot above
it.  The world arrays are then solved from the refined poses as before.
"""
from __future__ import annotations

import numpy as np

from .contact_term import ContactTerm
from .ground import DEFAULT_HEIGHT_M, ground_solve, metres_per_unit
from .interpolate import link_quaternions
from .refine import refine
from .skeleton import ROOT


def contact_term(result, camera, fps, height_m=DEFAULT_HEIGHT_M) -> ContactTerm:
    """The contact block for ``result`` under ``camera`` (:class:`engine.camera_motion.CameraMotion`)."""
    pp = np.asarray(result.get("principal_point", camera.principal_point), float)
    g = ground_solve(np.asarray(result["joints_3d"], float), result["scale"], pp, camera.R, camera.focal_px,
                     result["limb_lengths"], fps, height_m, True, camera.principal_point)
    k = metres_per_unit(result["limb_lengths"], height_m)
    return ContactTerm(camera.R, g["T"], k, g["normal"], g["h"], g["contact"])


def refine_with_contact(result, camera, fps, height_m=DEFAULT_HEIGHT_M, extra_terms=(), progress=None) -> dict:
    """``result`` with ``joints_3d``, ``scale``, ``root`` and ``link_quats`` refined under contact.

    Parameters
    ----------
    result : dict
        :func:`engine.reconstruct.reconstruct`'s arrays (``initial_joints_3d``,
        ``joints_2d``, ``confidence``, ``principal_point``, ``limb_lengths``, ...).
    camera : engine.camera_motion.CameraMotion
    fps : float
    height_m : float
    extra_terms : sequence of Term
        The blocks the first refinement had besides the default ones (the pose prior).
    progress : callable, optional

    Returns
    -------
    dict
        A copy of ``result``; the other arrays are unchanged.
    """
    term = contact_term(result, camera, fps, height_m)
    centre = np.asarray(result["principal_point"], float)
    conf = np.asarray(result["confidence"], float)
    x2 = np.nan_to_num(np.asarray(result["joints_2d"], float) - centre)
    fit = refine(result["initial_joints_3d"], x2, conf, result["limb_lengths"], solver="lsq", fps=fps,
                 progress=progress, extra_terms=list(extra_terms) + [term])
    out = dict(result)
    out["joints_3d"], out["scale"] = fit["joints_3d"], np.asarray(fit["scale"], float)
    out["root"] = fit["joints_3d"][:, ROOT].copy()
    out["link_quats"] = link_quaternions(fit["joints_3d"])
    out["outlier"] = fit["outlier"]
    return out
