"""One engine per process: every entry imports ``keypose.engine``, and a second copy is refused."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_and_scenes_share_the_tests_engine():
    import keypose.engine
    from bench import common
    from scenes import bvh_map  # noqa: F401  (plain-Python part of the scenes)
    assert common.EngineError is keypose.engine.EngineError
    assert "engine" not in sys.modules


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_a_second_copy_of_the_engine_is_refused():
    r = _python("from addon import package; package.load(); import keypose.engine; import engine")
    assert r.returncode != 0 and "ImportError" in r.stderr and "already imported as 'keypose.engine'" in r.stderr
    r = _python("import engine; from addon import package; package.load(); import keypose.engine")
    assert r.returncode != 0 and "already imported as 'engine'" in r.stderr


def test_an_engine_alone_still_runs_as_a_module():
    r = subprocess.run([sys.executable, "-m", "engine.evaluate", "--help"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def test_the_batch_and_bench_entries_load_one_engine():
    code = ("import sys; import bench.run, bench.transfer, bench.reconstruct; import keypose.addon.batch; "
            "print(sorted(n for n in sys.modules if n == 'engine' or n.endswith('.engine')))")
    r = _python(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['keypose.engine']"
