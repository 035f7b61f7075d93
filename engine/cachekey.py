"""What the caches are keyed on: the video's content, not where it lies or when it was touched;
and the code that computed them (:func:`code_version`).

A moved, copied or touched video keeps its cache; a frame whose pixels change gets new
features.  The key hashes, per file behind the source (each image of a folder, or the video
file), its size and a sample of its bytes: small files whole, larger ones their first and
last 16 KB and four 4 KB blocks between.  The end of a PNG holds the zlib checksum of all its
pixels, so any pixel change of a PNG frame is seen; for JPEG frames and video files a change
confined to unsampled bytes that keeps the file size exact could be missed (BENCHMARKS.md has
what the key costs).

Examples
--------
>>> from engine.frames import open_frames           # doctest: +SKIP
>>> content_key(open_frames("scene/main"))           # doctest: +SKIP
'3f0a...'
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

WHOLE_BELOW = 64 << 10
"""Files up to this size are hashed whole."""
EDGE = 16 << 10
BLOCK = 4 << 10
MIDDLE_BLOCKS = 4
VIDEO_EDGE = 1 << 20
VIDEO_BLOCKS = 64
VIDEO_BLOCK = 64 << 10


def _sample(h, path: Path, edge: int, n_blocks: int, block: int) -> None:
    """Update ``h`` with the size and sampled bytes of one file."""
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            h.update(size.to_bytes(8, "little"))
            if size <= max(WHOLE_BELOW, 2 * edge + n_blocks * block):
                h.update(fh.read())
                return
            h.update(fh.read(edge))
            for k in range(1, n_blocks + 1):
                fh.seek(edge + (size - 2 * edge - block) * k // (n_blocks + 1))
                h.update(fh.read(block))
            fh.seek(size - edge)
            h.update(fh.read(edge))
    except OSError:
        h.update(b"unreadable")  # decodes as None: flagged, never a crash here


def content_key(source) -> str:
    """Hex key of a frame source's content, frame range, size and rate (not its path or times).

    Parameters
    ----------
    source : FrameSource
        A folder of images (``source.file(i)``) or a video file (``source.path``).

    Returns
    -------
    str
        32 hex digits.
    """
    h = hashlib.blake2b(digest_size=16)
    h.update(repr((len(source), tuple(source.size), float(source.fps), int(getattr(source, "start", 0)))).encode())
    if hasattr(source, "file"):
        for i in range(len(source)):
            _sample(h, Path(source.file(i)), EDGE, MIDDLE_BLOCKS, BLOCK)
    else:
        _sample(h, Path(getattr(source, "path", "")), VIDEO_EDGE, VIDEO_BLOCKS, VIDEO_BLOCK)
    return h.hexdigest()


def code_version(names, seed="") -> str:
    """Hash of the engine's source files a cache depends on: a changed method recomputes it.

    Parameters
    ----------
    names : sequence of str
        Engine modules (``"frst"``) or packages (``"localise"``: every file of it).
    seed : str
        Mixed in first (a stage's format version).

    Returns
    -------
    str
        16 hex digits.
    """
    engine = Path(__file__).resolve().parent
    h = hashlib.sha1(str(seed).encode())
    for name in names:
        files = sorted((engine / name).glob("*.py")) if (engine / name).is_dir() else [engine / f"{name}.py"]
        for f in files:
            if f.exists():
                h.update(f.read_bytes())
    return h.hexdigest()[:16]
