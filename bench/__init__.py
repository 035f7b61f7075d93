"""Benchmarks (``make bench``, ``python -m bench.<stage>``): figures for BENCHMARKS.md.

Importing it loads the repository as the package ``keypose`` (:func:`addon.package.load`),
so that the benchmarks, the tests and the add-on share one engine, ``keypose.engine``, in a process.
"""
import sys as _sys
from pathlib import Path as _Path

_ROOT = str(_Path(__file__).resolve().parents[1])
if _ROOT not in _sys.path:
    _sys.path.insert(0, _ROOT)
from addon import package as _package  # noqa: E402

_package.load()
