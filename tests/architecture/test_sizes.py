"""Small pieces: no function of the planner or the command line over 60 lines, no class over
250, no module over 600."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LIMITS = {"function": 60, "class": 250, "module": 600}


def _oversized(path: Path) -> list[str]:
    text = path.read_text()
    rel = path.relative_to(ROOT)
    out = [f"{rel}: module of {n} lines" for n in [len(text.splitlines())] if n > LIMITS["module"]]
    for node in ast.walk(ast.parse(text)):
        kind = ("function" if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
                else "class" if isinstance(node, ast.ClassDef) else None)
        if kind is not None and (n := node.end_lineno - node.lineno + 1) > LIMITS[kind]:  # type: ignore[operator]
            out.append(f"{rel}:{node.lineno}: {kind} {node.name} of {n} lines")
    return out


def test_functions_classes_and_modules_are_small():
    files = sorted((ROOT / "planner").rglob("*.py")) + sorted((ROOT / "cli").rglob("*.py"))
    found = [v for p in files for v in _oversized(p)]
    assert not found, "\n".join(found)
