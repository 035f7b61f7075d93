"""Build the Blender extension zip(s): ``python -m addon.build_extension`` (``make extension``).

Steps
-----
1. ``pip download --only-binary :all:`` the wheels Blender does not ship (scipy,
   opencv-python-headless; never numpy, which Blender bundles and which must not be
   shadowed) for each platform, into ``./wheels``.
2. Stage the package (root ``__init__.py``, ``engine/``, ``runner/``, ``addon/`` less
   :data:`NOT_SHIPPED`, the manifest with the ``wheels`` and ``platforms`` of the platforms
   asked for and the range's ``blender_version_min/max``) in ``build/extension``.
3. Run Blender's own extension builder, the bl_pkg command-line tool that ships in the
   bpy wheel (``blender_ext.py build --split-platforms``), then ``blender_ext.py validate``
   on every zip, into ``dist/keypose-<version>-blender<first>-<platform>.zip``.

Steps 1-3 run once per Blender range: the ``# blender MIN-MAX: scipy==X`` lines of
requirements.txt (Blender before 5.0 bundles a numpy older than scipy 1.17 accepts).
The versions come from ``requirements.txt`` so the zip carries what the tests ran on.
This module does not import bpy; it finds ``blender_ext.py`` through the installed wheel's
files, so any Python that has ``bpy`` installed can run it.
"""
from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scipy", "opencv-python-headless")
NOT_SHIPPED = ("addon/build_extension.py", "addon/batch.py", "addon/demo.py", "addon/package.py",
               "runner/many.py", "runner/manifest.py")
"""Repository files that run only outside Blender (the batch, the demo, the many-videos
runners, the build tool): left out of the zip.  tests/addon/test_extension.py checks that
nothing shipped imports them."""
# pip --platform tags per Blender platform.  pip matches these tags literally (no expansion
# to older compatible ones), so each list names every tag we accept, newest first.
# opencv 4.11's macOS wheels need macOS 13 (scipy's are older), so 13.0 bounds both there.
_MAC = ("13_0", "12_0", "11_0", "10_15", "10_14", "10_13", "10_9")
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
                  "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": tuple(f"macosx_{v}_arm64" for v in _MAC[:3]) + tuple(f"macosx_{v}_universal2" for v in _MAC),
    "macos-x64": tuple(f"macosx_{v}_x86_64" for v in _MAC) + tuple(f"macosx_{v}_universal2" for v in _MAC),
}
PYTHON_VERSION = "3.11"  # Blender 4.2 .. 5.0 embed CPython 3.11.


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def pinned_versions(requirements: Path = ROOT / "requirements.txt", packages=PACKAGES) -> dict:
    """``{package: version}`` for ``packages``, from the ``name==version`` pins."""
    pins = {}
    for line in requirements.read_text().splitlines():
        m = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s#;]+)", line)
        if m:
            pins[m.group(1).lower()] = m.group(2)
    missing = [p for p in packages if p not in pins]
    if missing:
        raise BuildError(f"{requirements}: no '==' pin for {missing}")
    return {p: pins[p] for p in packages}


@dataclass(frozen=True)
class BlenderRange:
    """Blender versions ``[min, max)`` served by one zip and the wheels that zip carries."""
    min: str
    max: str
    packages: dict

    @property
    def label(self) -> str:
        """``"4.2"``: the zip's name and ``--ranges`` call a range by its first version."""
        return ".".join(self.min.split(".")[:2])


def _version_tuple(text: str) -> tuple:
    return tuple(int(x) for x in re.findall(r"\d+", text)[:3])


def blender_ranges(requirements: Path = ROOT / "requirements.txt") -> list:
    """The ``# blender MIN-MAX: scipy==X`` lines of requirements.txt as :class:`BlenderRange`
    (the other packages at their main pins), oldest first."""
    main = pinned_versions(requirements)
    out = []
    for line in requirements.read_text().splitlines():
        m = re.match(r"^#\s*blender\s+([\d.]+)\s*-\s*([\d.]+)\s*:(.*)$", line)
        if m:
            pins = {k.lower(): v for k, v in re.findall(r"([A-Za-z0-9_.\-]+)==([^\s]+)", m.group(3))}
            out.append(BlenderRange(m.group(1), m.group(2), {p: pins.get(p, main[p]) for p in PACKAGES}))
    if not out:
        raise BuildError(f"{requirements}: no '# blender MIN-MAX: ...' line")
    return sorted(out, key=lambda r: _version_tuple(r.min))


def range_for(blender_version: str, requirements: Path = ROOT / "requirements.txt") -> BlenderRange:
    """The range whose zip serves ``blender_version``."""
    v = _version_tuple(blender_version)
    for r in blender_ranges(requirements):
        if _version_tuple(r.min) <= v < _version_tuple(r.max):
            return r
    raise BuildError(f"no extension build serves Blender {blender_version}")


def blender_ext_cli() -> Path:
    """Path of bl_pkg's ``blender_ext.py`` inside the installed bpy wheel (no bpy import)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy wheel is not installed in this Python; run `make venv` first")
    base = Path(list(spec.submodule_search_locations)[0])
    hits = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        raise BuildError(f"blender_ext.py not found under {base}")
    return hits[-1]


def download_wheels(platforms, dest: Path, versions: dict, python=sys.executable) -> dict:
    """Download the pinned wheels for each platform; return ``{platform: [wheel paths]}``.

    numpy is never downloaded (``--no-deps``): scipy and OpenCV link against the numpy
    Blender ships, and a bundled numpy would take precedence over it for every add-on.
    """
    dest.mkdir(parents=True, exist_ok=True)
    found = {}
    for platform in platforms:
        if platform not in PLATFORM_TAGS:
            raise BuildError(f"unknown platform {platform!r}; choose from {sorted(PLATFORM_TAGS)}")
        cmd = [python, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary", ":all:",
               "--python-version", PYTHON_VERSION, "--implementation", "cp", "--dest", str(dest)]
        for tag in PLATFORM_TAGS[platform]:
            cmd += ["--platform", tag]
        cmd += [f"{p}=={v}" for p, v in versions.items()]
        print("downloading wheels for", platform, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"pip download for {platform} failed:\n{proc.stderr.strip()}")
        found[platform] = wheels_for(platform, dest, versions)
    return found


def _blender_platforms_of_wheel(name: str) -> set:
    """Blender platform names a wheel file serves, from its platform tag(s)."""
    tags = Path(name).stem.split("-")[-1].split(".")
    out = set()
    for tag in tags:
        if tag.startswith(("manylinux", "musllinux", "linux")) and tag.endswith("x86_64"):
            out.add("linux-x64")
        elif tag == "win_amd64":
            out.add("windows-x64")
        elif tag.startswith("macosx") and tag.endswith(("arm64", "universal2")):
            out.add("macos-arm64")
        if tag.startswith("macosx") and tag.endswith(("x86_64", "universal2", "intel")):
            out.add("macos-x64")
    return out


def wheels_for(platform: str, folder: Path, versions: dict) -> list:
    """The one wheel per pinned package in ``folder`` that serves ``platform``."""
    chosen = []
    for package, version in versions.items():
        stem = package.replace("-", "_")
        hits = sorted(p for p in folder.glob(f"{stem}-{version}-*.whl")
                      if platform in _blender_platforms_of_wheel(p.name))
        if not hits:
            raise BuildError(f"no {package}=={version} wheel for {platform} in {folder}")
        chosen.append(hits[-1])
    return chosen


def _toml_list(values) -> str:
    return "[" + ", ".join(f'"{v}"' for v in values) + "]"


def stage(platforms, wheels: dict, out: Path, blender_range: BlenderRange = None) -> Path:
    """Copy the package into ``out`` with a manifest naming exactly these platforms and wheels
    (and the Blender versions of ``blender_range``)."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    shutil.copy2(ROOT / "__init__.py", out / "__init__.py")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")
    for sub in ("engine", "runner", "addon"):
        shutil.copytree(ROOT / sub, out / sub, ignore=ignore)
    for rel in NOT_SHIPPED:
        (out / rel).unlink(missing_ok=True)
    (out / "wheels").mkdir()
    rel = []
    for path in sorted({p for ps in wheels.values() for p in ps}):
        target = out / "wheels" / path.name
        try:
            target.hardlink_to(path)  # wheels are large; avoid a copy where the filesystem allows
        except OSError:
            shutil.copy2(path, target)
        rel.append(f"./wheels/{path.name}")
    text = (ROOT / "blender_manifest.toml").read_text()
    text = _set_toml_key(text, "platforms", _toml_list(platforms))
    text = _set_toml_key(text, "wheels", _toml_list(rel))
    if blender_range is not None:
        text = _set_toml_scalar(text, "blender_version_min", blender_range.min)
        text = _set_toml_scalar(text, "blender_version_max", blender_range.max)
    (out / "blender_manifest.toml").write_text(text)
    return out


def _set_toml_key(text: str, key: str, value: str) -> str:
    """Replace the top-level ``key = [...]`` entry of the manifest text."""
    pattern = re.compile(rf"^{key}\s*=\s*\[.*?\]\s*$", re.M | re.S)
    if not pattern.search(text):
        raise BuildError(f"blender_manifest.toml has no top-level '{key} = [...]' entry to fill in")
    return pattern.sub(lambda _: f"{key} = {value}", text, count=1)


def _set_toml_scalar(text: str, key: str, value: str) -> str:
    pattern = re.compile(rf'^{key}\s*=\s*"[^"]*"\s*$', re.M)
    if not pattern.search(text):
        raise BuildError(f"blender_manifest.toml has no top-level '{key} = \"...\"' entry to fill in")
    return pattern.sub(lambda _: f'{key} = "{value}"', text, count=1)


def run_cli(cli: Path, *args) -> str:
    """Run ``blender_ext.py`` with this Python; raise BuildError with its output on failure."""
    proc = subprocess.run([sys.executable, str(cli), *args], capture_output=True, text=True)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or re.search(r"^(FATAL_)?ERROR", out, re.M):
        raise BuildError(f"blender_ext {args[0]} failed:\n{out}")
    return out


def build(platforms=tuple(PLATFORM_TAGS), wheel_dir: Path = ROOT / "wheels",
          dist: Path = ROOT / "dist", staging: Path = ROOT / "build" / "extension",
          download: bool = True, ranges=None) -> list:
    """Download, stage, build and validate; return the built zip paths.

    One zip per platform and Blender range (``ranges``: labels such as ``"4.2"``, default
    all of :func:`blender_ranges`), named ``keypose-<version>-blender<label>-<platform>.zip``.
    """
    platforms = list(platforms)
    chosen = blender_ranges()
    if ranges is not None:
        unknown = set(ranges) - {r.label for r in chosen}
        if unknown:
            raise BuildError(f"unknown Blender range(s) {sorted(unknown)}; choose from {[r.label for r in chosen]}")
        chosen = [r for r in chosen if r.label in ranges]
    cli = blender_ext_cli()
    dist.mkdir(parents=True, exist_ok=True)
    out = []
    for rng in chosen:
        if download:
            wheels = download_wheels(platforms, wheel_dir, rng.packages)
        else:
            wheels = {p: wheels_for(p, wheel_dir, rng.packages) for p in platforms}
        src = stage(platforms, wheels, staging, rng)
        tmp = staging.parent / f"{staging.name}-dist"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        print(run_cli(cli, "build", "--source-dir", str(src), "--output-dir", str(tmp), "--split-platforms"))
        zips = sorted(tmp.glob("*.zip"))
        if len(zips) != len(platforms):
            raise BuildError(f"expected {len(platforms)} zip(s), the builder wrote {[z.name for z in zips]}")
        for z in zips:
            run_cli(cli, "validate", str(z))
            stem, _, plat = z.stem.rpartition("-")
            target = dist / f"{stem}-blender{rng.label}-{plat}.zip"
            shutil.move(str(z), target)
            print(f"validated {target} (Blender {rng.min} to {rng.max}, scipy {rng.packages['scipy']}, "
                  f"{target.stat().st_size / 1e6:.1f} MB)")
            out.append(target)
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m addon.build_extension", description=__doc__.split("\n")[0])
    parser.add_argument("--platforms", default=",".join(PLATFORM_TAGS),
                        help="comma-separated Blender platforms (default: %(default)s)")
    parser.add_argument("--wheels", type=Path, default=ROOT / "wheels", help="wheel folder (default: ./wheels)")
    parser.add_argument("--dist", type=Path, default=ROOT / "dist", help="output folder (default: ./dist)")
    parser.add_argument("--staging", type=Path, default=ROOT / "build" / "extension")
    parser.add_argument("--no-download", action="store_true", help="use the wheels already in --wheels")
    parser.add_argument("--ranges", help="comma-separated Blender ranges by first version, e.g. 4.2 "
                                         "(default: every '# blender' line of requirements.txt)")
    args = parser.parse_args(argv)
    try:
        build([p.strip() for p in args.platforms.split(",") if p.strip()], args.wheels, args.dist,
              args.staging, download=not args.no_download,
              ranges=None if not args.ranges else [r.strip() for r in args.ranges.split(",")])
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
