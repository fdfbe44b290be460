"""The task layer: path kinds (a registry matching the schema) and the expression interpreter."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InputError
from planner.task.expressions import Expression
from planner.task.paths import PATH_KINDS, sample_path
from planner.task.schema import PATH_KINDS as SCHEMA_KINDS


def test_every_schema_path_kind_is_registered():
    assert set(PATH_KINDS) == set(SCHEMA_KINDS)


def _sample(path: dict, coordinates=("x", "y"), samples=5) -> np.ndarray:
    out = sample_path(path, coordinates=list(coordinates), orientation="none", samples=samples, time=(0.0, 2.0),
                      angle_scale=1.0, held_rotation=None, held_direction=None)
    return out.positions


def test_kinds_sample_their_closed_forms():
    t = np.linspace(0, 2, 5)
    np.testing.assert_allclose(_sample({"expression": {"x": "1 + t", "y": "sin(t)"}}),
                               np.column_stack([1 + t, np.sin(t)]))
    np.testing.assert_allclose(_sample({"line": {"start": [0, 1], "end": [2, 3]}}), np.column_stack([t, 1 + t]))
    c = _sample({"circle": {"center": [1, 0], "radius": 2, "turns": 1}})
    np.testing.assert_allclose(np.hypot(c[:, 0] - 1, c[:, 1]), 2.0)
    w = _sample({"waypoints": [{"t": 0, "position": [0, 0]}, {"t": 2, "position": [4, 2]}]})
    np.testing.assert_allclose(w, np.column_stack([2 * t, t]))


def test_two_kinds_at_once_name_the_valid_kinds():
    with pytest.raises(InputError, match="waypoints"):
        _sample({"line": {"start": [0, 1], "end": [2, 3]}, "point": [0, 1]})


def test_the_interpreter_is_iterative():
    """A 2,000-term sum (far deeper than Python's recursion limit) evaluates."""
    e = Expression("+".join(["t"] * 2000), field="x")
    np.testing.assert_allclose(e(np.array([0.5, 1.0])), [1000.0, 2000.0])
    np.testing.assert_allclose(Expression("atan2(t, 1) - (-t)**2 + 2**-1", field="x")(np.array([0.5])),
                               [np.arctan2(0.5, 1) - 0.25 + 0.5])


@pytest.mark.parametrize("text", ["__import__('os')", "t.real", "[t]", "open('x')", "lambda: 1", "9" * 400])
def test_the_interpreter_rejects_everything_else(text):
    with pytest.raises(InputError) as info:
        Expression(text, field="path.expression.x")
    assert info.value.field == "path.expression.x"
