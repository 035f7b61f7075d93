"""Error measures of a reconstruction against ground truth, as plain functions on arrays.

Conventions (ARCHITECTURE.md): N frames, J = 15 joints, L = 14 links; 3D points in a camera
frame (OpenCV: x right, y down, z away from the camera); pixels (x, y) from the top-left.
Truth is in metres; the reconstruction is in the unit of its limb lengths, so every 3D
measure first brings it to the truth's scale (per frame for PA-MPJPE, one factor for the
whole sequence otherwise).  Functions that return per-frame or per-joint arrays leave the
averaging to the caller; masked-out entries are NaN there and the ``mean_*`` helpers skip
them and say how many were used.

Alignment choices, and why:

* **PA-MPJPE** aligns each frame by a similarity (rotation, scale, translation; a proper
  rotation, never a reflection, so a mirrored pose is an error).  It measures pose shape
  only.
* **MPJPE** uses one scale for the whole sequence and subtracts the pelvis in every frame,
  in the main camera's frame, without any rotation: a limb whose depth is flipped, or a
  body turned the wrong way, counts fully.  The pelvis itself (zero by construction) is
  left out of the mean.
* **Reference view**: the reconstruction is turned into the reference camera's frame with the
  known relative rotation ``R_ref R^T``, brought to metres with the global scale, placed at
  the true pelvis position in that camera and projected *in perspective* through ``K_ref``.
  A perfect 3D reconstruction then reproduces the reference image exactly; any residue is
  the reconstruction's own error (wrong depths, and the small rotation an orthographic fit
  of a perspective image makes when the person is off the optical axis, see
  :func:`off_axis_angle`), not an artefact of the measure.
"""
from __future__ import annotations

import numpy as np

from . import EngineError
from .skeleton import LINKS, ROOT

MM_PER_M = 1000.0


def _weights(shape, mask) -> np.ndarray:
    """(N, J) float weights from an optional boolean mask."""
    if mask is None:
        return np.ones(shape, dtype=np.float64)
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise EngineError(f"mask has shape {mask.shape}, expected {tuple(shape)}")
    return mask.astype(np.float64)


def procrustes_align(pred: np.ndarray, truth: np.ndarray, mask=None, allow_reflection: bool = False) -> np.ndarray:
    """Per-frame similarity alignment of ``pred`` onto ``truth`` (Umeyama 1991).

    Parameters
    ----------
    pred, truth : ndarray of shape (N, J, 3)
    mask : ndarray of shape (N, J), bool, optional
        Joints that take part in the fit; all by default.
    allow_reflection : bool
        False (the default) forces a proper rotation (det +1), so a mirror image of the
        truth is *not* aligned away.

    Returns
    -------
    aligned : ndarray of shape (N, J, 3)
        ``s R pred + t`` per frame; NaN in frames with no usable joints (no weight, or
        all fitted joints at one point).
    """
    pred = np.asarray(pred, np.float64)
    truth = np.asarray(truth, np.float64)
    w = _weights(pred.shape[:2], mask)
    wsum = w.sum(axis=1)                                            # (N,)
    safe = np.where(wsum > 0, wsum, 1.0)[:, None]
    mu_p = np.einsum("nj,njc->nc", w, pred) / safe
    mu_t = np.einsum("nj,njc->nc", w, truth) / safe
    p0 = pred - mu_p[:, None]
    t0 = truth - mu_t[:, None]
    cov = np.einsum("nj,nja,njb->nab", w, t0, p0) / safe[:, :, None]   # truth x pred^T
    var_p = np.einsum("nj,njc,njc->n", w, p0, p0) / safe[:, 0]
    u, d, vt = np.linalg.svd(cov)
    sign = np.ones_like(d)
    if not allow_reflection:
        # Flip the weakest axis when U V^T would be a reflection (Umeyama's S matrix).
        sign[:, -1] = np.sign(np.linalg.det(u) * np.linalg.det(vt))
        sign[sign == 0] = 1.0
    rot = np.einsum("nab,nb,nbc->nac", u, sign, vt)
    ok = (wsum > 0) & (var_p > 1e-300)
    scale = np.where(ok, (d * sign).sum(axis=1) / np.where(ok, var_p, 1.0), np.nan)
    aligned = scale[:, None, None] * np.einsum("nab,njb->nja", rot, p0) + mu_t[:, None]
    aligned[~ok] = np.nan
    return aligned


def joint_errors(a: np.ndarray, b: np.ndarray, mask=None) -> np.ndarray:
    """Euclidean distance per joint, NaN where ``mask`` is False.

    Parameters
    ----------
    a, b : ndarray of shape (N, J, D)
    mask : ndarray of shape (N, J), bool, optional

    Returns
    -------
    ndarray of shape (N, J)
    """
    err = np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1)
    if mask is not None:
        err = np.where(_weights(err.shape, mask) > 0, err, np.nan)
    return err


def pa_mpjpe(pred: np.ndarray, truth: np.ndarray, mask=None, unit: float = MM_PER_M) -> np.ndarray:
    """Per-joint error after per-frame Procrustes alignment (similarity, no reflection).

    Parameters
    ----------
    pred : ndarray of shape (N, J, 3)
        Reconstruction, any unit.
    truth : ndarray of shape (N, J, 3)
        Truth in metres.
    mask : ndarray of shape (N, J), bool, optional
        Joints used in the fit and the error.
    unit : float
        Factor from truth units to the reported unit (1000: millimetres).

    Returns
    -------
    ndarray of shape (N, J)
        Error in ``unit``; NaN where masked or the frame could not be aligned.
    """
    aligned = procrustes_align(pred, truth, mask)
    return joint_errors(aligned, truth, mask) * unit


def root_relative(joints: np.ndarray, root: int = ROOT) -> np.ndarray:
    """Subtract the root joint in every frame: ``(N, J, D) -> (N, J, D)``."""
    joints = np.asarray(joints, np.float64)
    return joints - joints[:, root:root + 1]


def global_scale(pred: np.ndarray, truth: np.ndarray, mask=None) -> float:
    """One least-squares scale for the whole sequence, pelvis-relative, no rotation.

    ``argmin_s sum ||s p - t||^2 = sum <p, t> / sum <p, p>`` over frames and joints, with
    ``p`` and ``t`` the pelvis-relative reconstruction and truth.

    Parameters
    ----------
    pred, truth : ndarray of shape (N, J, 3)
    mask : ndarray of shape (N, J), bool, optional

    Returns
    -------
    float
        The factor taking ``pred``'s unit to ``truth``'s; clamped at 0 (a negative best fit
        would be a point reflection, which must not be credited).

    Raises
    ------
    EngineError
        If every reconstructed joint sits on the pelvis (nothing to scale).
    """
    p = root_relative(pred)
    t = root_relative(truth)
    w = _weights(p.shape[:2], mask)
    den = float(np.einsum("nj,njc,njc->", w, p, p))
    if not den > 0:
        raise EngineError("reconstruction is degenerate: every joint is at the pelvis")
    return max(float(np.einsum("nj,njc,njc->", w, p, t)) / den, 0.0)


def mpjpe_scaled(pred: np.ndarray, truth: np.ndarray, scale: float, mask=None, unit: float = MM_PER_M) -> np.ndarray:
    """Per-joint error after pelvis alignment and one global scale, in the camera frame.

    Parameters
    ----------
    pred, truth : ndarray of shape (N, J, 3)
        Both in the same camera frame (the main camera's).
    scale : float
        From :func:`global_scale`.
    mask : ndarray of shape (N, J), bool, optional
    unit : float
        Factor from truth units to the reported unit.

    Returns
    -------
    ndarray of shape (N, J)
        Error in ``unit``; NaN where masked and always at the pelvis (zero by construction).
    """
    err = joint_errors(scale * root_relative(pred), root_relative(truth), mask) * unit
    err[:, ROOT] = np.nan
    return err


def pixel_errors(pred_2d: np.ndarray, truth_2d: np.ndarray, mask=None) -> np.ndarray:
    """2D error per joint in pixels; NaN where the prediction is missing or masked.

    Parameters
    ----------
    pred_2d, truth_2d : ndarray of shape (N, J, 2)
    mask : ndarray of shape (N, J), bool, optional
        E.g. ``confidence > 0`` or the truth's ``visible``.

    Returns
    -------
    ndarray of shape (N, J)
    """
    pred_2d = np.asarray(pred_2d, np.float64)
    present = np.isfinite(pred_2d).all(axis=-1)
    if mask is not None:
        present &= _weights(present.shape, mask) > 0
    return joint_errors(np.where(present[..., None], pred_2d, 0.0), truth_2d, present)


def pck(errors: np.ndarray, reference: np.ndarray, fraction: float) -> float:
    """Share of joints whose error is at most ``fraction * reference``.

    Parameters
    ----------
    errors : ndarray of shape (N, J)
        NaN entries (missing, masked) are left out.
    reference : ndarray of shape (N,)
        Per-frame reference length in the errors' unit (the person's image height).
    fraction : float

    Returns
    -------
    float in [0, 1], NaN if no entry is finite.
    """
    errors = np.asarray(errors, np.float64)
    have = np.isfinite(errors)
    if not have.any():
        return float("nan")
    hit = errors <= fraction * np.asarray(reference, np.float64)[:, None]
    return float(hit[have].mean())


def reference_height(height_px: np.ndarray, joints_cam: np.ndarray, K: np.ndarray,
                     joints_cam_ref: np.ndarray, K_ref: np.ndarray) -> np.ndarray:
    """The person's image height carried from the main view into the reference view.

    The main view's height is divided by its pixels-per-metre at the pelvis
    (``f_y / z``) and multiplied by the reference camera's, so "height" means the same in
    both views whatever pose the person is in.

    Parameters
    ----------
    height_px : ndarray of shape (N,)
        Person's image height in the main view.
    joints_cam, joints_cam_ref : ndarray of shape (N, J, 3)
        Truth in the main and reference camera frames.
    K, K_ref : ndarray of shape (N, 3, 3)

    Returns
    -------
    ndarray of shape (N,) pixels
    """
    z = np.asarray(joints_cam)[:, ROOT, 2]
    z_ref = np.asarray(joints_cam_ref)[:, ROOT, 2]
    return np.asarray(height_px, np.float64) * (np.asarray(K_ref)[:, 1, 1] / z_ref) / (np.asarray(K)[:, 1, 1] / z)


def project_to_reference(pred: np.ndarray, scale: float, R: np.ndarray, R_ref: np.ndarray,
                         pelvis_ref: np.ndarray, K_ref: np.ndarray) -> np.ndarray:
    """Synthesise the reference view of a reconstruction (Loy et al.'s verification).

    Parameters
    ----------
    pred : ndarray of shape (N, J, 3)
        Reconstruction in the main camera's frame.
    scale : float
        Reconstruction unit -> metres (:func:`global_scale`).
    R, R_ref : ndarray of shape (N, 3, 3)
        World -> main camera and world -> reference camera rotations; the relative rotation
        ``R_ref R^T`` takes main-camera offsets to reference-camera offsets.
    pelvis_ref : ndarray of shape (N, 3)
        True pelvis position in the reference camera's frame (where the body is placed).
    K_ref : ndarray of shape (N, 3, 3)

    Returns
    -------
    ndarray of shape (N, J, 2)
        Pixels.  Joints that would fall behind the camera (only a wildly wrong
        reconstruction) are held at a tenth of the pelvis depth so the result stays finite
        and the error large.
    """
    rel = np.einsum("nab,ncb->nac", np.asarray(R_ref, np.float64), np.asarray(R, np.float64))
    offsets = np.einsum("nab,njb->nja", rel, scale * root_relative(pred))
    pelvis_ref = np.asarray(pelvis_ref, np.float64)
    cam = offsets + pelvis_ref[:, None]
    cam[..., 2] = np.maximum(cam[..., 2], 0.1 * pelvis_ref[:, None, 2])
    hom = np.einsum("nab,njb->nja", np.asarray(K_ref, np.float64), cam)
    return hom[..., :2] / hom[..., 2:3]


def bone_length_cv(joints: np.ndarray) -> np.ndarray:
    """Coefficient of variation over time of every link's length (rigid bones give 0).

    Parameters
    ----------
    joints : ndarray of shape (N, J, 3)

    Returns
    -------
    ndarray of shape (L,)
        ``std / mean`` of each link's length over the frames; a link of zero length
        throughout counts as 0.
    """
    lengths = np.linalg.norm(joints[:, LINKS[:, 1]] - joints[:, LINKS[:, 0]], axis=-1)   # (N, L)
    mean = lengths.mean(axis=0)
    std = lengths.std(axis=0)
    return np.divide(std, mean, out=np.zeros_like(std), where=mean > 0)


def acceleration_error(pred: np.ndarray, truth: np.ndarray, frame_mask=None) -> np.ndarray:
    """Per-joint error of the second difference (WHAM's ``compute_error_accel``).

    ``|| (p[t-1] - 2 p[t] + p[t+1]) - (x[t-1] - 2 x[t] + x[t+1]) ||`` for t = 1 .. N-2, in the
    unit of the inputs per frame squared (multiply by ``fps**2`` for per second squared).

    Parameters
    ----------
    pred, truth : ndarray of shape (N, J, 3)
        Already aligned and in the same unit.
    frame_mask : ndarray of shape (N,), bool, optional
        Frames to trust; a second difference counts only if all three of its frames do.

    Returns
    -------
    ndarray of shape (N-2, J)
        NaN where masked; empty when N < 3.
    """
    pred = np.asarray(pred, np.float64)
    truth = np.asarray(truth, np.float64)
    acc_p = pred[2:] - 2.0 * pred[1:-1] + pred[:-2]
    acc_t = truth[2:] - 2.0 * truth[1:-1] + truth[:-2]
    err = np.linalg.norm(acc_p - acc_t, axis=-1)
    if frame_mask is not None:
        m = np.asarray(frame_mask, bool)
        if m.shape != pred.shape[:1]:
            raise EngineError(f"frame_mask has shape {m.shape}, expected ({pred.shape[0]},)")
        ok = m[2:] & m[1:-1] & m[:-2]
        err[~ok] = np.nan
    return err


def depth_order_accuracy(pred: np.ndarray, truth: np.ndarray, min_angle_deg: float = 10.0) -> tuple:
    """Share of links whose depth flag (child nearer or farther than parent) is right.

    Only (frame, link) pairs where the true link leaves the image plane by more than
    ``min_angle_deg`` count: nearer the plane the flag is ambiguous even to a person and a
    wrong sign costs almost nothing.

    Parameters
    ----------
    pred, truth : ndarray of shape (N, J, 3)
        Camera frame, z away from the camera.
    min_angle_deg : float

    Returns
    -------
    accuracy : float in [0, 1] (NaN if no link qualifies)
    counted : int
        Number of (frame, link) pairs used.
    """
    d_t = truth[:, LINKS[:, 1]] - truth[:, LINKS[:, 0]]          # (N, L, 3)
    d_p = np.asarray(pred)[:, LINKS[:, 1], 2] - np.asarray(pred)[:, LINKS[:, 0], 2]
    length = np.linalg.norm(d_t, axis=-1)
    steep = np.abs(d_t[..., 2]) > np.sin(np.radians(min_angle_deg)) * length
    n = int(steep.sum())
    if n == 0:
        return float("nan"), 0
    return float((np.sign(d_p[steep]) == np.sign(d_t[..., 2][steep])).mean()), n


def off_axis_angle(joints_cam: np.ndarray) -> np.ndarray:
    """Angle between the camera's optical axis and the ray to the true pelvis, degrees.

    An orthographic reconstruction of a perspective image of a person seen at this angle
    is, to first order, turned by it about the image axes; the angle says how much of the
    camera-frame MPJPE that convention can explain.

    Parameters
    ----------
    joints_cam : ndarray of shape (N, J, 3)

    Returns
    -------
    ndarray of shape (N,)
    """
    p = np.asarray(joints_cam, np.float64)[:, ROOT]
    return np.degrees(np.arccos(np.clip(p[:, 2] / np.linalg.norm(p, axis=-1), -1.0, 1.0)))


def ray_frame_rotation(joints_cam: np.ndarray) -> np.ndarray:
    """Per-frame rotation taking the ray to the true pelvis onto the optical axis.

    An orthographic (weak-perspective) reconstruction of a perspective image lives, to first
    order, in this "ray frame" rather than in the camera frame: with the person at angle
    ``theta`` off-axis, ``u - u_pelvis`` is proportional to ``dX - theta dZ``.  Comparing in the
    ray frame separates the method's own error from that convention.

    Parameters
    ----------
    joints_cam : ndarray of shape (N, J, 3)

    Returns
    -------
    ndarray of shape (N, 3, 3)
        The smallest rotation with ``R @ ray = (0, 0, |ray|)``.
    """
    from scipy.spatial.transform import Rotation

    ray = np.asarray(joints_cam, np.float64)[:, ROOT]
    ray = ray / np.linalg.norm(ray, axis=-1, keepdims=True)
    axis = np.cross(ray, [0.0, 0.0, 1.0])
    sin = np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.arctan2(sin[:, 0], ray[:, 2])
    unit = np.divide(axis, sin, out=np.zeros_like(axis), where=sin > 0)
    return Rotation.from_rotvec(unit * angle[:, None]).as_matrix()


def summary(values: np.ndarray) -> dict:
    """Mean, median, max and count of the finite entries of an array (None if there are none)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "max": None, "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max()), "count": int(v.size)}


def nanmean(values: np.ndarray):
    """Mean of the finite entries, or None when there are none (never a silent NaN)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None
