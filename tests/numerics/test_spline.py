"""The timing's natural cubic spline is scipy's, and timing a plan imports neither scipy's splines nor pyplot."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner.numerics.spline import natural_cubic_spline


@pytest.mark.parametrize("N", [2, 3, 4, 9, 300])
def test_values_and_derivatives_equal_scipys_natural_spline(N):
    rng = np.random.default_rng(N)
    x = np.cumsum(rng.uniform(0.05, 1.0, N))
    y = rng.normal(size=(N, 4))
    ours, ref = natural_cubic_spline(x, y), CubicSpline(x, y, bc_type="natural")
    xi = np.concatenate([x, rng.uniform(x[0] - 0.2, x[-1] + 0.2, 200)])  # knots, inside and beyond
    for order in range(3):
        scale = max(1.0, float(np.abs(ref(xi, order)).max()))
        np.testing.assert_allclose(ours(xi, order), ref(xi, order), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(ours(float(x[1]), 1), ref(float(x[1]), 1), atol=1e-12)
    assert ours(float(x[0])).shape == (4,)


def test_the_end_conditions_are_natural_and_a_line_stays_a_line():
    x = np.linspace(0.0, 2.0, 7)
    s = natural_cubic_spline(x, np.sin(x))
    np.testing.assert_allclose(s(x[[0, -1]], 2), 0.0, atol=1e-14)
    line = natural_cubic_spline(x, np.column_stack([2 * x + 1, -x]))
    np.testing.assert_allclose(line(np.array([0.3, 1.7]), 1), [[2.0, -1.0]] * 2, atol=1e-13)


def test_bad_knots_are_refused():
    with pytest.raises(ValueError, match="increasing"):
        natural_cubic_spline(np.array([0.0, 1.0, 1.0]), np.zeros(3))


def test_timing_a_plan_leaves_scipy_splines_and_pyplot_unimported():
    """Nor does the command line's `plan` import them (the library's whole API and every command)."""
    code = ("import sys, cli.main, planner.api; from planner import load_problem, plan, time_plan\n"
            "from tests.helpers import PATENT\n"
            "t = time_plan(plan(load_problem(PATENT / 'case_3_2_gravity.yaml', samples=30)))\n"
            "print(t.duration > 0, *(m in sys.modules for m in ('scipy.interpolate', 'matplotlib', "
            "'matplotlib.pyplot', 'scipy.sparse')))\n"
            "import matplotlib.pyplot, scipy.interpolate, scipy.sparse  # the real modules, later\n"
            "print(hasattr(matplotlib.pyplot, 'figure'), scipy.interpolate.CubicSpline.__module__, "
            "scipy.sparse.csc_matrix.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "False", "False", "False", "False", "True", "scipy.interpolate._cubic", "csc_matrix"]


def test_a_stand_in_used_during_the_import_window_gives_the_real_module(monkeypatch):
    """Another thread may use a stand-in while toppra is being imported: it gets the real module."""
    import json

    from planner.timing.toppra_import import _ModuleOnFirstUse

    stand_in = _ModuleOnFirstUse("json")
    monkeypatch.setitem(sys.modules, "json", stand_in)
    assert stand_in.dumps([1, 2]) == json.dumps([1, 2])
    assert not isinstance(sys.modules["json"], _ModuleOnFirstUse) and sys.modules["json"].__file__ == json.__file__
