"""The analysis stage: from a video and its set-up marks to keyframes (paper section 4).

:func:`analyse` runs localisation (:func:`engine.localise.localise`), learns the colour regions
(:func:`engine.regions.learn_regions`), extracts every frame's directed edge elements
(:func:`engine.edgels.extract_edgels`), computes the distance matrices
(:func:`engine.distance.distance_matrices`), selects the upper- and lower-body keyframes
(:func:`engine.keyframes.select_keyframes`), lets each part draw on both parts' keyframes
(:func:`engine.keyframes.pool_keyframes`; or, with ``shared=True``, selects one set for both
parts together) and draws the pictures (:mod:`engine.pictures`).

Everything is cached in ``cache_dir`` (default ``<video>.keypose-cache/`` beside the video),
keyed by a hash of the inputs (the video files' names, sizes and times, the set-up, a given
localisation), the parameters and the stage's source code, at two levels: *features* (localisation, regions, edge elements,
matrices A, B, C) and *selection* (D, keyframes, pictures; depends on alpha, T, beta too).  An
unchanged second run loads everything; a new alpha reuses the features; :func:`prune_cache`
keeps the folder bounded (one features set per video, its few most recent selections).  Pixels
are never cached, only features.  Matrices are ``.npy`` files opened memory-mapped, so a long video does
not need all eight N x N matrices in memory at once.

Frames that fail to decode, where the subject is lost, or where no subject region is found are
*flagged* (:data:`FLAG_NAMES`); they have no edge elements, never become keyframes and take the
keyframe of the nearest measured frame.  The stage goes on and says so in ``warnings``.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from . import EngineError
from .distance import PARTS, combine, directed_sums, smooth
from .edgels import EdgelSet, Edgels, extract_edgels
from .fileio import atomic_write_json
from .keyframes import (KeyframeSet, choose_beta, from_arrays as keyset_from_arrays, pool_keyframes, scaled_T,
                        select_keyframes, select_shared_keyframes)
from .progress import report, scaled
from .regions import RegionModel, from_arrays as regions_from_arrays, learn_regions, subject_box

VERSION = 1
"""Cache format version; the cache key also hashes the stage's source files (:func:`_code_version`)."""
FLAG_NAMES = ("decode_failure", "subject_lost", "no_regions")
"""Bit ``b`` of ``Analysis.flags`` set means reason ``FLAG_NAMES[b]``."""
_MATRICES = "ABCD"


@dataclass
class Analysis:
    """What :func:`analyse` found.

    Attributes
    ----------
    n_frames : int
    fps : float
    size : tuple (w, h)
    localisation : Localisation
        ``head (N, 2)``, ``feet (N, 2, 2)``, ``bbox (N, 4)``, ``confidence (N,)``, ``lost (N,)``.
    upper, lower : KeyframeSet
    matrices : dict
        ``{"upper": {"A", "B", "C", "D"}, "lower": {...}}``, each (N, N) float32 (memory-mapped
        when loaded from the cache).
    beta : dict
        ``{"upper": float, "lower": float}``.
    flags : ndarray of shape (N,), uint8
        Bit mask over :data:`FLAG_NAMES`; 0 = measured.
    pictures : dict
        Name -> PNG path (``matrix_upper``, ``occurrence_upper``, ..., ``keyframes_both`` or
        ``keyframes_upper`` and ``keyframes_lower``).
    warnings : list of str
    regions : RegionModel
    edgels : EdgelSet
    cache_dir : Path or None
    key, features_key : str
        Cache keys of the selection and of the features.
    """
    n_frames: int
    fps: float
    size: tuple
    localisation: object
    upper: KeyframeSet
    lower: KeyframeSet
    matrices: dict
    beta: dict
    flags: np.ndarray
    pictures: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    regions: Optional[RegionModel] = None
    edgels: Optional[EdgelSet] = None
    cache_dir: Optional[Path] = None
    key: str = ""
    features_key: str = ""

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: frames measured (no flag)."""
        return self.flags == 0

    def keyframes(self, part: str) -> KeyframeSet:
        if part not in PARTS:
            raise EngineError(f"part must be one of {PARTS}, got {part!r}")
        return getattr(self, part)

    def keyframe_frames(self) -> np.ndarray:
        """(K,) sorted union of the upper and lower keyframes: the frames to annotate."""
        return np.union1d(self.upper.frames, self.lower.frames).astype(np.int64)

    def keyframe_parts(self) -> dict:
        """Frame -> list of the parts (``"upper"``, ``"lower"``) whose own selection chose it."""
        return {int(f): [p for p in PARTS if f in self.keyframes(p).own_frames] for f in self.keyframe_frames()}

    def flagged(self) -> dict:
        """Frame -> list of reasons, for every flagged frame."""
        return {int(i): [FLAG_NAMES[b] for b in range(len(FLAG_NAMES)) if self.flags[i] >> b & 1]
                for i in np.flatnonzero(self.flags)}

    def frame_edgels(self, i: int) -> Edgels:
        """Edge elements of frame ``i`` (image pixels, with its body transform)."""
        return self.edgels[i]

    def annotation_share(self) -> float:
        """Share of frames to annotate: ``len(keyframe_frames()) / n_frames``."""
        return len(self.keyframe_frames()) / max(self.n_frames, 1)


# ---------------------------------------------------------------------------------------
# cache keys

def _hash(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.shape).encode() + str(p.dtype).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b"|")
    return h.hexdigest()[:16]


def _video_identity(source) -> list:
    """Names, sizes and modification times of the files behind a source."""
    path = Path(getattr(source, "path", ""))
    if hasattr(source, "file"):  # a folder of images: every file counts
        picked = [source.file(i) for i in range(len(source))]
    else:
        picked = [path]
    ident = []
    for f in picked:
        try:
            st = os.stat(f)
            ident.append([str(Path(f).resolve()), st.st_size, st.st_mtime_ns])
        except OSError:
            ident.append([str(f), None, None])
    return [ident, len(source), list(source.size), float(source.fps), int(getattr(source, "start", 0))]


def _code_version() -> str:
    """Hash of the stage's own source files: any change to the method invalidates old caches."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha1(str(VERSION).encode())
    for name in ("frames", "frst", "localise", "regions", "edgels", "distance", "keyframes", "selection_checks",
                 "keyframe_choice", "setup_check", "person", "analyse"):
        f = here / f"{name}.py"
        if f.exists():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _setup_json(setup: dict) -> dict:
    return {k: (int(setup[k]) if k == "frame" else [float(v) for v in setup[k]])
            for k in ("frame", "head", "l_foot", "r_foot") if k in setup}


def _video_name(source) -> list:
    """What makes two cache entries the same video: its path and the frame range, not its content."""
    return [str(Path(getattr(source, "path", "")).resolve()), int(getattr(source, "start", 0)), len(source)]


def default_cache_dir(video) -> Path:
    """``<video>.keypose-cache/`` beside the video file or image folder."""
    p = Path(video)
    return p.parent / (p.name + ".keypose-cache")


# ---------------------------------------------------------------------------------------
# localisation given as points (e.g. the truth, or another tracker)

def localisation_from_points(head, feet, size, confidence=None, lost=None):
    """A :class:`engine.localise.Localisation` from known head and feet tracks.

    Parameters
    ----------
    head : ndarray of shape (N, 2)
    feet : ndarray of shape (N, 2, 2)
    size : tuple (w, h)
    confidence : ndarray of shape (N,), optional
        Default 1.
    lost : ndarray of shape (N,), bool, optional
        Default: frames whose head or feet are not finite.
    """
    from .localise import Localisation

    head = np.asarray(head, float).reshape(-1, 2)
    feet = np.asarray(feet, float).reshape(-1, 2, 2)
    n = len(head)
    bad = ~(np.isfinite(head).all(1) & np.isfinite(feet).all((1, 2)))
    lost = bad if lost is None else (np.asarray(lost, bool) | bad)
    head = np.where(bad[:, None], 0.0, head)
    feet = np.where(bad[:, None, None], 0.0, feet)
    bbox = np.array([subject_box(head[i], feet[i], size) for i in range(n)], float).reshape(n, 4)
    conf = np.ones(n) if confidence is None else np.asarray(confidence, float)
    conf = np.where(lost, 0.0, conf)
    scale = np.linalg.norm(feet.mean(1) - head, axis=1) / 0.905
    return Localisation(head=head, feet=feet, bbox=bbox, confidence=conf, lost=lost, scale=scale,
                        head_lost=lost.copy(), feet_lost=np.repeat(lost[:, None], 2, 1))


def _localisation_arrays(loc) -> dict:
    if hasattr(loc, "arrays"):
        return loc.arrays()
    from dataclasses import fields
    return {f.name: getattr(loc, f.name) for f in fields(loc)}


def _localisation_load(arrays):
    from .localise import Localisation
    from dataclasses import fields
    return Localisation(**{f.name: np.asarray(arrays["loc_" + f.name]) for f in fields(Localisation)})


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
    from .frames import FrameSource, open_frames

    source = video if isinstance(video, FrameSource) or hasattr(video, "read") else open_frames(video, fps=fps)
    N = len(source)
    if N == 0:
        raise EngineError(f"{getattr(source, 'path', video)}: the video has no frames")
    if setup is None:
        raise EngineError(f"{getattr(source, 'path', video)}: no set-up marks (head, l_foot, r_foot) given")
    fps = float(source.fps)
    T = scaled_T(fps, T)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(getattr(source, "path", video))
    given = None if localisation is None else {k: np.asarray(v) for k, v in _localisation_arrays(localisation).items()}
    fkey = _hash("features", _code_version(), _video_identity(source), _setup_json(setup),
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
    from .keyframe_choice import choose_keyframes
    keysets, kept_warnings = choose_keyframes(D, C, alpha, T, betas, valid, shared=shared, annotated=annotated,
                                              use=keyframes)
    warnings += kept_warnings
    for part in PARTS:
        covered = int(keysets[part].covered.sum())
        if covered < np.ceil(alpha * N - 1e-9) and keyframes == "select":
            warnings.append(f"{part} body: only {covered} of {N} frames can be represented or interpolated "
                            f"({covered / N:.1%} < alpha = {alpha:.0%}) because of flagged frames")
    from .selection_checks import collapse_warnings
    warnings += collapse_warnings(keysets, C, valid, fps, beta_given=beta is not None)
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
        from .localise import localise
        from .setup_check import check_setup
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

    _write_matrices(cache, fkey, es, regions.n_regions, scaled(progress, 0.75, 0.9))
    _save_features(cache, fkey, loc, regions, es, flags, warnings, vkey)
    return _load_features(cache, fkey)


def _write_matrices(cache: Path, fkey: str, es: EdgelSet, n_labels: int, progress) -> None:
    """A, B, C of both parts straight into their cache files, through memory maps.

    The directed sums (2 x 2 x N^2 float32) go to scratch files beside them and are deleted
    after: nothing N x N is held in memory (at N = 18000 the sums are 5.2 GB, A, B, C 7.8 GB).
    """
    from numpy.lib.format import open_memmap
    N = len(es)
    cache.mkdir(parents=True, exist_ok=True)
    scratch = [cache / f"scratch-{fkey}-{name}.npy" for name in ("count", "total")]
    try:
        count, total = (open_memmap(p, mode="w+", dtype=np.float32, shape=(2, N, N)) for p in scratch)
        count, total, n = directed_sums(es, n_labels, progress, out=(count, total))
        for p, part in enumerate(PARTS):
            outs = [open_memmap(cache / f"matrix-{fkey}-{part}-{m}.npy", mode="w+", dtype=np.float32, shape=(N, N))
                    for m in "ABC"]
            combine(count[p], total[p], n[p], out=outs)
            for o in outs:
                o.flush()
            del outs
        del count, total
    finally:
        for p in scratch:
            _remove(p)


# ---------------------------------------------------------------------------------------
# pictures

def draw_pictures(result: Analysis, source, folder: Path) -> dict:
    """Matrix image and occurrence graph per part, contact sheet(s) of the keyframes; name -> path."""
    from . import pictures as pics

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


# ---------------------------------------------------------------------------------------
# cache files

def _features_paths(cache: Path, fkey: str):
    return cache / f"features-{fkey}.npz", cache / f"features-{fkey}.json"


def _save_features(cache, fkey, loc, regions, es, flags, warnings, vkey: str = "") -> None:
    """The features' arrays, then their index (JSON) last: the matrices are already written."""
    from .fileio import atomic_savez
    npz, meta = _features_paths(cache, fkey)
    arrays = {"loc_" + k: np.asarray(v) for k, v in _localisation_arrays(loc).items()}
    arrays.update(regions.to_arrays())
    arrays.update(es.to_arrays())
    arrays["flags"] = flags
    atomic_savez(npz, **arrays)
    atomic_write_json(meta, {"key": fkey, "version": VERSION, "video": vkey, "warnings": list(warnings)})


def _save_npy(path: Path, array) -> None:
    from .fileio import atomic_save_npy
    atomic_save_npy(path, np.asarray(array, np.float32))


def _load_features(cache: Path, fkey: str):
    npz, meta = _features_paths(cache, fkey)
    mpaths = {part: {m: cache / f"matrix-{fkey}-{part}-{m}.npy" for m in "ABC"} for part in PARTS}
    if not (npz.exists() and meta.exists() and all(p.exists() for d in mpaths.values() for p in d.values())):
        return None
    try:
        info = json.loads(meta.read_text())
        if info.get("key") != fkey:
            return None
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        loc = _localisation_load(arrays)
        regions = regions_from_arrays(arrays)
        es = EdgelSet.from_arrays(arrays)
        mats = {part: {m: np.load(p, mmap_mode="r") for m, p in d.items()} for part, d in mpaths.items()}
        return loc, regions, es, arrays["flags"].astype(np.uint8), info.get("warnings", []), mats
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None  # a damaged cache is recomputed, never trusted


def save_analysis(result: Analysis, cache: Path, video: str = "") -> None:
    """Write the selection level (D, keyframes, pictures, warnings) next to the features."""
    from .fileio import atomic_savez
    cache = Path(cache)
    akey = result.key
    for part in PARTS:
        _save_npy(cache / f"matrix-{akey}-{part}-D.npy", result.matrices[part]["D"])
    arrays = {}
    for part in PARTS:
        arrays.update(result.keyframes(part).to_arrays(part + "_"))
    atomic_savez(cache / f"keyframes-{akey}.npz", **arrays)
    fkey = result.features_key
    atomic_write_json(cache / f"analysis-{akey}.json", {
        "format": "keypose-analysis", "version": VERSION, "key": akey, "features": fkey, "video": video,
        "n_frames": result.n_frames, "fps": result.fps, "size": list(result.size),
        "beta": result.beta, "pictures": result.pictures, "warnings": result.warnings,
        "keyframes": {p: [int(f) for f in result.keyframes(p).frames] for p in PARTS},
        "flagged": {str(k): v for k, v in result.flagged().items()},
    })


KEEP_SELECTIONS = 4
"""Selections (alpha, T, beta, mode) kept per video: switching back to a recent one is instant."""


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:
        pass


def _remove(path: Path) -> None:
    """Delete a cache file or folder; one still open (a memory map on Windows) is left for later."""
    import shutil
    try:
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    except OSError:
        pass


def prune_cache(cache, video: str, fkey: str, akey: str, keep: int = KEEP_SELECTIONS) -> list:
    """Delete the cache entries of ``video`` that can no longer be used, so the cache stays bounded.

    The features of one video are N^2 matrices (8 x 1.3 GB at N = 18000): older features of
    the same video (another code version, set-up or localisation) are deleted, and of its
    selections the ``keep`` most recently used are kept (``akey`` always).  Scratch sums a
    killed run left behind go too.  Entries of other videos sharing the folder, and entries
    written before the cache recorded its video, are left alone.

    Parameters
    ----------
    cache : str or Path
    video : str
        Key of the video (path and frame range) the entries belong to.
    fkey, akey : str
        The features and selection in use.
    keep : int
        Selections of this features key to keep, ``akey`` included.

    Returns
    -------
    list of Path
        What was deleted (or tried to be).
    """
    cache = Path(cache)
    gone = []

    def read(meta):
        try:
            return json.loads(meta.read_text())
        except (OSError, ValueError):
            return {}

    # The index file goes first: an entry half deleted is then never found, only recomputed.
    for meta in cache.glob("features-*.json"):
        info = read(meta)
        k = info.get("key")
        if video and info.get("video") == video and k and k != fkey:
            gone += [meta, cache / f"features-{k}.npz", *cache.glob(f"matrix-{k}-*.npy")]
    usable, useless = [], []
    for meta in cache.glob("analysis-*.json"):
        info = read(meta)
        k = info.get("key")
        if not (video and info.get("video") == video and k) or k == akey:
            continue
        (usable if info.get("features") == fkey else useless).append((meta.stat().st_mtime, k, meta))
    usable.sort(reverse=True)  # most recently used first
    for _, k, meta in usable[max(keep - 1, 0):] + useless:
        gone += [meta, *cache.glob(f"matrix-{k}-*.npy"), cache / f"keyframes-{k}.npz", cache / f"pictures-{k}"]
    # Scratch sums left by a killed run (2 x 2 x N^2 float32); a running one keeps its open
    # files (POSIX) or cannot lose them (Windows refuses).
    gone += [p for p in cache.glob("scratch-*.npy") if not p.name.startswith(f"scratch-{fkey}-")]
    for path in gone:
        _remove(path)
    return gone


def load_analysis(cache, akey: str) -> Optional[Analysis]:
    """The cached analysis of key ``akey`` in ``cache``, or None if absent or incomplete."""
    cache = Path(cache)
    meta = cache / f"analysis-{akey}.json"
    if not meta.exists():
        return None
    try:
        info = json.loads(meta.read_text())
        if info.get("key") != akey or info.get("version") != VERSION:
            return None
        feats = _load_features(cache, info["features"])
        if feats is None:
            return None
        loc, regions, es, flags, _, mats = feats
        with np.load(cache / f"keyframes-{akey}.npz") as z:
            keysets = {p: keyset_from_arrays(z, p + "_") for p in PARTS}
        for part in PARTS:
            mats[part]["D"] = np.load(cache / f"matrix-{akey}-{part}-D.npy", mmap_mode="r")
        pictures = info.get("pictures", {})
        if any(not Path(p).exists() for p in pictures.values()):
            return None
        return Analysis(n_frames=int(info["n_frames"]), fps=float(info["fps"]), size=tuple(info["size"]),
                        localisation=loc, upper=keysets["upper"], lower=keysets["lower"], matrices=mats,
                        beta={k: float(v) for k, v in info["beta"].items()}, flags=flags, pictures=pictures,
                        warnings=list(info.get("warnings", [])), regions=regions, edgels=es,
                        cache_dir=cache, key=akey, features_key=info["features"])
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
