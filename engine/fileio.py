"""Atomic writes: a file is either its old self or its complete new self, never half of each.

A write the disk refuses (full, read-only, no permission) is a :class:`DiskError`, naming the
path: an :class:`engine.EngineError` (bad input: exit 2 in the batch) that is also the
``OSError`` it was.  Temporary files carry a lock while written, so a later run removes the
ones a killed run left (:func:`remove_stale_temps`) and never a live run's.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from . import EngineError

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; stale temporary files are removed by age
    fcntl = None

DISK_ERRNOS = frozenset(e for e in (errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM,
                                    getattr(errno, "EDQUOT", None), errno.EFBIG) if e is not None)
"""The errors that say the disk, not the program, is at fault."""
STALE_AGE_S = 24 * 3600
"""Without locks (Windows), a temporary file this old is taken as a killed run's."""


class DiskError(OSError, EngineError):
    """A write the disk refused: full, read-only or not permitted; the message names the path."""

    def __str__(self) -> str:
        return str(self.strerror)


def disk_error(exc: OSError, path, doing: str = "write") -> DiskError:
    """The :class:`DiskError` for an ``OSError`` of writing ``path``."""
    reason = {errno.ENOSPC: "the disk is full", errno.EROFS: "the folder is on a read-only file system",
              errno.EACCES: "permission denied", errno.EPERM: "not permitted",
              errno.EFBIG: "the file is too large for this file system"}.get(exc.errno, exc.strerror)
    if getattr(errno, "EDQUOT", None) == exc.errno:
        reason = "the disk quota is exceeded"
    err = DiskError(exc.errno, f"{exc.filename or path}: cannot {doing}: {reason}")
    err.filename = str(exc.filename or path)
    return err


def _disk_cause(exc: BaseException):
    """The disk's OSError behind ``exc``: itself, or what it was raised while handling.

    A full disk under ``np.savez`` surfaces as ``ValueError: seek of closed file`` from the
    zip writer's clean-up, with the ENOSPC as its context.
    """
    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, OSError) and exc.errno in DISK_ERRNOS:
            return exc
        exc, seen = exc.__context__, seen + 1
    return None


def _human(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000


def ensure_free(folder, nbytes: int, what: str) -> None:
    """Refuse, before writing, when ``folder``'s disk has less than ``nbytes`` (plus 1% and 256 KB) free.

    Raises
    ------
    DiskError
        ``"<folder>: <what> need 1.3 GB, only 0.2 GB is free there"``.
    """
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        return  # cannot tell: the writes themselves still report a full disk
    need = int(nbytes * 1.01) + (256 << 10)
    if free < need:
        raise DiskError(errno.ENOSPC, f"{folder}: {what} need {_human(need)} of disk, only {_human(free)} is free "
                                      "there; free some space or choose another output (cache) folder")


def open_memmap_allocated(path, dtype, shape):
    """``numpy.lib.format.open_memmap(path, "w+")`` with the file's blocks allocated up front.

    A memory map over a sparse file on a full disk dies by SIGBUS on the first page written,
    with no message; allocated first (``posix_fallocate``), a full disk is a
    :class:`DiskError` here instead, and no partial file is left.
    """
    from numpy.lib.format import open_memmap
    path = Path(path)
    try:
        mm = open_memmap(path, mode="w+", dtype=dtype, shape=shape)
        if hasattr(os, "posix_fallocate"):
            fd = os.open(path, os.O_RDWR)
            try:
                os.posix_fallocate(fd, 0, os.fstat(fd).st_size)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                    raise
            finally:
                os.close(fd)
        return mm
    except OSError as exc:
        mm = None
        _unlink_quietly(path)
        if exc.errno in DISK_ERRNOS:
            raise disk_error(exc, path, "allocate a memory-mapped matrix") from None
        raise


def _unlink_quietly(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _lock(path):
    """An open descriptor holding an exclusive lock on ``path`` (None without fcntl)."""
    if fcntl is None:
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:  # no locks on this file system (some network mounts): the file stays unlocked,
        os.close(fd)  # and remove_stale_temps, unable to lock it either, leaves it alone
        return None
    return fd


def remove_stale_temps(folder) -> list:
    """Delete the temporary files (``.<name>.*.tmp``) killed runs left in ``folder``.

    A live writer holds a lock on its temporary file, so only the dead ones go; without
    locks (Windows) only those older than :data:`STALE_AGE_S`.
    """
    gone = []
    try:
        candidates = [p for p in Path(folder).iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]
    except OSError:
        return gone
    for p in candidates:
        try:
            if fcntl is None:
                if time.time() - p.stat().st_mtime < STALE_AGE_S:
                    continue
            else:
                fd = os.open(p, os.O_RDONLY)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    continue  # a live writer's
                finally:
                    os.close(fd)
            p.unlink()
            gone.append(p)
        except OSError:
            pass
    return gone


def _read_umask() -> int:
    # Read once at import: os.umask can only be read by setting it, which is not thread-safe.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        if exc.errno in DISK_ERRNOS:
            raise disk_error(exc, path) from None
        raise
    lock = None
    try:
        lock = _lock(tmp)  # held until renamed: remove_stale_temps leaves a live write alone
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp makes 0600 files; give the result the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException as exc:
        _unlink_quietly(tmp)
        cause = _disk_cause(exc)
        if cause is not None and not isinstance(exc, DiskError):
            raise disk_error(cause, path) from None
        raise
    finally:
        if lock is not None:
            os.close(lock)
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
    # Copied to a temporary name, then given its name: a kill mid-copy leaves no truncated .bak,
    # only a temporary file, which the next run removes (remove_stale_temps).
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise (disk_error(exc, path, "back up") if exc.errno in DISK_ERRNOS else exc) from None
    lock = None
    try:
        lock = _lock(tmp)
        with os.fdopen(fd, "wb") as fh:
            _copy_into(path, fh)
            fh.flush()
            os.fsync(fh.fileno())
        shutil.copystat(path, tmp)
        n = 0
        while True:
            dest = path.with_name(f"{path.name}.{stamp}.bak" if n == 0 else f"{path.name}.{stamp}-{n}.bak")
            try:
                os.link(tmp, dest)  # fails if dest exists: a concurrent backup keeps its own name
                break
            except FileExistsError:
                n += 1
            except OSError:  # no hard links on this file system (FAT): rename, checking first
                if dest.exists():
                    n += 1
                    continue
                os.replace(tmp, dest)
                break
    except OSError as exc:
        raise (disk_error(exc, path, "back up") if exc.errno in DISK_ERRNOS else exc) from None
    finally:
        _unlink_quietly(tmp)
        if lock is not None:
            os.close(lock)
    return dest


def _copy_into(src: Path, fh) -> None:
    with open(src, "rb") as f:
        shutil.copyfileobj(f, fh, 1 << 20)
