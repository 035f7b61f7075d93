"""The extension zip: built with Blender's own builder, validated, installed and enabled."""
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("bpy")

from keypose.addon import build_extension  # noqa: E402

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("extension")
    newest = build_extension.blender_ranges()[-1]            # the range of the bpy wheel under test
    try:
        build_extension.wheels_for("linux-x64", ROOT / "wheels", newest.packages)
        download = False                                  # already there: no network needed
    except build_extension.BuildError:
        download = True
    zips = build_extension.build(["linux-x64"], ROOT / "wheels", tmp / "dist", tmp / "stage", download=download,
                                 ranges=[newest.label])
    return tmp, zips


def test_zip_holds_the_package_and_linux_wheels_only(built):
    _, zips = built
    label = build_extension.blender_ranges()[-1].label
    assert [z.name for z in zips] == [f"keypose-0.1.0-blender{label}-linux_x64.zip"]
    names = zipfile.ZipFile(zips[0]).namelist()
    assert "__init__.py" in names and "blender_manifest.toml" in names
    assert "engine/skeleton.py" in names and "addon/operators.py" in names and "addon/exports.py" in names
    assert "runner/phases.py" in names and "runner/providers.py" in names
    assert "engine/data/pose_prior.npz" in names      # the MAP lift's prior works inside Blender
    wheels = [n for n in names if n.endswith(".whl")]
    assert len(wheels) == 2 and all("manylinux" in w for w in wheels)
    assert not any("numpy" in n for n in wheels)
    for left_out in ("tests/", "scenes/", "bench/", "out/", *build_extension.NOT_SHIPPED):
        assert not any(n.startswith(left_out) for n in names), left_out
    manifest = zipfile.ZipFile(zips[0]).read("blender_manifest.toml").decode()
    assert 'platforms = ["linux-x64"]' in manifest
    rng = build_extension.blender_ranges()[-1]
    assert f'blender_version_min = "{rng.min}"' in manifest and f'blender_version_max = "{rng.max}"' in manifest


def test_installs_enables_and_runs_in_a_headless_blender(built):
    tmp, zips = built
    home = tmp / "home"
    repo = tmp / "repo"
    home.mkdir()
    repo.mkdir()
    # A separate user folder: the run never touches the real Blender configuration.
    env = dict(os.environ, HOME=str(home), BLENDER_USER_RESOURCES=str(home / "resources"))
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("install_extension.py")), "--",
                           str(zips[0]), str(repo)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "KEYPOSE_EXTENSION_OK" in proc.stdout
    assert (repo / "keypose" / "blender_manifest.toml").exists()
    site = list((home / "resources" / "extensions" / ".local").glob("lib/python3*/site-packages"))
    assert site and (site[0] / "scipy").is_dir() and (site[0] / "cv2").is_dir()   # the wheels were installed
