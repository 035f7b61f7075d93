"""How the analysis stores its N x N matrices: dtypes, sizes in advance, the directed sums' scratch.

What is kept (issue 17 item 7): per body part C (the features level: beta, D, the assignment
and the transfer's keyframe ranking read it) and D (the selection level: only the pictures and
a cached analysis read it back; the selection itself uses D as computed, in float32).  Both are
stored as float16: 2 bytes a pair instead of 4, a relative rounding of at most 2^-11 (4.9e-4).
A and B are intermediate: never written.  BENCHMARKS.md ("Scale") gives what the rounding
changes (keyframes, assignments, PA-MPJPE on the bench scenes) and the sizes at 18,000 frames.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

C_DTYPE = np.float16
"""Stored C (features level)."""
D_DTYPE = np.float16
"""Stored D (selection level; pictures and reloads only)."""
SCRATCH_BYTES_PER_N2 = 2 * (2 + 4)
"""Directed sums of both parts: count (uint16, exact) and distance sums (float32)."""
MEMORY_SHARE = 0.5
"""The sums are held in memory when they take at most this share of the available memory."""


def features_bytes(N: int, scratch_on_disk: bool) -> int:
    """Disk the analysis will write for N frames: C and D of both parts, D's temporary copy, and
    the scratch sums when they go to disk.

    Examples
    --------
    >>> features_bytes(18000, scratch_on_disk=False) / 1e9   # C, D float16 of both parts + one D temp
    3.24
    """
    c = 2 * np.dtype(C_DTYPE).itemsize
    d = 2 * np.dtype(D_DTYPE).itemsize + np.dtype(D_DTYPE).itemsize
    return int((c + d + (SCRATCH_BYTES_PER_N2 if scratch_on_disk else 0)) * N * N)


def available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``; else free pages)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 0


def scratch_in_memory(N: int, available=None) -> bool:
    """Whether the directed sums of N frames go in memory (fast, no disk) rather than scratch files."""
    available = available_memory() if available is None else available
    return SCRATCH_BYTES_PER_N2 * N * N <= MEMORY_SHARE * available


def scratch_arrays(N: int, edgels, paths=None):
    """The (count, total) arrays of shape (2, N, N) the directed sums fill.

    ``count`` is uint16 (whole numbers up to the elements of a frame: exact) unless a frame has
    more elements than that holds; ``total`` float32.  ``paths`` (two files) puts them in
    allocated memory maps instead of memory.
    """
    from .fileio import open_memmap_allocated
    counts = np.asarray(edgels.counts())
    count_dtype = np.uint16 if (counts.max() if counts.size else 0) < np.iinfo(np.uint16).max else np.float32
    if paths is None:
        return np.zeros((2, N, N), count_dtype), np.zeros((2, N, N), np.float32)
    return (open_memmap_allocated(paths[0], dtype=count_dtype, shape=(2, N, N)),
            open_memmap_allocated(paths[1], dtype=np.float32, shape=(2, N, N)))
