"""The engine never imports Blender; the layout the design card fixes exists."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {"bpy", "mathutils", "bmesh", "gpu", "bpy_extras"}


@pytest.mark.parametrize("path", sorted((ROOT / "engine").rglob("*.py")), ids=lambda p: p.name)
def test_engine_module_imports_no_blender(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
            assert not (node.level >= 2 and (node.module or "").startswith("addon")), path
        for name in names:
            assert name.split(".")[0] not in FORBIDDEN, f"{path} imports {name}"


def test_top_level_layout():
    for name in ("blender_manifest.toml", "README.md", "addon", "engine", "tests", "scenes"):
        assert (ROOT / name).exists(), name
