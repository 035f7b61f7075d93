"""Extra keys that make Blender's per-channel quaternion interpolation follow slerp (no bpy).

Blender interpolates each of a quaternion's four F-curves on its own and normalises the
result: between two keys that is *nlerp*, which lags then leads the slerp the method
prescribes (about 1.5 degrees off between key poses 109 degrees apart).  Between two keys
whose quaternions are ``w`` apart nlerp errs by a fixed function of ``w`` that grows as
``w**3``, so keys placed evenly (in time and in slerp) along a segment split it into equal
parts of equal error, and the fewest that keep it within a tolerance are the smallest
number whose parts are short enough.  Keys sit on whole frames, so each segment gets one
key more at a time until every frame in it passes.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def channel_interp(times: np.ndarray, quats: np.ndarray, at: np.ndarray) -> np.ndarray:
    """What Blender evaluates from LINEAR keys on four quaternion channels: lerp, normalise.

    Parameters
    ----------
    times : ndarray of shape (K,)
    quats : ndarray of shape (K, 4)
        (w, x, y, z).
    at : ndarray of shape (M,)

    Returns
    -------
    ndarray of shape (M, 4)
    """
    return _unit(np.stack([np.interp(at, times, quats[:, i]) for i in range(4)], axis=1))


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between (w, x, y, z) quaternions a and b (..., 4), degrees."""
    dot = np.abs(np.sum(_unit(a) * _unit(b), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _segment(t0: float, t1: float, q0: np.ndarray, q1: np.ndarray, tol_deg: float):
    """Inner key times and quaternions for one segment (times, (m, 4))."""
    frames = np.arange(np.floor(t0) + 1, np.ceil(t1))
    frames = frames[(frames > t0) & (frames < t1)]
    if frames.size == 0:
        return np.empty(0), np.empty((0, 4))
    slerp = Slerp([t0, t1], Rotation.from_quat(np.stack([q0, q1]), scalar_first=True))
    want = slerp(frames).as_quat(scalar_first=True)
    m = 0
    while True:
        inner = np.unique(np.round(np.linspace(t0, t1, m + 2)[1:-1]))
        inner = inner[(inner > t0) & (inner < t1)]
        times = np.concatenate([[t0], inner, [t1]])
        keys = slerp(times).as_quat(scalar_first=True)
        keys[0], keys[-1] = q0, q1
        keys = _continuous(keys)
        if angle_deg(channel_interp(times, keys, frames), want).max() <= tol_deg or inner.size == frames.size:
            return inner, keys[1:-1]
        m += 1


def _close_enough(times: np.ndarray, quats: np.ndarray, tol_deg: float) -> np.ndarray:
    """(K - 1,) True where a segment's nlerp is within ``tol_deg`` of slerp on each of its
    inner whole frames, in closed form for every segment at once.

    Between unit quaternions ``phi`` apart, at the fraction ``u`` of a segment, slerp is
    ``u phi`` from the first key and nlerp ``atan2(u sin phi, 1 - u + u cos phi)``; the
    rotations differ by twice the gap.
    """
    q = _unit(quats)
    phi = np.arccos(np.clip(np.abs(np.sum(q[:-1] * q[1:], axis=1)), 0.0, 1.0))
    frames = np.arange(np.floor(times[0]) + 1, np.ceil(times[-1]))
    seg = np.searchsorted(times, frames, side="right") - 1
    inner = (seg >= 0) & (seg < len(phi)) & (frames > times[np.clip(seg, 0, len(times) - 1)])
    frames, seg = frames[inner], seg[inner]
    u = (frames - times[seg]) / (times[seg + 1] - times[seg])
    p = phi[seg]
    gap = np.abs(np.arctan2(u * np.sin(p), 1.0 - u + u * np.cos(p)) - u * p)
    worst = np.zeros(len(phi))
    np.maximum.at(worst, seg, np.degrees(2.0 * gap))
    return worst <= tol_deg


def _continuous(q):
    q = q.copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def slerp_keys(times: np.ndarray, quats: np.ndarray, tol_deg: float = 0.1) -> tuple:
    """Key times and values whose per-channel interpolation is slerp within ``tol_deg``.

    Parameters
    ----------
    times : ndarray of shape (K,)
        Increasing key times (whole frames where the result is sampled).
    quats : ndarray of shape (K, 4)
        (w, x, y, z) key poses, neighbours in one hemisphere.
    tol_deg : float
        Largest angle allowed, on every whole frame, between Blender's evaluation and
        scipy's ``Slerp`` between consecutive key poses.

    Returns
    -------
    times : ndarray of shape (M,)
        The key times with the extra ones, increasing; the originals kept.
    quats : ndarray of shape (M, 4)
        The key poses, and slerp between them at the extra times (one hemisphere).

    Examples
    --------
    >>> q = np.array([[1.0, 0, 0, 0], [np.cos(0.95), np.sin(0.95), 0, 0]])   # 109 degrees
    >>> t, k = slerp_keys(np.array([0.0, 40.0]), q)
    >>> len(t) > 2
    True
    """
    times = np.asarray(times, float)
    quats = np.asarray(quats, float)
    # Segments whose nlerp is well within the tolerance need no key (most, between close key
    # poses): the search below would end at once for them; the margin covers rounding.
    easy = _close_enough(times, quats, 0.5 * tol_deg) if len(times) > 1 else np.zeros(0, bool)
    out_t, out_q = [times[:1]], [quats[:1]]
    for i in range(len(times) - 1):
        q1 = quats[i + 1] if np.dot(quats[i], quats[i + 1]) >= 0 else -quats[i + 1]
        if easy[i]:
            out_t.append(times[i + 1:i + 2])
            out_q.append(q1[None])
            continue
        t, q = _segment(times[i], times[i + 1], quats[i], q1, tol_deg)
        out_t += [t, times[i + 1:i + 2]]
        out_q += [q.reshape(-1, 4), q1[None]]
    return np.concatenate(out_t), _continuous(np.concatenate(out_q))
