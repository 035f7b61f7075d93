"""Checks of values read from files, before anything uses them: type, range, length.

Every check takes ``where`` (the file and the field, e.g. ``"ann.json: keyframe 12, joint
head"``) and raises :class:`engine.EngineError` with it.  A number is a finite real given as
a number: ``True``, ``"3"`` or ``NaN`` are mistakes, not values.

Examples
--------
>>> real(2, "f: x")
2.0
>>> whole(3.0, "f: frame", low=0)
3
>>> read_json_text('{"a": [1, 2]}', "f")
{'a': [1, 2]}
"""
from __future__ import annotations

import json
import math
from numbers import Integral, Real

from . import EngineError

MAX_JSON_BYTES = 64 << 20
"""Largest JSON file read (64 MiB: about 200,000 fully annotated keyframes)."""


def is_number(value) -> bool:
    """A real number given as a number: not a bool, not a string."""
    return isinstance(value, Real) and not isinstance(value, bool)


def real(value, where: str, low: float = -math.inf, high: float = math.inf) -> float:
    """A finite real number in ``[low, high]``, as float."""
    if not is_number(value):
        raise EngineError(f"{where}: expected a number, got {show(value)}")
    try:
        x = float(value)
    except (OverflowError, ValueError):
        raise EngineError(f"{where}: {show(value)} is out of range") from None
    if not math.isfinite(x):
        raise EngineError(f"{where}: must be finite, got {show(value)}")
    if not low <= x <= high:
        raise EngineError(f"{where}: {show(value)} is outside {low:g}..{high:g}")
    return x


def whole(value, where: str, low: int = 0, high: int = 10 ** 9, what: str = "value") -> int:
    """A whole number in ``[low, high]``: an int, or a float with no fraction (3.0, not 3.7)."""
    if not is_number(value):
        raise EngineError(f"{where}: {what} must be a whole number, got {show(value)}")
    if not isinstance(value, Integral):
        try:
            ok = math.isfinite(float(value)) and float(value) == int(value)
        except (OverflowError, ValueError):
            ok = False
        if not ok:
            raise EngineError(f"{where}: {what} must be a whole number, got {show(value)}")
    n = int(value)
    if n < low:
        raise EngineError(f"{where}: {what} must be >= {low}, got {show(value)}")
    if n > high:
        raise EngineError(f"{where}: {what} must be <= {high}, got {show(value)}")
    return n


def pair(value, where: str, low=(-math.inf, -math.inf), high=(math.inf, math.inf)) -> tuple:
    """``[x, y]``: a list of exactly two finite numbers, each within its bounds."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise EngineError(f"{where}: expected [x, y], got {show(value)}")
    if not all(is_number(v) for v in value):
        raise EngineError(f"{where}: expected [x, y] as two numbers, got {show(value)}")
    try:
        x, y = float(value[0]), float(value[1])
    except (OverflowError, ValueError):  # 10**400 is a number, but no float
        raise EngineError(f"{where}: coordinates out of range, got {show(value)}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise EngineError(f"{where}: coordinates must be finite, got {show(value)}")
    if not (low[0] <= x <= high[0] and low[1] <= y <= high[1]):
        raise EngineError(f"{where}: {show(value)} is outside x {low[0]:g}..{high[0]:g}, y {low[1]:g}..{high[1]:g}")
    return x, y


def show(value, limit: int = 60) -> str:
    """A short repr: a fuzzed 10-MB string or a 1000-deep list must not flood the message."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # int too long to print, nesting too deep
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit] + "..."


def _no_constant(name):
    raise ValueError(f"{name} is not a number JSON allows")


def read_json_text(text: str, where: str):
    """Parse JSON text, refusing NaN/Infinity, integers of thousands of digits and deep nesting.

    The nesting is bounded by the interpreter's recursion limit (about 1000): the C parser
    stops there with a RecursionError, reported like any other malformed file.  Values are
    never walked recursively afterwards (every check here looks at one known level).
    """
    try:
        return json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise EngineError(f"{where}: not valid JSON (lists or objects nested too deeply)") from None
    except ValueError as exc:  # JSONDecodeError is a ValueError; so are 5000-digit ints
        raise EngineError(f"{where}: not valid JSON ({show(str(exc), 120)})") from None


def read_json_file(path, what: str, max_bytes: int = MAX_JSON_BYTES):
    """Read and parse a JSON file of at most ``max_bytes``; errors name the file and ``what`` it is."""
    from pathlib import Path
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise EngineError(f"{path}: {what} file is {size} bytes, more than the {max_bytes} accepted")
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise EngineError(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise EngineError(f"{path}: is a folder, not a {what} file") from None
    except OSError as exc:
        raise EngineError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise EngineError(f"{path}: cannot read {what}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return read_json_text(text, f"{path}: cannot read {what}")
