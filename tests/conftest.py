"""Load the repository as the package ``keypose``, the way Blender loads the extension.

Engine tests then ``from keypose.engine import ...`` with no bpy; add-on tests import bpy.
Scenes built once per session are shared through the ``scene_*`` fixtures.
"""
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# scenes/ and bench/ are not part of the extension; they import the engine absolutely.
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from addon import package  # noqa: E402

package.load()


# ---------------------------------------------------------------- synthetic scenes
# Scenes are built by ``python -m scenes.build`` in a subprocess (bpy state in this
# process belongs to the add-on tests) and cached under ~/.cache/keypose/scenes/<key>,
# the key hashing the build arguments and every source file the build reads, so an
# unchanged re-run is instant and any change to scenes/ rebuilds.
import hashlib as _hashlib
import subprocess as _subprocess

import pytest as _pytest

SCENE_CACHE = Path.home() / ".cache" / "keypose" / "scenes"
SCENE_BVH = ROOT / "scenes" / "motion" / "cmu_002_07.bvh"
SMALL_SCENE_ARGS = ("--bvh", "scenes/motion/cmu_002_07.bvh", "--frames", "0:120", "--size", "320x180",
                    "--camera", "broadcast")


def _scene_key(args) -> str:
    h = _hashlib.sha1("\0".join(args).encode())
    sources = sorted((ROOT / "scenes").rglob("*.py")) + sorted((ROOT / "scenes" / "motion").glob("*.bvh"))
    sources += [ROOT / "engine" / n for n in ("__init__.py", "skeleton.py", "fileio.py", "progress.py")]
    for f in sources:
        h.update(f.relative_to(ROOT).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def build_scene_cached(*args) -> Path:
    """Build (or reuse) the scene ``python -m scenes.build <args> --out <cache dir>``."""
    if importlib.util.find_spec("bpy") is None:     # find, don't import: no bpy state here
        _pytest.skip("needs the bpy wheel")
    import fcntl
    args = tuple(str(a) for a in args)
    out = SCENE_CACHE / _scene_key(args)
    out.parent.mkdir(parents=True, exist_ok=True)
    # one builder per scene: concurrent test sessions wait for it instead of racing
    with open(out.parent / f"{out.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "COMPLETE").exists():
            proc = _subprocess.run([sys.executable, "-m", "scenes.build", *args, "--out", str(out)],
                                   cwd=ROOT, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"scene build failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return out


@_pytest.fixture(scope="session")
def small_scene() -> Path:
    """Folder of a 120-frame 320x180 scene of the bundled cmu_002_07 clip, broadcast camera
    (main/, reference/, truth.npz, scene.json, COMPLETE)."""
    return build_scene_cached(*SMALL_SCENE_ARGS)


@_pytest.fixture(scope="session")
def scene_factory():
    """``scene_factory(*build_args) -> Path``: any scene, cached like ``small_scene``."""
    return build_scene_cached
