"""The reference camera of a run, read from a JSON file or a scene's ``truth.npz``.

* JSON ``{"K": 3x3, "R": 3x3, "t": [3], "width": w, "height": h, "K_main": 3x3}``: the
  reference camera relative to the main one (``x_ref = R @ x_main + t``; the world is then
  the main camera's frame); ``K``, ``R``, ``t`` may also be per frame, ``(N, 3, 3)`` /
  ``(N, 3)``; ``K_main`` (optional) places the reconstruction at the person's depth.
* a scene's ``truth.npz``: ``K, R, t`` (main) and ``K_ref, R_ref, t_ref`` (reference), world
  -> camera, per frame, plus ``width``/``height``.

Every value is checked before use: finite numbers, focal lengths > 0, rotations orthonormal
with determinant +1, sizes positive whole numbers of pixels; per-frame arrays (the video's
numbering) are cut to the run's range.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import EngineError, schema

MAX_SIDE = 65536


def _only_numbers(value, depth: int = 3) -> bool:
    """Nested lists (at most ``depth + 1`` deep) of numbers, no booleans or strings; arrays pass."""
    if isinstance(value, np.ndarray):
        return True
    level = [value]
    for _ in range(depth + 1):
        if all(schema.is_number(v) for v in level):
            return True
        if not all(isinstance(v, list) for v in level):
            return False
        level = [x for v in level for x in v]
    return False


def _array(value, where: str) -> np.ndarray:
    """A numeric array from JSON lists (refusing strings, booleans, ragged lists)."""
    if not _only_numbers(value):
        raise EngineError(f"{where}: expected numbers (3x3, 3x3, 3 or per frame), got {schema.show(value)}")
    try:
        a = np.asarray(value)
    except (ValueError, TypeError, OverflowError):
        raise EngineError(f"{where}: not a regular array of numbers") from None
    if a.dtype.kind not in "fiu":
        raise EngineError(f"{where}: expected numbers (3x3, 3x3, 3 or per frame), got dtype {a.dtype}")
    try:
        a = a.astype(np.float64)
    except OverflowError:
        raise EngineError(f"{where}: numbers out of range") from None
    if not np.isfinite(a).all():
        raise EngineError(f"{where}: holds values that are not finite")
    return a


def _per_frame(cam, what: str, path, n: int, start: int) -> tuple:
    out = []
    for a, rank in zip(cam, (2, 2, 1)):
        if a.ndim == rank:
            a = np.broadcast_to(a, (n,) + a.shape).copy()
        elif a.ndim == rank + 1 and len(a) >= start + n and len(a) > n:
            a = a[start:start + n]
        if a.shape[1:] != ((3, 3) if rank == 2 else (3,)) or len(a) != n:
            raise EngineError(f"{path}: {what} K, R, t have shapes {[x.shape for x in cam]}; expected 3x3, "
                              f"3x3, 3 (or per frame for the {n} frames of the video range)")
        out.append(a)
    K, R, t = out
    if not ((K[:, 0, 0] > 0) & (K[:, 1, 1] > 0)).all():
        raise EngineError(f"{path}: {what} K has a focal length <= 0 (frame {int(np.argmin(K[:, 0, 0]))})")
    err = np.abs(np.einsum("nab,ncb->nac", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(~(err < 1e-3) | ~(np.linalg.det(R) > 0))
    if bad.size:
        raise EngineError(f"{path}: {what} R is not a rotation (orthonormal, determinant +1) at frame {int(bad[0])}")
    return K, R, t


def _side(value, where: str) -> int:
    return schema.whole(value, where, 1, MAX_SIDE, what="size")


def load_reference_camera(path, n: int, start: int, size: tuple) -> dict:
    """The reference camera (and the main one when known), per frame of the run.

    Parameters
    ----------
    path : str or Path
        ``.json`` or ``.npz`` (a scene's truth).
    n, start : int
        Frames of the run and the video frame of its first.
    size : (int, int)
        The video's size, the reference view's when the file does not say.

    Returns
    -------
    dict
        ``ref``: (K (n, 3, 3), R (n, 3, 3), t (n, 3)); ``main``: the same or None (identity);
        ``size``: (w, h) of the reference view.

    Raises
    ------
    EngineError
        Naming the file and the field.
    """
    path = Path(path)
    where = f"--reference-camera {path}"
    main = None
    if path.suffix == ".npz":
        from .fileio import load_npz
        from .truth import validate_truth
        d = load_npz(path, "reference camera")
        missing = [k for k in ("K", "R", "t", "K_ref", "R_ref", "t_ref") if k not in d]
        if missing:
            raise EngineError(f"{where}: cannot read K, R, t (missing {missing})")
        if "joints_2d" in d:
            validate_truth(d, where)
        main = tuple(_array(d[k], f"{where}: {k}") for k in ("K", "R", "t"))
        ref = tuple(_array(d[k], f"{where}: {k}") for k in ("K_ref", "R_ref", "t_ref"))
        w = _side(d["width"].item() if "width" in d and d["width"].shape == () else size[0], f"{where}: width")
        h = _side(d["height"].item() if "height" in d and d["height"].shape == () else size[1], f"{where}: height")
    else:
        doc = schema.read_json_file(path, "reference camera")
        if not isinstance(doc, dict):
            raise EngineError(f"{where}: expected an object with K, R, t, width, height")
        missing = [k for k in ("K", "R", "t") if k not in doc]
        if missing:
            raise EngineError(f"{where}: cannot read K, R, t (missing {missing})")
        ref = tuple(_array(doc[k], f"{where}: {k}") for k in ("K", "R", "t"))
        if doc.get("K_main") is not None:  # the world is the main camera's frame
            main = (_array(doc["K_main"], f"{where}: K_main"), np.eye(3), np.zeros(3))
        w = _side(doc.get("width", size[0]), f"{where}: width")
        h = _side(doc.get("height", size[1]), f"{where}: height")
    return {"ref": _per_frame(ref, "reference", where, n, start),
            "main": None if main is None else _per_frame(main, "main", where, n, start), "size": (w, h)}
