"""The output folder: which run owns it, what a run writes there, clearing it on --overwrite."""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Optional

from ..engine.fileio import atomic_write_json
from .settings import EXIT_BAD_INPUT, EXIT_OUTPUT_BUSY, BatchError, Settings

RUN_FILE = "run.json"
RUN_FORMAT = "keypose-batch-run"
# Everything a run writes into its folder; --overwrite removes exactly these (never the
# annotation file, wherever it is).
OUTPUT_FILES = ("result.npz", "scene.blend", "scene.blend1", "motion.bvh", "report.html", "metrics.json",
                "keyframes.png", "annotations.todo.json", "setup_proposal.json", "setup_proposal.png", RUN_FILE,
                "phases.json")
OUTPUT_DIRS = ("verify", "cache")

def check_output_folder(settings: Settings) -> bool:
    """Refuse a folder holding another run's results unless ``overwrite``.

    A folder whose ``run.json`` names the same video and frame range is the same run
    (phase two after phase one, or a rerun) and is reused.  Results with no ``run.json``
    cannot be attributed, so they count as another run's.

    Returns
    -------
    bool
        True when the folder holds another run's results that ``overwrite`` allows to clear
        (:func:`clear_outputs`, called once every input has been checked).

    Raises
    ------
    BatchError
        Code 4 naming the other run, or 2 when ``out`` is a file.
    """
    out = settings.out
    if out.exists() and not out.is_dir():
        raise BatchError(EXIT_BAD_INPUT, f"--out {out}: is a file, not a folder")
    if not out.exists():
        return False
    run_file = out / RUN_FILE
    other = None
    if run_file.exists():
        try:
            doc = json.loads(run_file.read_text())
            if doc.get("format") != RUN_FORMAT:
                raise ValueError("not a run file")
            if doc.get("identity") != settings.identity():
                other = f"a run on {doc['identity'].get('video')} frames {doc['identity'].get('frames')}"
        except (OSError, ValueError, KeyError, AttributeError):
            other = f"an unreadable {RUN_FILE}"
    else:
        present = [n for n in OUTPUT_FILES if (out / n).exists()] + [n for n in OUTPUT_DIRS if (out / n).exists()]
        if present:
            other = f"results of an unknown run ({', '.join(present)})"
    if other is None:
        return False
    if not settings.overwrite:
        raise BatchError(EXIT_OUTPUT_BUSY, f"--out {out}: the folder holds {other}; choose another folder "
                                           f"or pass --overwrite (annotation files are never deleted)")
    return True


def clear_outputs(out: Path, keep: Optional[Path] = None) -> list:
    """Delete the files and folders a run writes (:data:`OUTPUT_FILES`, :data:`OUTPUT_DIRS`).

    ``keep`` (the annotation file) survives even if it lies among them.  Returns what was removed.
    """
    keep = None if keep is None else Path(keep).resolve()
    removed = []
    for name in OUTPUT_FILES:
        p = out / name
        if p.is_file() and p.resolve() != keep:
            p.unlink()
            removed.append(p)
    for name in OUTPUT_DIRS:
        p = out / name
        if p.is_dir():
            if keep is not None and p.resolve() in keep.parents:
                continue
            shutil.rmtree(p)
            removed.append(p)
    return removed


def write_run_file(settings: Settings, phase: str, **extra) -> None:
    atomic_write_json(settings.out / RUN_FILE, {"format": RUN_FORMAT, "version": 1,
                                                "identity": settings.identity(), "phase": phase,
                                                "written": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})

