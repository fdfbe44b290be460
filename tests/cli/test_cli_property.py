"""Property: random task files, valid or not, never end in a traceback or an internal error."""

from __future__ import annotations

import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cli.main import cli
from planner.criteria import CATALOGUE

num = st.floats(min_value=-3, max_value=3, allow_nan=False, allow_infinity=False)
vec = st.lists(num, min_size=0, max_size=4)
junk = st.one_of(st.none(), st.text(max_size=5), num, st.lists(num, max_size=3), st.booleans())


@st.composite
def task_dicts(draw):
    n = draw(st.sampled_from([3, 4]))
    coords = draw(st.sampled_from([["x", "y"], ["x"], ["y"], ["x", "y", "phi"], ["x", "z"]]))
    kind = draw(st.sampled_from(["line", "expression", "point", "circle"]))
    m = len(coords)
    path: dict = {"coordinates": coords, "time": draw(st.sampled_from([[0, 1], [0, 2], [1, 0]])),
                  "samples": draw(st.integers(min_value=0, max_value=6))}
    if kind == "line":
        path["line"] = {"start": draw(st.lists(num, min_size=m, max_size=m)),
                        "end": draw(st.lists(num, min_size=m, max_size=m + 1))}
    elif kind == "expression":
        exprs = st.sampled_from(["1.5", "1 + 0.2*sin(t)", "cos(t)", "t**0.5", "log(t)", "x", "1 +", "0.5*t"])
        path["expression"] = {c: draw(exprs) for c in coords}
    elif kind == "point":
        path["point"] = draw(st.lists(num, min_size=m, max_size=m))
    else:
        path["circle"] = {"center": draw(st.lists(num, min_size=2, max_size=3)), "radius": draw(num)}
    crit = draw(st.sampled_from(sorted(CATALOGUE)))
    entry: dict = {"criterion": crit}
    if draw(st.booleans()):
        entry[draw(st.sampled_from(["weights", "stiffness", "mass", "entry", "joint", "normal"]))] = draw(
            st.one_of(vec, num, st.integers(0, 4)))
    d = {
        "robot": {"model": f"planar{n}r", "joint_coordinates": draw(st.sampled_from(["relative", "absolute"]))},
        "path": path,
        "initial": draw(st.one_of(st.just("optimal"), st.builds(lambda a: {"angles": a},
                                                              st.lists(num.map(lambda x: 30 * x), min_size=n,
                                                                       max_size=n)))),
        "redundancy": {"tasks": [entry]},
        "timing": {"method": "none"},
    }
    # sometimes break the structure
    if draw(st.booleans()):
        where = draw(st.sampled_from(["", "robot", "path", "redundancy", "timing"]))
        node = d if not where else d[where]
        node[draw(st.sampled_from(["extra", "samples", "model", "tasks", "method", "time"]))] = draw(junk)
    return d


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(task_dicts())
# found by this test: a task row with a zero Jacobian (z of a planar arm); an entry that is not a pair
@example({"robot": {"model": "planar3r", "joint_coordinates": "relative"},
          "path": {"coordinates": ["x", "z"], "time": [0, 1], "samples": 1, "point": [0.0, 0.0]},
          "initial": "optimal", "redundancy": {"tasks": [{"criterion": "compliance"}]}, "timing": {"method": "none"}})
@example({"robot": {"model": "planar3r", "joint_coordinates": "relative"},
          "path": {"coordinates": ["x"], "time": [0, 1], "samples": 1, "expression": {"x": "1.5"}},
          "initial": "optimal", "redundancy": {"tasks": [{"criterion": "compliance", "entry": 0.0}]},
          "timing": {"method": "none"}})
def test_random_tasks_never_crash(tmp_path_factory, d):
    folder = tmp_path_factory.mktemp("h")
    task = folder / "t.yaml"
    task.write_text(yaml.safe_dump(d))
    runner = CliRunner()
    for args in (["check", str(task)], ["plan", str(task), "-o", str(folder / "p.h5")]):
        res = runner.invoke(cli, args)
        assert res.exit_code in (0, 1, 2), (d, res.output)
        assert "Traceback" not in res.output
        if res.exit_code:
            assert "error:" in res.output
