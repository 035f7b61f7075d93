"""The extension zip ships only what runs inside Blender, and that is self-contained:
no shipped module imports a module that addon/build_extension.py leaves out, or the
repository's scenes/, bench/, tests/ (bpy-free: the sources are parsed, not imported)."""
import ast
from pathlib import Path

import pytest

from keypose.addon import build_extension

ROOT = Path(__file__).resolve().parents[2]
SHIPPED_PACKAGES = ("engine", "runner", "addon")
"""What addon/build_extension.py stages (less NOT_SHIPPED)."""


def shipped_modules():
    out = []
    for sub in SHIPPED_PACKAGES:
        for path in sorted((ROOT / sub).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel not in build_extension.NOT_SHIPPED and "__pycache__" not in rel:
                out.append(rel)
    return out


def imported(path: Path):
    """Repository modules ``path`` imports, as paths relative to the root (relative imports)."""
    tree = ast.parse(path.read_text())
    package = path.relative_to(ROOT).parent
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package
            for _ in range(node.level - 1):
                base = base.parent
            mod = base / Path(*node.module.split(".")) if node.module else base
            names = [mod / a.name for a in node.names] if node.module is None else [mod]
            if node.module:                      # "from .x import y": y may be a module too
                names += [mod / a.name for a in node.names]
            yield from names
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for m in mods:
                if m.split(".")[0] in ("scenes", "bench", "tests") + SHIPPED_PACKAGES:
                    yield Path(*m.split("."))


@pytest.mark.parametrize("rel", shipped_modules())
def test_shipped_module_imports_only_shipped_modules(rel):
    for mod in imported(ROOT / rel):
        candidates = [mod.with_suffix(".py"), mod / "__init__.py"]
        existing = [c for c in candidates if (ROOT / c).exists()]
        if not existing:
            continue                             # a name inside a module, not a module
        for c in existing:
            assert c.as_posix() not in build_extension.NOT_SHIPPED, f"{rel} imports {c} (not in the zip)"
            assert c.parts[0] in SHIPPED_PACKAGES, f"{rel} imports {c} (not in the zip)"


def test_not_shipped_matches_the_manifest_exclusions():
    text = (ROOT / "blender_manifest.toml").read_text()
    for rel in build_extension.NOT_SHIPPED:
        assert f'"/{rel}"' in text, rel
