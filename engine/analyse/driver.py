"""The analysis driver: localise, regions, edge elements, matrices, keyframes, pictures, cached."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import EngineError
from ..distance import PARTS, combine_c, directed_sums, smooth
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
from ..matrix_store import Matrices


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
    # From here on as a reload holds them: C from the cache, D again only if asked (its N^2
    # float32 of both parts freed for the stages after).
    result.matrices = {part: Matrices(C=mats[part]["C"], beta=betas[part]) for part in PARTS}
    prune_cache(cache, vkey, fkey, akey)
    return result


def _select(mats, flags, N, fps, alpha, T, beta, shared, annotated, use, warnings, prog):
    """beta, D and the keyframes of both parts (annotated frames kept); warnings appended."""
    from ..keyframe_choice import choose_keyframes
    from ..selection_checks import collapse_warnings
    valid = flags == 0
    matrices, betas = {}, {}
    for i, part in enumerate(PARTS):
        report(prog, i, 3 * len(PARTS), "D (smoothing C)")
        C = np.asarray(mats[part]["C"], np.float32)
        b = beta.get(part) if isinstance(beta, dict) else beta
        betas[part] = choose_beta(C, fps=fps, valid=valid) if b is None else float(b)
        matrices[part] = dict(mats[part], D=smooth(C, betas[part]))
        del C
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
    try:
        _save_features(cache, fkey, loc, regions, es, flags, warnings, vkey)
    except BaseException:
        for p in cache.glob(f"matrix-{fkey}-*.npy"):
            _remove(p)  # matrices without their index are litter (a full disk, a kill)
        raise
    return _load_features(cache, fkey)


def _write_matrices(cache: Path, fkey: str, es: EdgelSet, n_labels: int, progress) -> None:
    """C of both parts straight into its cache files (float32, :mod:`engine.matrix_store`).

    The directed sums (count exact in uint16, distance sums float32: 12 bytes per pair for both
    parts) are held in memory when they fit (:func:`engine.matrix_store.scratch_in_memory`), else
    in scratch files beside the cache, deleted after.  A and B are never stored: nothing after
    C reads them (at N = 18000 that saves 5.2 GB of disk).
    """
    from ..fileio import open_memmap_allocated as open_memmap
    from ..matrix_store import C_DTYPE, scratch_arrays
    N = len(es)
    cache.mkdir(parents=True, exist_ok=True)
    on_disk = ensure_free_for_features(cache, N, es)
    scratch = [cache / f"scratch-{fkey}-{name}.npy" for name in ("count", "total")]
    done = False
    try:
        count, total = scratch_arrays(N, es, scratch if on_disk else None)
        count, total, n = directed_sums(es, n_labels, progress, out=(count, total))
        for p, part in enumerate(PARTS):
            report(progress, p, len(PARTS), "C from the sums")
            C = open_memmap(cache / f"matrix-{fkey}-{part}-C.npy", dtype=C_DTYPE, shape=(N, N))
            combine_c(count[p], total[p], n[p], out=C)
            C.flush()
            del C
        del count, total
        done = True
    finally:
        for p in scratch + ([] if done else list(cache.glob(f"matrix-{fkey}-*.npy"))):
            _remove(p)  # a failed write leaves no partial matrices behind


def ensure_free_for_features(cache: Path, N: int, es: EdgelSet) -> bool:
    """Refuse (DiskError) when the cache's disk cannot take the matrices; True if the sums go to disk too."""
    from ..fileio import ensure_free
    from ..matrix_store import features_bytes, scratch_in_memory
    on_disk = not scratch_in_memory(N)
    ensure_free(cache, features_bytes(N, scratch_on_disk=on_disk), f"the distance matrices of {N} frames")
    return on_disk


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
