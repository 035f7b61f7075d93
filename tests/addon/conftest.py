"""Fixtures of the add-on tests: a factory-fresh Blender with the extension registered."""
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import keypose  # noqa: E402  (tests/conftest.py loads the repo as this package)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def kp():
    """Empty factory scene with Keypose registered; unregistered (and leak-checked) after."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    keypose.register()
    yield keypose
    keypose.unregister()
    assert not hasattr(bpy.types.Scene, "keypose")
    assert not hasattr(bpy.types.WindowManager, "keypose_job")
    assert not any(n.startswith("KEYPOSE_") for n in dir(bpy.types))


@pytest.fixture(scope="session")
def scene_dir(request):
    """A small synthetic scene: the suite's `small_scene` fixture, else one built under out/scenes."""
    try:
        found = request.getfixturevalue("small_scene")
        candidates = [Path(getattr(found, "path", found))]
    except pytest.FixtureLookupError:
        candidates = [ROOT / "out" / "scenes" / name for name in ("small", "h6_small")]
    for path in candidates:
        if (path / "COMPLETE").exists() and (path / "truth.npz").exists():
            return path
    pytest.skip(f"no synthetic scene built yet at {[str(c) for c in candidates]} (python -m scenes.build)")


@pytest.fixture
def clip(kp, scene_dir):
    """The scene's main/ frames as the MovieClip of the Keypose settings."""
    first = sorted((scene_dir / "main").glob("*.png"))[0]
    bpy.ops.keypose.load_clip(filepath=str(first))
    clip = bpy.context.scene.keypose.clip
    assert clip is not None and clip.source == 'SEQUENCE'
    # An image sequence has no frame rate of its own: a person sets the scene's to the footage's.
    with np.load(scene_dir / "truth.npz") as data:
        bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(round(float(data["fps"]))), 1.0
    return clip


@pytest.fixture(scope="session")
def truth(scene_dir):
    with np.load(scene_dir / "truth.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
