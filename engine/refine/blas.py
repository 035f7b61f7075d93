"""LAPACK on one thread for the small banded solves of the lsq solver (OpenBLAS via ctypes)."""
from __future__ import annotations

import contextlib
import ctypes
from pathlib import Path

_BLAS_LIBS = None


def _blas_set_threads_functions():
    """``openblas_set_num_threads_local`` of the OpenBLAS builds scipy/numpy ship, if any."""
    global _BLAS_LIBS
    if _BLAS_LIBS is None:
        import numpy
        import scipy
        found = []
        for pkg in (scipy, numpy):
            libs = Path(pkg.__file__).resolve().parent.parent / f"{pkg.__name__}.libs"
            for path in sorted(libs.glob("*openblas*")) if libs.is_dir() else []:
                try:
                    fn = ctypes.CDLL(str(path)).openblas_set_num_threads_local
                except (OSError, AttributeError):
                    continue
                fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
                found.append(fn)
        _BLAS_LIBS = found
    return _BLAS_LIBS


@contextlib.contextmanager
def _single_threaded_blas():
    """Run LAPACK on one thread (this thread only), restoring the setting afterwards.

    The banded factorisations here are small (a band of ~80); OpenBLAS splits their blocks
    over threads, and on a busy machine the threads' synchronisation made each solve far
    slower (BENCHMARKS.md, "Refinement").  Without an
    OpenBLAS that exposes the call (another BLAS, another platform) nothing changes.
    """
    fns = _blas_set_threads_functions()
    old = [fn(1) for fn in fns]
    try:
        yield
    finally:
        for fn, n in zip(fns, old):
            fn(n)
