"""Disk errors are errors: a full or read-only output folder ends in exit 2 naming the path.

The full-disk cases mount a small tmpfs (root only; skipped otherwise): the run must stop with
a message (never SIGBUS from a memory map over a sparse file, never a traceback) and leave no
temporary, scratch or partial matrix files behind.
"""
import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine import fileio

ROOT = Path(__file__).resolve().parents[2]
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(size, ro=False) -> Path``: a small tmpfs mounted for the test, unmounted after."""
    mounted = []

    def mount(size: str, ro: bool = False) -> Path:
        point = tmp_path / f"mnt{len(mounted)}"
        point.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(point)], capture_output=True)
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode(errors='replace').strip()}")
        mounted.append(point)
        return point

    if not IS_ROOT:
        pytest.skip("mounting a small tmpfs needs root")
    yield mount
    for point in mounted:
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def _batch(*argv, timeout=900):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "addon.batch", *[str(a) for a in argv]], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


def _litter(folder: Path) -> list:
    """Temporary files, scratch sums and matrices without their features index."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    litter = [p for p in files if p.name.endswith(".tmp") or p.name.startswith("scratch-")]
    indexed = {p.name[len("features-"):-len(".json")] for p in files if p.name.startswith("features-")
               and p.suffix == ".json"}
    litter += [p for p in files if p.name.startswith("matrix-") and "-D" not in p.name
               and p.name.split("-")[1] not in indexed]
    return litter


@pytest.mark.parametrize("size", ["300k", "1500k"])
def test_a_full_disk_ends_in_exit_2_with_a_message_and_no_litter(small_scene, tmpfs, size):
    # 300k: the free-space check refuses the matrices (their size is known before writing: C of
    # both parts, 8 bytes per N^2, 115 KB at 120 frames, + 1% + 256 KB);
    # 1500k: the matrices fit, a later write (pictures, result, report) meets the full disk.
    out = tmpfs(size) / "run"
    res = _batch("--video", small_scene / "main", "--out", out, "--simulate-annotator",
                 small_scene / "truth.npz", "--no-render")
    assert res.returncode == 2, (res.returncode, res.stderr[-3000:])
    assert "Traceback" not in res.stderr
    error = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert error and str(out) in error[-1] and ("disk is full" in error[-1] or "free" in error[-1]), res.stderr[-2000:]
    assert _litter(out) == []


def test_a_read_only_output_folder_ends_in_exit_2_naming_it(small_scene, tmp_path):
    if IS_ROOT:  # root writes through permissions: a read-only mount is what refuses it
        point = tmp_path / "ro"
        point.mkdir()
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(point)], capture_output=True)
        if res.returncode != 0:
            pytest.skip("cannot mount a read-only tmpfs here")
    else:
        point = tmp_path / "ro"
        point.mkdir()
        point.chmod(0o555)
    try:
        out = point / "run"
        res = _batch("--video", small_scene / "main", "--out", out, "--simulate-annotator",
                     small_scene / "truth.npz", "--no-render")
        assert res.returncode == 2, (res.returncode, res.stderr[-3000:])
        assert "Traceback" not in res.stderr and str(out) in res.stderr
        assert "read-only" in res.stderr or "permission denied" in res.stderr
    finally:
        if IS_ROOT:
            subprocess.run(["umount", "-l", str(point)], capture_output=True)
        else:
            point.chmod(0o755)


def test_memory_maps_are_allocated_before_they_are_written(tmpfs):
    # Sparse, this map would be created fine and kill the process by SIGBUS when written.
    folder = tmpfs("256k")
    with pytest.raises(fileio.DiskError, match=r"matrix\.npy: cannot allocate a memory-mapped matrix: the disk is full"):
        fileio.open_memmap_allocated(folder / "matrix.npy", np.float32, (1000, 1000))
    assert list(folder.iterdir()) == []
    mm = fileio.open_memmap_allocated(folder / "small.npy", np.float32, (100, 100))
    mm[:] = 1.0
    mm.flush()
    assert np.load(folder / "small.npy").sum() == 10000


def test_atomic_writes_on_a_full_disk_leave_the_old_file_and_no_temporary(tmpfs):
    folder = tmpfs("128k")
    fileio.atomic_write_bytes(folder / "a.bin", b"old")
    with pytest.raises(EngineError, match=r"a\.bin: cannot write: the disk is full") as info:
        fileio.atomic_savez(folder / "a.bin", x=np.random.default_rng(0).random(100_000))
    assert isinstance(info.value, OSError) and info.value.errno == errno.ENOSPC
    assert (folder / "a.bin").read_bytes() == b"old" and sorted(p.name for p in folder.iterdir()) == ["a.bin"]
    with pytest.raises(fileio.DiskError, match="need .* only .* free"):
        fileio.ensure_free(folder, 10 << 20, "the distance matrices of 500 frames")


def test_stale_temporary_files_go_and_live_ones_stay(tmp_path):
    dead = tmp_path / ".result.npz.abc123.tmp"
    dead.write_bytes(b"half")
    live = tmp_path / ".annotations.json.def456.tmp"
    live.write_bytes(b"writing")
    other = tmp_path / "notes.tmp"            # not one of ours (no leading dot)
    other.write_text("x")
    fd = fileio._lock(live)                    # a live writer holds its lock
    try:
        gone = fileio.remove_stale_temps(tmp_path)
    finally:
        if fd is not None:
            os.close(fd)
    assert gone == [dead] and live.exists() and other.exists() and not dead.exists()


def test_a_backup_is_complete_or_absent(tmp_path):
    path = tmp_path / "ann.json"
    path.write_bytes(b"x" * 300_000)
    dest = fileio.backup(path)
    assert dest.read_bytes() == path.read_bytes() and dest.name.endswith(".bak")
    again = fileio.backup(path)                 # same second: its own name
    assert again != dest and again.read_bytes() == path.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["ann.json", dest.name, again.name])


def test_an_interrupted_backup_leaves_no_bak_and_a_killed_writer_no_litter(tmp_path, monkeypatch):
    path = tmp_path / "ann.json"
    path.write_bytes(b"y" * 100_000)

    def half_then_stop(src, fh):
        fh.write(src.read_bytes()[:1000])
        raise KeyboardInterrupt  # Ctrl+C in the middle of the copy

    monkeypatch.setattr(fileio, "_copy_into", half_then_stop)
    with pytest.raises(KeyboardInterrupt):
        fileio.backup(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ann.json"]
    # SIGKILL runs no clean-up: the writer's temporary stays, locked while it lives, and goes
    # with the next run once the writer is dead.
    code = ("import sys, time; sys.path.insert(0, %r)\n"
            "from addon import package; package.load()\n"
            "from keypose.engine import fileio\n"
            "def slow(fh):\n"
            "    fh.write(b'partial'); fh.flush(); print('writing', flush=True); time.sleep(60)\n"
            "fileio._atomic(fileio.Path(%r), slow)\n") % (str(ROOT), str(tmp_path / "result.npz"))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
        temps = [p for p in tmp_path.iterdir() if p.name.startswith(".result.npz.") and p.name.endswith(".tmp")]
        assert len(temps) == 1
        assert fileio.remove_stale_temps(tmp_path) == [] and temps[0].exists()    # alive: kept
        proc.kill()
        proc.wait(timeout=30)
        assert fileio.remove_stale_temps(tmp_path) == temps and not temps[0].exists()
    finally:
        proc.kill()
        proc.stdout.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ann.json"]
