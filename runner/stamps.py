"""What each phase last did in an output folder, so an unchanged re-run skips it.

``phases.json`` in the output folder maps a phase to the key of its inputs, written (atomically)
only after the phase's outputs are.  A phase whose key matches and whose outputs exist is not
run again; a run killed part-way left no new key, so running it again redoes that phase (the
analysis cache keeps what the analysis had finished).  The key hashes the phase's options, the
bytes of the files it reads and the source of the code that computes it.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..engine.fileio import atomic_write_json

STAMP_FILE = "phases.json"
_ROOT = Path(__file__).resolve().parents[1]


def _file_digest(path) -> str:
    path = Path(path)
    if path.is_dir():
        h = hashlib.sha1()
        for f in sorted(p for p in path.iterdir() if p.is_file()):
            st = f.stat()
            h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns}".encode())
        return h.hexdigest()
    if not path.exists():
        return "missing"
    return hashlib.sha1(path.read_bytes()).hexdigest()


def code_digest(*packages: str) -> str:
    """Hash of every ``.py`` file of the given top-level packages (``engine``, ``runner``, ``addon``)."""
    h = hashlib.sha1()
    for package in packages:
        for f in sorted((_ROOT / package).rglob("*.py")):
            h.update(f.relative_to(_ROOT).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def key(options: dict, files=(), code=("engine", "runner")) -> str:
    """The key of a phase: its options (JSON-able), the files it reads, its code."""
    doc = {"options": options, "files": {str(f): _file_digest(f) for f in files if f is not None},
           "code": code_digest(*code)}
    return hashlib.sha1(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _read(out: Path) -> dict:
    try:
        doc = json.loads((Path(out) / STAMP_FILE).read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError):
        return {}


def has(out: Path, phase: str) -> bool:
    """Whether ``phase`` has a key in the folder at all (cheap: no hashing)."""
    return phase in _read(out)


def is_done(out: Path, phase: str, phase_key: str, outputs=()) -> bool:
    """True when ``phase`` last ran with ``phase_key`` and every one of ``outputs`` exists."""
    return _read(out).get(phase) == phase_key and all((Path(out) / o).exists() for o in outputs)


def mark_done(out: Path, phase: str, phase_key: str) -> None:
    doc = _read(out)
    doc[phase] = phase_key
    atomic_write_json(Path(out) / STAMP_FILE, doc)


def forget(out: Path, *phases: str) -> None:
    """Drop the keys of ``phases`` (their outputs are about to change)."""
    doc = _read(out)
    if any(p in doc for p in phases):
        for p in phases:
            doc.pop(p, None)
        atomic_write_json(Path(out) / STAMP_FILE, doc)
