"""Every small number that decides an outcome lives in `planner/tolerances.py`, named and
explained: no other module of the planner or the command line writes a float literal below
1e-2 in magnitude. The studies (`planner/studies/`: the benchmark's reference problems and
its reference optimisers' settings) define the benchmark and are left out."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SMALL = 1e-2


def _small_literals(path: Path, root: Path = ROOT) -> list[str]:
    return [f"{path.relative_to(root)}:{node.lineno} {node.value!r}" for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Constant) and isinstance(node.value, float) and 0 < abs(node.value) < SMALL]


def test_small_float_literals_live_in_tolerances():
    files = [p for p in sorted((ROOT / "planner").rglob("*.py")) + sorted((ROOT / "cli").rglob("*.py"))
             if p.name != "tolerances.py" and "studies" not in p.parts]
    found = [hit for p in files for hit in _small_literals(p)]
    assert not found, "name these in planner/tolerances.py:\n" + "\n".join(found)


def test_the_scan_finds_a_literal(tmp_path):
    f = tmp_path / "probe.py"
    f.write_text("x = 1e-9\ny = 0.5\nz = -2e-3\n")
    assert _small_literals(f, tmp_path) == ["probe.py:1 1e-09", "probe.py:3 0.002"]
