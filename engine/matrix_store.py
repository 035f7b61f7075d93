"""How the analysis stores its N x N matrices: what, in which dtype, sizes in advance, the scratch.

What is kept (issue 17 item 7): per body part C, float32 (4 N^2 bytes): beta, D, the
assignment and the transfer's keyframe ranking all read it, and a re-selection (another alpha,
T or beta) starts from it.  A and B are intermediate: never written.  D is a function of C and
beta (:func:`engine.distance.smooth`): the selection uses it in memory and it is not stored;
:class:`Matrices` computes it again only if something asks (nothing in the product does after
the selection; the pictures are drawn before).  float16 C would halve the disk but changes 6
of the 22 keyframes of the 1800-frame bench sequence (BENCHMARKS.md, "Scale"): not taken.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

C_DTYPE = np.float32
"""Stored C (features level): float32, the values the selection is defined on."""
SCRATCH_BYTES_PER_N2 = 2 * (2 + 4)
"""Directed sums of both parts: count (uint16, exact) and distance sums (float32)."""
MEMORY_SHARE = 0.5
"""The sums are held in memory when they take at most this share of the available memory."""


def features_bytes(N: int, scratch_on_disk: bool) -> int:
    """Disk the analysis will write for N frames: C of both parts, and the scratch sums when they
    go to disk.

    Examples
    --------
    >>> features_bytes(18000, scratch_on_disk=False) / 1e9   # C float32 of both parts
    2.592
    >>> features_bytes(18000, scratch_on_disk=True) / 1e9    # + count uint16, sums float32
    6.48
    """
    c = 2 * np.dtype(C_DTYPE).itemsize
    return int((c + (SCRATCH_BYTES_PER_N2 if scratch_on_disk else 0)) * N * N)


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


class Matrices(dict):
    """One part's matrices, ``{"C": (N, N)}``, with ``["D"]`` computed from C and beta when first asked.

    Examples
    --------
    >>> C = np.array([[0.0, 0.1, 0.9], [0.1, 0.0, 0.9], [0.9, 0.9, 0.0]], np.float32)
    >>> m = Matrices(C=C, beta=0.5)
    >>> "D" in m, m["D"].shape, "D" in m
    (False, (3, 3), True)
    """

    def __init__(self, *, beta: float, **arrays):
        super().__init__(**arrays)
        self.beta = float(beta)

    def __missing__(self, key):
        if key != "D":
            raise KeyError(key)
        from .distance import smooth
        self["D"] = smooth(np.asarray(self["C"], np.float32), self.beta)
        return self["D"]
