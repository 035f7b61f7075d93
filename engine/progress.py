"""Progress reporting and cancellation shared by every stage.

A stage takes ``progress=None`` or a callable ``progress(done, total, label)``.  The
callable may return ``False`` to ask the stage to stop; the stage then raises
:class:`engine.Cancelled`.  :class:`ConsoleProgress` prints rate and time left.
"""
from __future__ import annotations

import sys
import time
from typing import Callable, Optional

from . import Cancelled

ProgressFn = Callable[[int, int, str], Optional[bool]]


def report(progress: Optional[ProgressFn], done: int, total: int, label: str) -> None:
    """Call ``progress`` if given; raise :class:`Cancelled` if it returns ``False``."""
    if progress is not None and progress(done, total, label) is False:
        raise Cancelled(f"{label}: cancelled at {done}/{total}")


def scaled(progress: Optional[ProgressFn], start: float, stop: float, total: int = 1000) -> Optional[ProgressFn]:
    """Map a sub-stage's progress onto the ``[start, stop]`` share of an outer bar."""
    if progress is None:
        return None

    def inner(done: int, sub_total: int, label: str) -> Optional[bool]:
        frac = start + (stop - start) * (done / max(sub_total, 1))
        return progress(int(round(frac * total)), total, label)
    return inner


class ConsoleProgress:
    """Prints ``label  done/total  rate/s  ETA`` to stderr, at most every ``interval`` seconds."""

    def __init__(self, stream=None, interval: float = 0.5):
        self.stream = stream
        self.interval = interval
        self._label = None
        self._t0 = 0.0
        self._done0 = 0
        self._last = 0.0

    def __call__(self, done: int, total: int, label: str) -> None:
        now = time.monotonic()
        if label != self._label:
            # A bar may start part-way (a resumed or scaled stage): rate counts from here.
            self._label, self._t0, self._done0, self._last = label, now, done, 0.0
        if now - self._last < self.interval and done < total:
            return
        self._last = now
        elapsed = now - self._t0
        # Too early for a rate: a first call would divide by almost nothing.
        rate = (done - self._done0) / elapsed if elapsed > 0.05 and done > self._done0 else float("nan")
        left = (total - done) / rate if rate > 0 else float("nan")
        rate_text = f"{rate:8.1f}/s" if rate == rate else "       ?/s"
        eta = f"{left:6.1f}s left" if left == left else "   ?   left"
        end = "\n" if done >= total else "\r"
        # sys.stderr looked up now, not at import: it may have been replaced since (a test's capture)
        stream = self.stream if self.stream is not None else sys.stderr
        stream.write(f"{label:<28s} {done:>6d}/{total:<6d} {rate_text} {eta}{end}")
        stream.flush()
