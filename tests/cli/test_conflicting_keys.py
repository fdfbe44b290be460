"""Conflicting, ignored or out-of-range keys are exit 2 naming the key (they were accepted, or
ended in an internal error)."""

from __future__ import annotations

import copy

import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli

BASE = {"robot": {"model": "planar3r", "joint_coordinates": "absolute"},
        "path": {"coordinates": ["x", "y"], "time": [0, 1], "samples": 20,
                 "line": {"start": [1.5, 0.5], "end": [1.6, 0.4]}},
        "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]}}


def _with(path: str, value) -> dict:
    d = copy.deepcopy(BASE)
    *keys, last = path.split(".")
    node = d
    for k in keys:
        node = node.setdefault(k, {})
    node[last] = value
    return d


def _obstacle(**o) -> dict:
    return _with("environment", {"obstacles": [{"name": "b", **o}]})


CASES = [
    ("box with rotation and rpy", _obstacle(shape="box", center=[1, 1, 0], size=[0.1, 0.1, 0.1],
                                            rotation=[1, 0, 0, 0], rpy=[0, 0, 0]), "environment.obstacles[0]",
     "not both"),
    ("sphere given a size", _obstacle(shape="sphere", center=[1, 1, 0], radius=0.1, size=[1, 1, 1]),
     "environment.obstacles[0]", "takes no size"),
    ("mesh key on a sphere", _obstacle(shape="sphere", center=[1, 1, 0], radius=0.1, file="x.stl"),
     "environment.obstacles[0]", "takes no file"),
    ("zero quaternion", _obstacle(shape="box", center=[1, 1, 0], size=[0.1, 0.1, 0.1], rotation=[0, 0, 0, 0]),
     "environment.obstacles[0]", "must not be zero"),
    ("a centre at 1e200 m", _obstacle(shape="sphere", center=[1e200, 0, 0], radius=0.1),
     "environment.obstacles[0]", "beyond"),
    ("a capsule 1e300 m long", _obstacle(shape="capsule", start=[0, 0, 0], end=[1e300, 0, 0], radius=0.1),
     "environment.obstacles[0]", "beyond"),
    ("cyclic on an open path", _with("redundancy.cyclic", True), "redundancy.cyclic", "closed path"),
    ("an empty time range", _with("path.time", [0, 0]), "path.time", "increasing"),
    ("a zero path rotation", {**_with("path.orientation", "none"), "path": {
        **BASE["path"], "rotation": [0, 0, 0, 0]}}, "path.rotation", "must not be zero"),
]


@pytest.mark.parametrize("name, task, field, words", CASES, ids=[c[0] for c in CASES])
def test_conflicting_or_out_of_range_keys_are_exit_2_naming_the_key(tmp_path, name, task, field, words):
    f = tmp_path / "t.yaml"
    f.write_text(yaml.safe_dump(task))
    res = CliRunner().invoke(cli, ["check", str(f)])
    assert res.exit_code == 2, (name, res.output)
    assert f"error: {field}" in res.output and words in res.output, (name, res.output)
    assert "Traceback" not in res.output
