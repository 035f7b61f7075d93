"""The layout, read from the source with ``ast``: the import graph and the size of things.

Layers, bottom up: ``engine`` <- ``runner`` <- ``addon``; ``scenes`` and ``bench`` on top
(they may import any of them, and ``bench`` may import ``scenes``).  No module imports a
layer above its own, the module graph has no cycle, and ``engine``/``runner`` never import
Blender.  Outside ``tests``, no module is over 500 lines and no function over 80 (docstring
excluded) unless the module docstring has a line ``Layout: <reason>``.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = {"engine": 0, "runner": 1, "addon": 2, "scenes": 3, "bench": 4}
BLENDER = {"bpy", "mathutils", "bmesh", "gpu", "bpy_extras", "bl_ui", "addon_utils"}
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 500, 80


def _modules():
    out = {}
    for top in LAYERS:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _resolve(name: str, path: Path, node) -> list:
    """Repository modules an import statement names (absolute names as in the checkout)."""
    found = []
    if isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
    else:
        if node.level:
            base = _package_of(name, path).split(".")
            base = base[:len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
    for t in targets:
        if t.startswith("keypose."):
            t = t[len("keypose."):]
        while t and t not in MODULES:
            t = t.rpartition(".")[0]
        if t:
            found.append(t)
    return found


def _imports(name: str, path: Path):
    """(imported repository module, top-level external names) of one module."""
    repo, external = set(), set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            repo.update(m for m in _resolve(name, path, node) if m != name)
            if isinstance(node, ast.Import):
                external.update(a.name.split(".")[0] for a in node.names)
            elif node.level == 0 and node.module:
                external.add(node.module.split(".")[0])
    return repo, external


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> int:
    return LAYERS[name.split(".")[0]]


def test_the_graph_covers_the_packages():
    assert {"engine.refine.terms", "engine.transfer", "runner.phases", "addon.operators", "scenes.build"} <= set(GRAPH)
    assert "engine.refine.lsq" in GRAPH["engine.refine"][0] and "engine" in GRAPH["runner.providers"][0]


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_no_upward_import(name):
    up = [m for m in GRAPH[name][0] if _layer(m) > _layer(name)
          and not (name.startswith("bench") and m.startswith("scenes"))]
    assert not up, f"{name} imports {up} from a layer above"


@pytest.mark.parametrize("name", sorted(n for n in GRAPH if _layer(n) <= LAYERS["runner"]))
def test_engine_and_runner_never_import_blender(name):
    assert not GRAPH[name][1] & BLENDER, f"{name} imports {GRAPH[name][1] & BLENDER}"


def test_no_import_cycle():
    # A package's __init__ re-exporting its modules is not a cycle with them: edges from a
    # package to its own submodules are left out (Python loads those without a loop).
    edges = {n: {m for m in deps if not m.startswith(n + ".")} for n, (deps, _) in GRAPH.items()}
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                cycle = stack[stack.index(m):] + [m]
                pytest.fail(f"import cycle: {' -> '.join(cycle)}")
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(edges):
        if n not in state:
            visit(n)


def _reason(tree) -> bool:
    doc = ast.get_docstring(tree) or ""
    return any(line.strip().startswith("Layout:") for line in doc.splitlines())


def _function_lines(fn) -> int:
    lines = fn.end_lineno - fn.lineno + 1
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
            and isinstance(body[0].value.value, str):
        lines -= body[0].end_lineno - body[0].lineno + 1
    return lines


@pytest.mark.parametrize("name", sorted(MODULES))
def test_small_modules_and_functions(name):
    path = MODULES[name]
    text = path.read_text()
    tree = ast.parse(text)
    if _reason(tree):
        return
    n = len(text.splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)}: {n} lines"
    long = [f"{fn.name} ({_function_lines(fn)})" for fn in ast.walk(tree)
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) and _function_lines(fn) > MAX_FUNCTION_LINES]
    assert not long, f"{path.relative_to(ROOT)}: functions over {MAX_FUNCTION_LINES} lines: {long}"
