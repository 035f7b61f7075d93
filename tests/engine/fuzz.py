"""A small seeded mutation fuzzer shared by the reader fuzz tests (tests/engine/test_fuzz_*.py).

A case is a valid file with one targeted mutation whose verdict is known by construction
(``"invalid"``: the file must be refused; ``"valid"``: it must be accepted; ``"either"``:
random bytes, any clean outcome).  Each case is read, and it must end in acceptance or an
:class:`engine.EngineError`, never another exception; an accepted ``"invalid"`` case is
accepted nonsense, a refused ``"valid"`` one a false refusal.  Optional valid noise (unknown
keys, equivalent spellings) rides along so the targeted field is not the only change.
"""
from __future__ import annotations

import json
import traceback
from dataclasses import dataclass, field

from keypose.engine import EngineError

NORMAL_CASES = 500
SLOW_CASES = 5000


@dataclass
class Totals:
    cases: int = 0
    accepted: int = 0
    clean_errors: int = 0
    other_exceptions: list = field(default_factory=list)
    accepted_nonsense: list = field(default_factory=list)
    false_refusals: list = field(default_factory=list)

    def line(self, name: str) -> str:
        return (f"{name}: {self.cases} cases, {self.accepted} accepted, {self.clean_errors} clean errors, "
                f"{len(self.other_exceptions)} other exceptions, {len(self.accepted_nonsense)} accepted nonsense, "
                f"{len(self.false_refusals)} valid files refused")

    def assert_clean(self, name: str) -> None:
        print(self.line(name))
        assert not self.other_exceptions, self.other_exceptions[:3]
        assert not self.accepted_nonsense, self.accepted_nonsense[:3]
        assert not self.false_refusals, self.false_refusals[:3]


def run_case(totals: Totals, verdict: str, what: str, read, check=None) -> None:
    """Read one mutated file with ``read()``; ``check(value)`` asserts an accepted value is sane."""
    totals.cases += 1
    try:
        value = read()
    except EngineError as exc:
        totals.clean_errors += 1
        if not str(exc).strip():
            totals.other_exceptions.append((what, "EngineError with an empty message"))
        if verdict == "valid":
            totals.false_refusals.append((what, str(exc)[:300]))
        return
    except RecursionError:  # noqa: B014 - listed apart: the issue's first traceback
        totals.other_exceptions.append((what, "RecursionError"))
        return
    except Exception as exc:  # noqa: BLE001 - any other exception is the failure counted
        totals.other_exceptions.append((what, f"{type(exc).__name__}: {exc}"[:300],
                                        traceback.format_exc(limit=3)[-600:]))
        return
    totals.accepted += 1
    if verdict == "invalid":
        totals.accepted_nonsense.append(what)
        return
    if check is not None:
        try:
            check(value)
        except AssertionError as exc:
            totals.accepted_nonsense.append((what, f"accepted but not sane: {exc}"))


def text_mutation(rng, text: str):
    """Damage JSON text at the byte level: (new text or bytes, verdict, description)."""
    kind = int(rng.integers(6))
    if kind == 0:
        cut = int(rng.integers(0, len(text)))
        return text[:cut], "invalid" if cut < len(text.rstrip()) else "either", f"truncated at {cut}"
    if kind == 1:
        data = bytearray(text.encode())
        i = int(rng.integers(len(data)))
        data[i] ^= 1 << int(rng.integers(8))
        return bytes(data), "either", f"bit flipped at byte {i}"
    if kind == 2:
        i = int(rng.integers(len(text)))
        junk = "".join(rng.choice(list('[]{}",:0123456789-.eE\\ ntrufals\u00e9'), int(rng.integers(1, 6))))
        return text[:i] + junk + text[i:], "either", f"{junk!r} inserted at {i}"
    if kind == 3:
        depth = int(rng.choice([50, 1000, 100000]))
        return text.replace('"video": ', '"video": ' + "[" * depth + "1" + "]" * depth, 1), "invalid", \
            f"video nested {depth} deep"
    if kind == 4:
        return b"\xff\xfe" + text.encode("utf-16-le"), "invalid", "UTF-16 text"
    return "", "invalid", "empty file"


def dumps(doc) -> str:
    """JSON as a writer might produce it, NaN and Infinity included (the reader must refuse them)."""
    return json.dumps(doc, indent=1, allow_nan=True)


def skip_unless_asked_for_slow(request) -> None:
    """The long fuzz runs only under ``-m slow`` (the plain suite, which runs slow tests too, stays fast)."""
    import pytest
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip(f"{SLOW_CASES} fuzz cases: run with -m slow")
