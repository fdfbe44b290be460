"""The package is one layered house: each layer imports only the layers below it, and
no module imports itself back through others. Every import counts, also the ones
inside function bodies (which hide cycles from the interpreter, not from this test)."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# bottom to top; a module may import its own layer's modules and every layer below
LAYERS = [
    ("planner.errors", "planner.tolerances"),
    ("planner.numerics",),
    ("planner.model",),
    ("planner.criteria",),
    ("planner.task",),
    ("planner.solve",),
    ("planner.diagnostics",),
    ("planner.planning",),
    ("planner.timing",),
    ("planner.io",),
    ("planner.api", "planner.program_api"),
    ("planner.batch",),
    ("planner.studies",),
    ("planner", "cli"),  # the public API (planner/__init__.py) and the command line
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _layer(module: str) -> int:
    best, rank = -1, -1
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), i
    assert rank >= 0, f"{module} belongs to no layer: add it to LAYERS"
    return rank


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported planner/cli module, line) for every import in the file; `from a import b`
    counts as importing a.b where that is a module, else as importing a."""
    mods = _modules()
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.append((sub if sub in mods else node.module, node.lineno))
    return [(m, ln) for m, ln in out if m.split(".")[0] in ("planner", "cli")]


@functools.cache
def _modules() -> dict[str, Path]:
    files = list((ROOT / "planner").rglob("*.py")) + list((ROOT / "cli").rglob("*.py"))
    return {_module_name(p): p for p in files}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        for imp, _ in _imports(path):
            if imp in mods and imp != m:
                graph[m].add(imp)
    return graph


def _upward(module: str, path: Path) -> list[str]:
    """The imports of `module` (source at `path`) that reach a layer above its own."""
    mods = _modules()
    return [f"{path.name}:{line} {module} (layer {_layer(module)}) imports {imp} (layer {_layer(imp)})"
            for imp, line in _imports(path) if imp in mods and _layer(imp) > _layer(module)]


def test_no_module_imports_a_layer_above_its_own():
    bad = [v for m, path in _modules().items() if m != "planner" for v in _upward(m, path)]
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if n == "planner" or n.endswith("__init__"):
                continue
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state and m != "planner":
            visit(m)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_layer_table_names_every_package():
    for m in _modules():
        _layer(m)


def test_the_layer_test_finds_an_upward_import_inside_a_function(tmp_path):
    fake = tmp_path / "sources.py"
    fake.write_text("def f():\n    from planner.planning import plan\n    return plan\n")
    (found,) = _upward("planner.model.sources", fake)
    assert "planner.planning" in found and ":2 " in found
