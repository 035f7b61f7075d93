"""Many videos of a manifest (:mod:`runner.manifest`), on Dask or one after another.

::

    python -m runner.many MANIFEST [--phase all] [--workers 2 | --scheduler tcp://host:8786]
    python -m runner.many MANIFEST --sequential

Each line runs as its own batch process (``python -m addon.batch <line> --phase P`` from
the repository root; with ``--blender PATH``, ``blender -b -P addon/batch.py -- ...``), so
each has its own Blender state and one engine.  On Dask (``dask.distributed``, an optional
dependency: ``make dask``) every line is one task of a ``LocalCluster`` of ``--workers``
processes, or of the cluster at ``--scheduler``; the workers need the repository at the same
path and on their ``PYTHONPATH``.  A line that fails (a missing video: exit code 2 and its message) fails alone; the
others go on.  The exit code is 0 when every line succeeded, else the largest line's code,
and ``--summary FILE`` writes every line's outcome as JSON.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]


def command(argv: list, phase: str, python: Optional[str] = None, blender: Optional[str] = None) -> list:
    """The batch command of one manifest line's arguments and a phase."""
    if blender:
        return [blender, "-b", "--factory-startup", "-P", str(ROOT / "addon" / "batch.py"), "--",
                *argv, "--phase", phase]
    return [python or sys.executable, "-m", "addon.batch", *argv, "--phase", phase]


def _plain(entry) -> dict:
    """A manifest entry as plain data (what a Dask worker is sent: it has no ``keypose``)."""
    return {"line": entry.line, "name": entry.name, "argv": list(entry.argv), "error": entry.error}


def run_entry(entry: dict, phase: str = "all", python: Optional[str] = None, blender: Optional[str] = None) -> dict:
    """Run one line (:func:`_plain` form); its outcome (``line``, ``name``, ``code``, ``message``, ``seconds``).

    Standard library only: Dask workers run it by value.
    """
    out = {"line": entry["line"], "name": entry["name"], "argv": entry["argv"], "phase": phase}
    if entry["error"]:
        return dict(out, code=2, message=entry["error"], seconds=0.0)
    t0 = time.monotonic()
    proc = subprocess.run(command(entry["argv"], phase, python, blender), cwd=ROOT, capture_output=True, text=True)
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith(("error:", "Traceback")) or "Error" in ln]
    message = errors[-1] if proc.returncode and errors else (proc.stderr.strip().splitlines() or [""])[-1] \
        if proc.returncode else ""
    return dict(out, code=proc.returncode, message=message, seconds=time.monotonic() - t0)


def run_sequential(entries, phase: str = "all", **kw) -> list:
    return [run_entry(_plain(e), phase, **kw) for e in entries]


def run_dask(entries, phase: str = "all", client=None, workers: int = 2, **kw) -> list:
    """Every line as one task on a Dask cluster (a ``LocalCluster`` of ``workers`` when no client)."""
    import importlib
    from dask.distributed import Client, LocalCluster
    # Workers are plain interpreters with the checkout on their path, not the repository
    # loaded as ``keypose``: they are sent the task as the top-level module ``runner.many``
    # holds it (standard library only, so that copy loads no engine).
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    task = importlib.import_module("runner.many").run_entry
    own = client is None
    if own:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = client.map(task, [_plain(e) for e in entries], phase=phase, pure=False, **kw)
        return client.gather(futures)
    finally:
        if own:
            client.close()
            cluster.close()


def main(argv=None) -> int:
    from . import manifest
    from ..engine import EngineError
    p = argparse.ArgumentParser(prog="runner.many", description=__doc__.split("\n")[0])
    p.add_argument("manifest")
    p.add_argument("--phase", default="all", choices=("analyse", "reconstruct", "render", "all"))
    p.add_argument("--workers", type=int, default=2, help="Dask LocalCluster worker processes (default 2)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler instead of a LocalCluster")
    p.add_argument("--sequential", action="store_true", help="no Dask: one line after another")
    p.add_argument("--blender", help="run each line in this Blender (blender -b -P addon/batch.py)")
    p.add_argument("--summary", help="write every line's outcome to this JSON file")
    args = p.parse_args(argv)
    try:
        entries = manifest.load(args.manifest)
    except EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    if args.sequential:
        outcomes = run_sequential(entries, args.phase, blender=args.blender)
    else:
        client = None
        if args.scheduler:
            from dask.distributed import Client
            client = Client(args.scheduler)
        outcomes = run_dask(entries, args.phase, client=client, workers=args.workers, blender=args.blender)
    for o in outcomes:
        state = "ok" if o["code"] == 0 else f"exit {o['code']}: {o['message']}"
        print(f"line {o['line']} ({o['name']}): {state} ({o['seconds']:.1f} s)")
    print(f"{len(outcomes)} lines in {time.monotonic() - t0:.1f} s, "
          f"{sum(o['code'] == 0 for o in outcomes)} ok")
    if args.summary:
        from ..engine.fileio import atomic_write_json
        atomic_write_json(args.summary, {"phase": args.phase, "outcomes": outcomes,
                                         "seconds": time.monotonic() - t0})
    return max([o["code"] for o in outcomes] + [0])


if __name__ == "__main__":
    # Run with -m from the checkout: load it as the package ``keypose`` with the stdlib-only
    # loader beside the batch (taken by its path, as addon/batch.py does), then hand over.
    import importlib.util
    _spec = importlib.util.spec_from_file_location("_keypose_package", ROOT / "addon" / "package.py")
    _loader = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_loader)
    sys.exit(_loader.load("runner.many").main())
