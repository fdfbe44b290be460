"""A start that sees the obstacles, and a branch that does not give up while a collision-free
one exists: the Panda pose line under a shelf that the gravity optimum's elbow would pass
through (collision-free configurations exist at the first sample: the sweep finds them)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.errors import ClearanceError
from planner.planning import plan, planner_for
from planner.planning.clear_starts import _manifold, clear_candidates
from planner.task.load import load_problem
from tests.helpers import ROOT

SHELF = {"name": "shelf", "shape": "box", "center": [0.1, 0.0, 0.72], "size": [0.5, 1.0, 0.04]}


def _shelf_task(tmp_path, **initial) -> object:
    d = yaml.safe_load((ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml").read_text())
    d.pop("output")
    d["environment"] = {"margin": 0.01, "obstacles": [SHELF]}
    if initial:
        d["initial"] = initial
    task = tmp_path / "shelf.yaml"
    task.write_text(yaml.safe_dump(d))
    return task


def test_the_optimal_start_is_the_best_configuration_that_keeps_the_margin(tmp_path):
    pr = load_problem(_shelf_task(tmp_path))
    planner = planner_for(pr)
    search = planner.initial_search()
    assert pr.scene.clearance(search.q[None]).distance[0] < 0  # the global optimum is in the shelf
    cands, info = clear_candidates(planner, search)
    assert info is not None and info.pair == "panda_link5_0|shelf" and info.clearance < 0 and info.sampled > 10
    d = pr.scene.clearance(np.array([c.q for c in cands])).distance
    assert np.all(d >= pr.margin - 1e-9)
    e_pos, e_rot = pr.task_errors(np.array([c.q for c in cands]), np.zeros(len(cands), dtype=int))
    assert np.maximum(e_pos, e_rot).max() < 1e-8
    assert [c.value for c in cands] == sorted(c.value for c in cands) and cands[0].value > info.global_value
    # no swept configuration that keeps the margin is better than the start
    nodes = _manifold(planner)
    free = nodes[pr.scene.keeps(nodes, pr.margin)]
    values = [planner.solver.optimiser.objective(q, pr.params[0]) for q in free]
    assert cands[0].value <= min(values) + 1e-9


def test_no_clear_start_says_what_was_tried(tmp_path):
    d = yaml.safe_load((ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml").read_text())
    d.pop("output")
    d["path"]["samples"] = 20
    d["path"].update(orientation="axis", direction=[0, 0, -1])  # the hand may turn: not fixed by the path
    d["path"].pop("rpy")
    start = d["path"]["line"]["start"]
    d["environment"] = {"obstacles": [{"name": "block", "shape": "sphere", "center": start, "radius": 0.1}]}
    task = tmp_path / "t.yaml"
    task.write_text(yaml.safe_dump(d))
    with pytest.raises(ClearanceError, match="configurations sampled on the self-motion manifold") as e:
        plan(load_problem(task))
    assert "block" in str(e.value) and e.value.sample == 0 and "clearest comes to" in str(e.value)


@pytest.mark.slow
@pytest.mark.parametrize("given", [False, True])
def test_the_shelf_task_plans_clear_from_an_optimal_or_a_given_clear_start(tmp_path, given):
    from planner.io.planfile import read_plan

    task = _shelf_task(tmp_path)
    if given:
        pr = load_problem(task)
        planner = planner_for(pr)
        q = clear_candidates(planner, planner.initial_search())[0][0].q
        task = _shelf_task(tmp_path, angles=np.degrees(q).tolist())
    out = tmp_path / "p.h5"
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(out)])
    assert res.exit_code == 0, res.output
    p = read_plan(out)
    assert p["path/task_error"].max() < 1e-9 and p["path/clearance"].min() >= 0.01 - 1e-9
    assert p["trajectory/clearance"].min() >= 0.01 - 0.005
    kinds = [n["kind"] for n in p.notes]
    assert "branch_blocked" in kinds
    if not given:
        start = next(n for n in p.notes if n["kind"] == "initial_optimal")
        assert start["data"]["penetrated"] == "panda_link5_0|shelf"
