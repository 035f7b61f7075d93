"""The whole video: keyframe models built once, candidate keyframes per frame, the stage entries."""
from __future__ import annotations

import numpy as np

from .. import EngineError
from ..progress import report
from ..skeleton import J
from .frame import transfer_frame
from .model import body_height, keyframe_model
from .params import KEYFRAMES_PER_FRAME, MIN_HEIGHT_PX, PRIOR_MIN


def _check_keyframes(kset, name: str, n: int):
    if kset is None:
        return None
    assign = np.asarray(kset.assign)
    frames = np.asarray(kset.frames)
    if assign.shape != (n,):
        raise EngineError(f"{name} keyframes assign {assign.shape[0]} frames, the video has {n}")
    if frames.size == 0:
        raise EngineError(f"{name} keyframe set is empty")
    if (assign < 0).any() or (assign >= frames.size).any():
        i = int(np.flatnonzero((assign < 0) | (assign >= frames.size))[0])
        raise EngineError(f"{name} keyframes: frame {i} is assigned to keyframe index {int(assign[i])}, "
                          f"outside 0..{frames.size - 1}")
    return kset


def build_models(source, frames, annotations, head, feet, lost, edgels_of) -> dict:
    """:class:`KeyframeModel` of every annotated keyframe among ``frames``.

    Parameters
    ----------
    source : FrameSource
    frames : iterable of int
        Keyframes wanted.
    annotations : engine.annotations.Annotations
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    lost : ndarray of shape (N,), bool
    edgels_of : callable ``(i, image) -> Edgels``

    Returns
    -------
    dict int -> KeyframeModel
        Keyframes without annotation, with no joint marked, lost by the localisation or
        that fail to decode are left out (their frames' joints come back missing).
    """
    models = {}
    annotated = set(int(f) for f in annotations.frames)
    for k in sorted(set(int(f) for f in frames)):
        if k not in annotated or bool(lost[k]):
            continue
        joints = annotations.joints[annotations.index_of(k)]
        if not np.isfinite(joints).all(axis=1).any():
            continue
        image = source.read(k)
        if image is None:
            continue
        if body_height(head[k], feet[k]) < MIN_HEIGHT_PX or not np.isfinite(body_height(head[k], feet[k])):
            continue
        models[k] = keyframe_model(k, image, edgels_of(k, image), joints, head[k], feet[k])
    return models


def candidate_keyframes(kset, D, n_keyframes: int):
    """The keyframes each frame draws on, with their prior weights.

    Parameters
    ----------
    kset : KeyframeSet
        ``frames (K,)``, ``assign (N,)``, ``beta``.
    D : ndarray of shape (N, N) or None
        The part's distance matrix; None (or ``n_keyframes == 1``) gives the assigned keyframe only.
    n_keyframes : int

    Returns
    -------
    frames : ndarray of shape (N, R), int
        Keyframe frame numbers, the assigned one first, then by increasing ``D(k, i)``.
    prior : ndarray of shape (N, R)
        ``exp(-(D(k, i) - D(assigned, i)) / beta)`` clipped to [0, 1]; 1 for the assigned one,
        0 where a frame has fewer candidates.
    """
    frames = np.asarray(kset.frames, np.int64)
    assign = np.asarray(kset.assign, np.int64)
    n = assign.size
    R = int(max(1, min(n_keyframes, frames.size)))
    if D is None or R == 1:
        return frames[assign][:, None], np.ones((n, 1))
    Dk = np.asarray(D[frames], np.float64)                       # (K, N): only keyframe rows
    # Rank the non-assigned keyframes by distance per frame (vectorised): push the assigned
    # keyframe to the end by giving it +inf distance.
    cols = np.arange(n)
    Dm = Dk.copy()
    Dm[assign, cols] = np.inf
    rest = np.argsort(Dm, axis=0, kind="stable")[:R - 1]         # (R-1, N)
    idx = np.vstack([assign[None], rest]).T                       # (N, R)
    d = Dk[idx, cols[:, None]]
    beta = float(kset.beta) if np.isfinite(kset.beta) and kset.beta > 0 else 1.0
    prior = np.clip(np.exp(-(d - d[:, :1]) / beta), 0.0, 1.0)
    prior[~np.isfinite(prior)] = 0.0
    prior[:, 0] = 1.0
    return frames[idx], prior


def transfer_arrays(source, head, feet, lost, upper, lower, annotations, edgels_of,
                    method: str = "full", enforce: bool = True, progress=None,
                    distances=None, keyframes_per_frame: int = KEYFRAMES_PER_FRAME):
    """:func:`transfer` on explicit arrays (what :func:`transfer` reads from an Analysis).

    Parameters
    ----------
    source : FrameSource
        Read once in order, plus the keyframes once each beforehand.
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    lost : ndarray of shape (N,), bool
        Localisation per frame; lost frames come back missing.
    upper, lower : engine.keyframes.KeyframeSet
        ``frames (K,)`` and ``assign (N,)`` for each body part.
    annotations : engine.annotations.Annotations
    edgels_of : callable ``(i, image) -> Edgels``
        Edge elements of frame ``i`` (its pixels are given; a cache may ignore them).
    method : {"copy", "transfer", "full"}
        How far to go (for measuring what each step adds); ``"full"`` is the method.
    enforce : bool
        Enforce the limb ratios in ``"full"``.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    distances : dict, optional
        ``{"upper": D, "lower": D}``, (N, N) distance matrices, for ``keyframes_per_frame > 1``.
    keyframes_per_frame : int
        See :data:`KEYFRAMES_PER_FRAME` and :func:`candidate_keyframes`.

    Returns
    -------
    joints_2d : ndarray of shape (N, J, 2)
    confidence : ndarray of shape (N, J)
        0 exactly where ``joints_2d`` is NaN.

    Raises
    ------
    EngineError
        Shapes that disagree with the video, or no keyframe of either set annotated (naming
        the keyframes that need annotations).
    """
    n = len(source)
    head = np.asarray(head, float)
    feet = np.asarray(feet, float)
    lost = np.asarray(lost, bool)
    if head.shape != (n, 2) or feet.shape != (n, 2, 2) or lost.shape != (n,):
        raise EngineError(f"localisation covers {head.shape[0]} frames with shapes {head.shape}, "
                          f"{feet.shape}, {lost.shape}; the video has {n} frames")
    sets = {"upper": _check_keyframes(upper, "upper", n), "lower": _check_keyframes(lower, "lower", n)}
    if annotations.image_size is not None and tuple(annotations.image_size) != tuple(source.size):
        raise EngineError(f"annotations are for {annotations.image_size[0]}x{annotations.image_size[1]} images, "
                          f"the video is {source.size[0]}x{source.size[1]}")
    wanted = np.unique(np.concatenate([np.asarray(s.frames) for s in sets.values() if s is not None]
                                      or [np.zeros(0, np.int64)]))
    report(progress, 0, n, "transfer: keyframes")
    models = build_models(source, wanted, annotations, head, feet, lost, edgels_of)
    if not models:
        raise EngineError("no keyframe can be transferred: annotate keyframes "
                          f"{', '.join(str(int(f)) for f in wanted)} (none is annotated, or all are lost)")
    per_frame = {}
    for name, kset in sets.items():
        if kset is None:
            per_frame[name] = (np.full((n, 1), -1, np.int64), np.zeros((n, 1)))
        else:
            D = None if distances is None else distances.get(name)
            if D is not None and np.shape(D) != (n, n):
                raise EngineError(f"{name} distance matrix has shape {np.shape(D)}, the video has {n} frames")
            per_frame[name] = candidate_keyframes(kset, D, keyframes_per_frame)

    joints_2d = np.full((n, J, 2), np.nan)
    confidence = np.zeros((n, J))
    need_edgels = method != "copy"
    for i, image in source:
        if image is not None and not lost[i]:
            mu, ml = ([(models.get(int(k)), w) for k, w in zip(per_frame[p][0][i], per_frame[p][1][i])
                       if w >= PRIOR_MIN] for p in ("upper", "lower"))
            # The assigned keyframe must be usable; the others only add to it.
            mu = [c for c in mu if c[0] is not None] if mu and mu[0][0] is not None else []
            ml = [c for c in ml if c[0] is not None] if ml and ml[0][0] is not None else []
            if mu or ml:
                edg = edgels_of(i, image) if need_edgels else None
                joints_2d[i], confidence[i] = transfer_frame(mu, ml, image, edg, head[i], feet[i],
                                                             method=method, enforce=enforce)
        if (i + 1) % 10 == 0 or i + 1 == n:
            report(progress, i + 1, n, "transfer")
    return joints_2d, confidence


def propose_arrays(frame: int, source, head, feet, D_upper, D_lower, annotations, edgels_of,
                   method: str = "full"):
    """:func:`propose` on explicit arrays.

    Parameters
    ----------
    frame : int
        The new keyframe to propose joints for.
    source : FrameSource
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    D_upper, D_lower : ndarray of shape (N, N)
        Pose distance matrices of the two body parts; the upper (lower) joints come from the
        annotated keyframe nearest to ``frame`` in ``D_upper`` (``D_lower``).
    annotations : engine.annotations.Annotations
    edgels_of : callable ``(i, image) -> Edgels``
    method : {"copy", "transfer", "full"}

    Returns
    -------
    joints : ndarray of shape (J, 2)
        NaN where nothing could be proposed.
    confidence : ndarray of shape (J,)
        0 exactly where ``joints`` is NaN.

    Raises
    ------
    EngineError
        When ``frame`` is outside the video or cannot be decoded, or no other keyframe is
        annotated (naming the frame).
    """
    n = len(source)
    frame = int(frame)
    if not 0 <= frame < n:
        raise EngineError(f"frame {frame}: outside the video's frames 0..{n - 1}")
    head = np.asarray(head, float)
    feet = np.asarray(feet, float)
    if not (np.isfinite(head[frame]).all() and np.isfinite(feet[frame]).all()):
        raise EngineError(f"frame {frame}: the subject's head and feet are not localised; "
                          "mark the joints by hand")
    have = [int(f) for k, f in enumerate(annotations.frames)
            if int(f) != frame and 0 <= int(f) < n and np.isfinite(annotations.joints[k]).all(axis=1).any()]
    if not have:
        raise EngineError(f"frame {frame}: no other keyframe is annotated to propose joints from")
    image = source.read(frame)
    if image is None:
        raise EngineError(f"frame {frame}: cannot be decoded")
    no_loss = np.zeros(n, bool)
    chosen = []
    for D in (D_upper, D_lower):
        D = np.asarray(D)
        if D.shape != (n, n):
            raise EngineError(f"distance matrix has shape {D.shape}, the video has {n} frames")
        order = np.array(have)[np.argsort(np.asarray(D[frame, have], float), kind="stable")]
        model = None
        for k in order:  # the nearest annotated keyframe that can be used
            model = build_models(source, [k], annotations, head, feet, no_loss, edgels_of).get(int(k))
            if model is not None:
                break
        chosen.append(model)
    joints, conf = transfer_frame(chosen[0], chosen[1], image, edgels_of(frame, image),
                                  head[frame], feet[frame], method=method)
    return joints, conf


# ----------------------------------------------------------------------------- stage entries
def _from_analysis(analysis, source):
    """Localisation, 'missing' frames and an edge-element getter from an :class:`engine.analyse.Analysis`."""
    n = len(source)
    if int(analysis.n_frames) != n:
        raise EngineError(f"the analysis covers {analysis.n_frames} frames, the video has {n}")
    loc = analysis.localisation
    # Flagged frames (decode failure, subject lost, no subject colour) have no edge elements
    # and an unreliable head/feet: their joints are missing.
    missing = np.asarray(analysis.flags) != 0
    return np.asarray(loc.head, float), np.asarray(loc.feet, float), missing, \
        (lambda i, image: analysis.frame_edgels(i))


def transfer(source, analysis, annotations, progress=None, method: str = "full",
             keyframes_per_frame: int = KEYFRAMES_PER_FRAME):
    """2D joints on every frame from the annotated keyframes (paper section 5).

    Parameters
    ----------
    source : FrameSource
        The analysed video; read once in order (and each annotated keyframe once before).
    analysis : engine.analyse.Analysis
        Localisation, ``upper``/``lower`` keyframe sets, per-frame edge elements, flags.
    annotations : engine.annotations.Annotations
        Joints of the keyframes (all 15 joints per keyframe; unmarked joints are NaN).
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    method : {"copy", "transfer", "full"}
        ``"full"`` is the method; the others stop early (to measure what each step adds).
    keyframes_per_frame : int
        Each body part is transferred from the keyframe assigned to the frame and, beyond the
        paper, from up to ``keyframes_per_frame - 1`` further keyframes nearest in the part's
        C, combined with weights ``exp(-(d - d_assigned) / beta)``
        (:func:`candidate_keyframes`, :func:`transfer_frame`); 1 = the paper exactly.

    Returns
    -------
    joints_2d : ndarray of shape (N, J, 2)
        Pixels (x, y).  NaN exactly where ``confidence`` is 0: the joint is missing because
        its keyframe lacks an annotation of it (or it was marked outside the image), the
        keyframe is not annotated at all, the joint lands outside the frame, or the frame is
        flagged by the analysis (undecodable, subject lost, no subject colour).
    confidence : ndarray of shape (N, J)
        In [0, 1]; see :func:`joint_confidence`.

    Raises
    ------
    EngineError
        The analysis is of another video, annotations are for another image size, or none of
        the keyframes is annotated (the message lists them).
    """
    head, feet, missing, edgels_of = _from_analysis(analysis, source)
    # C, not D: frames are assigned their keyframes by C (engine.keyframes), the direct
    # edge-element distance that the transfer itself relies on.
    distances = {p: analysis.matrices[p]["C"] for p in ("upper", "lower")}
    return transfer_arrays(source, head, feet, missing, analysis.upper, analysis.lower, annotations,
                           edgels_of, method=method, progress=progress, distances=distances,
                           keyframes_per_frame=keyframes_per_frame)


def propose(frame: int, source, analysis, annotations):
    """Joints for a new keyframe, transferred from the most similar annotated keyframe.

    The upper-body joints come from the annotated keyframe nearest to ``frame`` in the
    upper-body distance matrix C, the lower-body joints from the nearest in the lower-body C;
    the transfer is the one of :func:`transfer`.

    Parameters
    ----------
    frame : int
    source : FrameSource
    analysis : engine.analyse.Analysis
    annotations : engine.annotations.Annotations
        The keyframes annotated so far (``frame`` itself is ignored if present).

    Returns
    -------
    joints : ndarray of shape (J, 2)
        NaN where nothing could be proposed (confidence 0).
    confidence : ndarray of shape (J,)

    Raises
    ------
    EngineError
        Frame outside the video, undecodable, not localised or flagged, or nothing annotated yet.
    """
    head, feet, missing, edgels_of = _from_analysis(analysis, source)
    frame = int(frame)
    if 0 <= frame < len(source) and missing[frame]:
        reasons = ", ".join(analysis.flagged().get(frame, ["flagged"]))
        raise EngineError(f"frame {frame}: cannot propose joints ({reasons.replace('_', ' ')}); mark them by hand")
    return propose_arrays(frame, source, head, feet, analysis.matrices["upper"]["C"],
                          analysis.matrices["lower"]["C"], annotations, edgels_of)
