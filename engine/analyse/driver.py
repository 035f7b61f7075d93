"""The analysis driver: localise, regions, edge elements, matrices, keyframes, pictures, cached."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import EngineError
from ..distance import PARTS, combine, directed_sums, smooth
from ..cachekey import content_key
from ..edgels import EdgelSet, extract_edgels
from ..fileio import remove_stale_temps
from ..keyframes import choose_beta, scaled_T
from ..progress import report, scaled
from ..regions import learn_regions
from .cache import (
    _code_version, _features_paths, _hash, _load_features, _remove, _save_features, _setup_json, _touch,
    _video_name, default_cache_dir, load_analysis, prune_cache, save_analysis)
from .result import Analysis, FLAG_NAMES, _localisation_arrays


# ---------------------------------------------------------------------------------------
# the stage

def analyse(video, setup: dict, cache_dir=None, alpha: float = 0.95, T=None, beta=None, progress=None,
            localisation=None, pictures: bool = True, fps=None, shared: bool = False, annotated=None,
            keyframes: str = "select") -> Analysis:
    """Localise, extract features, compute the distance matrices and select keyframes.

    Parameters
    ----------
    video : str, Path or FrameSource
        Video file or folder of numbered images (:func:`engine.frames.open_frames`).
    setup : dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}`` pixels.
    cache_dir : str or Path, optional
        Default :func:`default_cache_dir` of the video.
    alpha : float
        Share of frames to represent or interpolate (equation (1)).
    T : int, optional
        Interpolation span in frames; default 10 at 25 fps scaled to the video's fps.
    beta : float or dict, optional
        Well-represented threshold, one value or per part; default
        :func:`engine.keyframes.choose_beta`.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    localisation : Localisation, optional
        Head/feet tracks to use instead of running :func:`engine.localise.localise`.
    pictures : bool
        Draw the PNGs (matrix, occurrence graph, contact sheet per part).
    fps : float, optional
        Frame rate when ``video`` is a path, overriding its metadata (a folder of images has
        none: :func:`engine.frames.open_frames`); it sets the default T.
    shared : bool
        False (default): each part selects its own keyframes, as the paper, and every part then
        draws on all of them (:func:`engine.keyframes.pool_keyframes`).  True: one selection
        for both parts together (:func:`engine.keyframes.select_shared_keyframes`): fewer
        frames to annotate, fewer key poses (BENCHMARKS.md, "Every keyframe for both body parts").
    annotated : array_like of int, optional
        Frames the person already annotated: always keyframes (:mod:`engine.keyframe_choice`).
    keyframes : {"select", "annotated"}
        ``"select"``: the annotated frames plus what the selection still needs;
        ``"annotated"``: exactly the annotated frames.

    Returns
    -------
    Analysis

    Raises
    ------
    EngineError
        No set-up, set-up frame undecodable or outside the video, no frame measurable.
    """
    from ..frames import FrameSource, open_frames

    source = video if isinstance(video, FrameSource) or hasattr(video, "read") else open_frames(video, fps=fps)
    N = len(source)
    if N == 0:
        raise EngineError(f"{getattr(source, 'path', video)}: the video has no frames")
    if setup is None:
        raise EngineError(f"{getattr(source, 'path', video)}: no set-up marks (head, l_foot, r_foot) given")
    fps = float(source.fps)
    T = scaled_T(fps, T)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(getattr(source, "path", video))
    remove_stale_temps(cache)  # what killed runs left
    given = None if localisation is None else {k: np.asarray(v) for k, v in _localisation_arrays(localisation).items()}
    fkey = _hash("features", _code_version(), content_key(source), _setup_json(setup),
                 *(given[k] for k in sorted(given)) if given else ["localise"])
    akey = _hash("selection", fkey, float(alpha), T, beta if not isinstance(beta, dict) else sorted(beta.items()),
                 bool(pictures), bool(shared),
                 *([sorted(int(f) for f in annotated), keyframes] if annotated is not None or keyframes != "select" else []))

    vkey = _hash("video", _video_name(source))
    hit = load_analysis(cache, akey)
    if hit is not None:
        _touch(cache / f"analysis-{akey}.json")  # recently used: kept by the pruning
        report(progress, 1, 1, "analysis (cached)")
        return hit

    warnings = []
    feats = _load_features(cache, fkey)
    if feats is None:
        feats = _compute_features(source, setup, cache, fkey, localisation, progress, warnings, vkey)
    loc, regions, es, flags, warnings_f, mats = feats
    warnings = list(warnings_f)
    if N < T:
        warnings.append(f"the video has {N} frames, fewer than T = {T}: nothing can be interpolated, "
                        "every pose needs its own keyframe")

    prog = scaled(progress, 0.9, 1.0)
    keysets, matrices, betas = _select(mats, flags, N, fps, alpha, T, beta, shared, annotated, keyframes, warnings,
                                       prog)
    report(prog, 2, 3, "keyframes")
    result = Analysis(n_frames=N, fps=fps, size=tuple(source.size), localisation=loc, upper=keysets["upper"],
                      lower=keysets["lower"], matrices=matrices, beta=betas, flags=flags, warnings=warnings,
                      regions=regions, edgels=es, cache_dir=cache, key=akey, features_key=fkey)
    if pictures:
        result.pictures = draw_pictures(result, source, cache / f"pictures-{akey}")
    report(prog, 3, 3, "pictures")
    save_analysis(result, cache, video=vkey)
    prune_cache(cache, vkey, fkey, akey)
    return result


def _select(mats, flags, N, fps, alpha, T, beta, shared, annotated, use, warnings, prog):
    """beta, D and the keyframes of both parts (annotated frames kept); warnings appended."""
    from ..keyframe_choice import choose_keyframes
    from ..selection_checks import collapse_warnings
    valid = flags == 0
    matrices, betas = {}, {}
    for part in PARTS:
        C = np.asarray(mats[part]["C"])
        b = beta.get(part) if isinstance(beta, dict) else beta
        betas[part] = choose_beta(C, fps=fps, valid=valid) if b is None else float(b)
        matrices[part] = dict(mats[part], D=smooth(C, betas[part]))
    report(prog, 1, 3, "keyframes")
    D = {part: matrices[part]["D"] for part in PARTS}
    C = {part: mats[part]["C"] for part in PARTS}
    keysets, kept_warnings = choose_keyframes(D, C, alpha, T, betas, valid, shared=shared, annotated=annotated,
                                              use=use)
    warnings += kept_warnings
    for part in PARTS:
        covered = int(keysets[part].covered.sum())
        if covered < np.ceil(alpha * N - 1e-9) and use == "select":
            warnings.append(f"{part} body: only {covered} of {N} frames can be represented or interpolated "
                            f"({covered / N:.1%} < alpha = {alpha:.0%}) because of flagged frames")
    warnings += collapse_warnings(keysets, C, valid, fps, beta_given=beta is not None)
    return keysets, matrices, betas


def _compute_features(source, setup, cache: Path, fkey: str, localisation, progress, warnings, vkey: str = ""):
    N = len(source)
    frame = int(setup.get("frame", -1))
    if not 0 <= frame < N:
        raise EngineError(f"{getattr(source, 'path', 'video')}: set-up frame {frame} is outside 0..{N - 1}")
    setup_image = source.read(frame)
    if setup_image is None:
        raise EngineError(f"{getattr(source, 'path', 'video')}: set-up frame {frame} cannot be decoded")
    # The matrices are rewritten in place: drop the index first, so a half-written set is
    # never loaded (an interrupted run recomputes it).
    _remove(_features_paths(cache, fkey)[1])
    if localisation is None:
        from ..localise import localise
        from ..setup_check import check_setup
        warnings.extend(check_setup(source, setup, progress=scaled(progress, 0.0, 0.02)))
        cache.mkdir(parents=True, exist_ok=True)
        localisation = localise(source, setup, progress=scaled(progress, 0.0, 0.45), cache=cache / "localisation.npz")
    loc = localisation
    if len(loc.head) != N:
        raise EngineError(f"localisation has {len(loc.head)} frames, the video {N}")
    regions = learn_regions(setup_image, setup)
    warnings.extend(regions.warnings)

    prog = scaled(progress, 0.45, 0.75)
    flags = np.zeros(N, np.uint8)
    frames = []
    lost = np.asarray(loc.lost, bool)
    for i, image in source:
        e = None
        if image is None:
            flags[i] |= 1 << FLAG_NAMES.index("decode_failure")
        elif lost[i]:
            flags[i] |= 1 << FLAG_NAMES.index("subject_lost")
        else:
            try:
                e = extract_edgels(image, regions, loc.head[i], loc.feet[i])
            except EngineError:  # head and feet coincide: no alignment possible
                flags[i] |= 1 << FLAG_NAMES.index("subject_lost")
            else:
                if len(e) == 0:
                    flags[i] |= 1 << FLAG_NAMES.index("no_regions")
                    e = None
        frames.append(e)
        if (i + 1) % 10 == 0 or i + 1 == N:
            report(prog, i + 1, N, "edge elements")
    es = EdgelSet.pack(frames)
    for b, name in enumerate(FLAG_NAMES):
        hit = np.flatnonzero(flags >> b & 1)
        if hit.size:
            shown = ", ".join(str(f) for f in hit[:10]) + (" ..." if hit.size > 10 else "")
            warnings.append(f"{hit.size} frame(s) flagged {name.replace('_', ' ')}: {shown}")
    if not (flags == 0).any():
        raise EngineError(f"{getattr(source, 'path', 'video')}: no frame could be measured "
                          "(all failed to decode, lost the subject or showed none of its colours)")

    # + 1: the intensity edges' label (engine.edgels.INTENSITY_EDGES)
    _write_matrices(cache, fkey, es, regions.n_regions + 1, scaled(progress, 0.75, 0.9))
    _save_features(cache, fkey, loc, regions, es, flags, warnings, vkey)
    return _load_features(cache, fkey)


def _write_matrices(cache: Path, fkey: str, es: EdgelSet, n_labels: int, progress) -> None:
    """A, B, C of both parts straight into their cache files, through memory maps.

    The directed sums (2 x 2 x N^2 float32) go to scratch files beside them and are deleted
    after: nothing N x N is held in memory (at N = 18000 the sums are 5.2 GB, A, B, C 7.8 GB).
    """
    from ..fileio import open_memmap_allocated as open_memmap, ensure_free, MATRIX_BYTES_PER_N2
    N = len(es)
    cache.mkdir(parents=True, exist_ok=True)
    ensure_free(cache, MATRIX_BYTES_PER_N2 * N * N, f"the distance matrices of {N} frames")
    scratch = [cache / f"scratch-{fkey}-{name}.npy" for name in ("count", "total")]
    done = False
    try:
        count, total = (open_memmap(p, dtype=np.float32, shape=(2, N, N)) for p in scratch)
        count, total, n = directed_sums(es, n_labels, progress, out=(count, total))
        for p, part in enumerate(PARTS):
            outs = [open_memmap(cache / f"matrix-{fkey}-{part}-{m}.npy", dtype=np.float32, shape=(N, N))
                    for m in "ABC"]
            combine(count[p], total[p], n[p], out=outs)
            for o in outs:
                o.flush()
            del outs
        del count, total
        done = True
    finally:
        for p in scratch + ([] if done else list(cache.glob(f"matrix-{fkey}-*.npy"))):
            _remove(p)  # a failed write leaves no partial matrices behind


# ---------------------------------------------------------------------------------------
# pictures

def draw_pictures(result: Analysis, source, folder: Path) -> dict:
    """Matrix image and occurrence graph per part, contact sheet(s) of the keyframes; name -> path."""
    from .. import pictures as pics

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    loc = result.localisation
    for part in PARTS:
        ks = result.keyframes(part)
        D = np.asarray(result.matrices[part]["D"])
        out[f"matrix_{part}"] = folder / f"matrix_{part}.png"
        pics.matrix_image(D, ks.frames, out[f"matrix_{part}"])
        out[f"occurrence_{part}"] = folder / f"occurrence_{part}.png"
        pics.occurrence_graph(ks, D, out[f"occurrence_{part}"])
    # One contact sheet when the parts share their keyframes, else one per part.
    same = np.array_equal(result.upper.frames, result.lower.frames)
    for part in ("both",) if same else PARTS:
        frames = result.upper.frames if same else result.keyframes(part).frames
        out[f"keyframes_{part}"] = folder / f"keyframes_{part}.png"
        pics.contact_sheet(source, frames, np.asarray(loc.head), np.asarray(loc.feet), out[f"keyframes_{part}"])
    return {k: str(v) for k, v in out.items()}
