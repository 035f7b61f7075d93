"""The same inputs give the same result.npz, bit for bit, in a fresh folder.

Before, cv2.magnitude inside the FRST (localisation) rounded by the buffer's alignment, and
runs of the same frames differed by up to 2 cm (issue 17).  One run here uses one BLAS/OpenMP
thread and the other the machine's default, so the thread count is checked not to matter.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(scene, out, threads):
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env.pop(var, None)
        if threads is not None:
            env[var] = str(threads)
    res = subprocess.run([sys.executable, "-m", "addon.batch", "--video", str(scene / "main"), "--out", str(out),
                          "--simulate-annotator", str(scene / "truth.npz"), "--frames", "0:50", "--no-render"],
                         cwd=ROOT, capture_output=True, text=True, timeout=900, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    with np.load(out / "result.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.slow
def test_two_fresh_runs_give_bit_identical_results(small_scene, tmp_path):
    first = _run(small_scene, tmp_path / "one", threads=1)
    second = _run(small_scene, tmp_path / "two", threads=None)
    assert sorted(first) == sorted(second)
    differ = [k for k in first if first[k].dtype != second[k].dtype or first[k].shape != second[k].shape
              or first[k].tobytes() != second[k].tobytes()]     # bytes: NaN compares equal to NaN
    assert differ == [], {k: float(np.nanmax(np.abs(first[k].astype(float) - second[k].astype(float))))
                          for k in differ if first[k].dtype.kind in "fiu" and first[k].shape == second[k].shape}
