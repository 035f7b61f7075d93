"""The analysis cache: keys from the inputs and the code, features and selections on disk, pruning."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Optional

import numpy as np

from ..distance import PARTS
from ..edgels import EdgelSet
from ..fileio import atomic_write_json
from ..matrix_store import Matrices
from ..keyframes import from_arrays as keyset_from_arrays
from ..regions import from_arrays as regions_from_arrays
from .result import Analysis, VERSION, _localisation_arrays, _localisation_load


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


def _code_version() -> str:
    """Hash of the stage's own source files: any change to the method invalidates old caches."""
    from ..cachekey import code_version
    return code_version(("frames", "frst", "localise", "regions", "edgels", "intensity_edgels", "distance",
                         "distance_maps", "matrix_store", "keyframes", "keyframeset",
                         "selection_checks", "keyframe_choice", "setup_check", "person", "person_gate", "analyse",
                         "geometry"), seed=VERSION)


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
# cache files

def _features_paths(cache: Path, fkey: str):
    return cache / f"features-{fkey}.npz", cache / f"features-{fkey}.json"


def _save_features(cache, fkey, loc, regions, es, flags, warnings, vkey: str = "") -> None:
    """The features' arrays, then their index (JSON) last: the matrices are already written."""
    from ..fileio import atomic_savez
    npz, meta = _features_paths(cache, fkey)
    arrays = {"loc_" + k: np.asarray(v) for k, v in _localisation_arrays(loc).items()}
    arrays.update(regions.to_arrays())
    arrays.update(es.to_arrays())
    arrays["flags"] = flags
    atomic_savez(npz, **arrays)
    atomic_write_json(meta, {"key": fkey, "version": VERSION, "video": vkey, "warnings": list(warnings)})


def _load_features(cache: Path, fkey: str):
    npz, meta = _features_paths(cache, fkey)
    mpaths = {part: {"C": cache / f"matrix-{fkey}-{part}-C.npy"} for part in PARTS}  # A, B: never stored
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
    """Write the selection level (keyframes, beta, pictures, warnings) next to the features."""
    from ..fileio import atomic_savez
    cache = Path(cache)
    akey = result.key
    arrays = {}  # D is not stored: a function of C and beta (engine.matrix_store)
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
        betas = {k: float(v) for k, v in info["beta"].items()}
        mats = {part: Matrices(C=mats[part]["C"], beta=betas[part]) for part in PARTS}
        pictures = info.get("pictures", {})
        if any(not Path(p).exists() for p in pictures.values()):
            return None
        return Analysis(n_frames=int(info["n_frames"]), fps=float(info["fps"]), size=tuple(info["size"]),
                        localisation=loc, upper=keysets["upper"], lower=keysets["lower"], matrices=mats,
                        beta=betas, flags=flags, pictures=pictures,
                        warnings=list(info.get("warnings", [])), regions=regions, edgels=es,
                        cache_dir=cache, key=akey, features_key=info["features"])
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
