"""A manifest of many videos: one line per video, the batch's options for it.

::

    # video and output folder first or anywhere; '#' starts a comment
    --video clips/rally.mp4 --out runs/rally --annotations ann/rally.json --fps 25
    --video "clips/final set.mp4" --out runs/final --frames 0:1500 --solver lsq

Arguments are separated by blanks; one with a blank in it is written in double quotes.
Relative paths (``--video``, ``--out``, ``--annotations``, ``--reference-camera``,
``--reference-video``, ``--simulate-annotator``) are relative to the manifest's folder.
``--phase`` is not written here: the runner adds it (:mod:`runner.many`, the Flamenco job
type in ``flamenco/``).
"""
from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ..engine import EngineError

PATH_OPTIONS = ("--video", "--out", "--annotations", "--reference-camera", "--reference-video",
                "--simulate-annotator")


@dataclass
class Entry:
    """One manifest line: its number (1-based), the batch arguments, or why it cannot run."""
    line: int
    argv: list
    error: Optional[str] = None

    @property
    def name(self) -> str:
        """A short name for logs and task names: the output folder's name."""
        return Path(self.option("--out") or f"line-{self.line}").name

    def option(self, flag: str) -> Optional[str]:
        return self.argv[self.argv.index(flag) + 1] if flag in self.argv[:-1] else None


def parse_line(text: str, line: int, base: Path) -> Optional[Entry]:
    """The entry of one line (None for a blank or comment line); never raises."""
    try:
        argv = shlex.split(text, comments=True)
    except ValueError as exc:
        return Entry(line, [], f"line {line}: cannot split the options ({exc})")
    if not argv:
        return None
    for i, arg in enumerate(argv[:-1]):
        if arg in PATH_OPTIONS and not Path(argv[i + 1]).is_absolute():
            argv[i + 1] = str(base / argv[i + 1])
    missing = [f for f in ("--video", "--out") if f not in argv[:-1]]
    if missing:
        return Entry(line, argv, f"line {line}: needs {' and '.join(missing)}")
    if "--phase" in argv:
        return Entry(line, argv, f"line {line}: --phase is chosen by the runner, not per line")
    return Entry(line, argv)


def load(path) -> list:
    """Every entry of the manifest at ``path`` (bad lines carry their ``error``).

    Raises
    ------
    EngineError
        When the manifest itself cannot be read.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise EngineError(f"{path}: cannot read the manifest ({exc})") from None
    entries = [parse_line(t, i + 1, path.resolve().parent) for i, t in enumerate(text.splitlines())]
    return [e for e in entries if e is not None]
