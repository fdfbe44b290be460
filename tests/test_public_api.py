"""The public API: `from planner import ...` is how scripts use redplan."""

from __future__ import annotations

import subprocess
import sys

import pytest

import planner


def test_every_public_name_resolves():
    for name in planner.__all__:
        assert getattr(planner, name) is not None


def test_an_unknown_name_lists_the_public_ones():
    with pytest.raises(AttributeError, match="load_problem"):
        planner.no_such_name  # noqa: B018


def test_the_readme_script_plans_and_writes(tmp_path):
    from planner import load_problem, plan, read_plan, time_plan, write_plan
    from tests.helpers import PATENT

    problem = load_problem(PATENT / "case_3_3_inertia.yaml", samples=30)
    result = plan(problem)
    out = write_plan(tmp_path / "p.h5", result, time_plan(result))
    assert read_plan(out).attrs["status"] == result.status.value


def test_importing_the_errors_loads_no_numerics():
    code = "import sys, planner.errors; print('casadi' in sys.modules, 'toppra' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
