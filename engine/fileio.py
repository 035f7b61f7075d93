"""Atomic writes: a file is either its old self or its complete new self, never half of each."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _read_umask() -> int:
    # Read once at import: os.umask can only be read by setting it, which is not thread-safe.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp makes 0600 files; give the result the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then rename)."""
    return _atomic(path, lambda fh: fh.write(data))


def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def atomic_save_npy(path, array) -> Path:
    """``np.save`` to ``path`` atomically, streamed (no copy of the array in memory)."""
    return _atomic(path, lambda fh: np.save(fh, array))


def atomic_savez(path, **arrays) -> Path:
    """``np.savez_compressed`` to ``path`` atomically."""
    return _atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


def load_npz(path, what: str) -> dict:
    """All arrays of an ``.npz`` file as a dict; errors name the file and ``what`` it should be.

    Raises
    ------
    EngineError
        ``"<path>: <what> file not found"`` or ``"<path>: cannot read <what>: <reason>"``.
    """
    from . import EngineError
    path = Path(path)
    if not path.exists():
        raise EngineError(f"{path}: {what} file not found")
    import zipfile
    import zlib
    try:
        data = np.load(path, allow_pickle=False, mmap_mode=None)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a bare .npy, not an archive of named arrays
            raise ValueError("not an .npz archive of named arrays")
        with data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, MemoryError,
            NotImplementedError, RuntimeError) as exc:
        # Damaged archives fail in many ways (a CRC, a header, an unsupported compression).
        raise EngineError(f"{path}: cannot read {what}: {type(exc).__name__}: {str(exc)[:200]}") from None


def backup(path) -> Path | None:
    """Copy an existing file to ``<name>.<timestamp>.bak`` beside it; return the copy's path."""
    path = Path(path)
    if not path.exists():
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S")
    dest = path.with_name(f"{path.name}.{stamp}.bak")
    n = 1
    while dest.exists():
        dest = path.with_name(f"{path.name}.{stamp}-{n}.bak")
        n += 1
    shutil.copy2(path, dest)
    return dest
