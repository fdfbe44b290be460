"""Results regeneration reproduces the committed numbers; the bench report has its structure."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from planner.planning import planner_for
from planner.studies.results import regenerate, table_rows
from planner.task.problem import build_problem
from planner.task.schema import parse_task
from tests.helpers import ROOT

SUBSET = ["case_3_3_inertia", "case_3_4_compliance", "case_3_6_impact"]


def test_regeneration_reproduces_committed_numbers(tmp_path):
    committed = table_rows((ROOT / "results" / "README.md").read_text())
    path = regenerate(ROOT / "problems", tmp_path, only=SUBSET, batch=False)
    fresh = table_rows(path.read_text())
    assert set(fresh) == {f"patent/{s}" for s in SUBSET}
    for name, cells in fresh.items():
        assert cells == committed[name], name
    assert (tmp_path / "patent" / "case_3_3_inertia.png").stat().st_size > 20_000


@pytest.mark.slow
def test_every_problem_file_plans(tmp_path):
    for f in sorted((ROOT / "problems").glob("*/*.yaml")):
        res = CliRunner().invoke(cli, ["plan", str(f), "-o", str(tmp_path / f"{f.stem}.h5")])
        assert res.exit_code == 0, (f.name, res.output)


def test_bench_quick_report_structure(tmp_path, monkeypatch):
    from planner.studies import bench

    # the structure, not the timings: shrink the quick suite so the test stays fast
    small = [(bench.PLANAR_BRANCH, 20, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                                        "redplan-slsqp-step", "dp-reference"])]
    monkeypatch.setattr(bench, "suite", lambda quick: small)
    res = CliRunner().invoke(cli, ["bench", "--quick", "--dp-grid", "360", "--json", str(tmp_path / "b.json"),
                                   "--markdown", str(tmp_path / "b.md")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "b.json").read_text())
    assert rep["quick"] is True and len(rep["cases"]) == 1
    methods = {r["method"] for r in rep["cases"][0]["results"]}
    assert methods == {"redplan", "redplan-global", "gradient-projection", "per-sample-slsqp", "redplan-slsqp-step",
                       "dp-reference"}
    for r in rep["cases"][0]["results"]:
        for k in ("time_median", "time_min", "time_max", "integrated", "task_error", "residual", "max_step_deg"):
            assert k in r
    baselines = {r["baseline"] for r in rep["ratios"]}
    assert {"gradient-projection", "per-sample-slsqp", "dp-reference (global search)",
            "per-sample-slsqp (redplan at its step)"} <= baselines
    (wide,) = [r for r in rep["cases"][0]["results"] if r["method"] == "redplan-slsqp-step"]
    (slsqp_run,) = [r for r in rep["cases"][0]["results"] if r["method"] == "per-sample-slsqp"]
    assert f"max_step {np.ceil(slsqp_run['max_step_deg']):g} deg" in wide["note"]
    (slsqp,) = [r for r in rep["ratios"] if r["baseline"] == "per-sample-slsqp"]
    assert slsqp["speedup_paired"] > 0  # runs of SLSQP and redplan side by side
    md = (tmp_path / "b.md").read_text()
    assert "## Ratios" in md and "speed-up" in md


def test_dp_reference_refinement_keeps_the_constraints_and_lowers_the_dp_value():
    from planner.studies import baselines, bench

    task = bench.with_samples(bench.PLANAR_BRANCH, 30)
    task.pop("name")
    pr = build_problem(parse_task(task))
    Q_dp = baselines.planar_dp_path(pr, grid=720)
    Q = baselines.refine_planar(pr, Q_dp)
    L = pr.levels[0].objectives[0].bound.values  # redplan's criterion; the refinement uses the closed form
    assert L(Q).sum() <= L(Q_dp).sum()
    e_pos, _ = pr.task_errors(Q)
    assert e_pos.max() < 1e-9
    assert np.abs(np.diff(Q, axis=0)).max() <= pr.options.max_step + 1e-7
    # interior samples away from the step bound are stationary points of the criterion
    _, rel = planner_for(pr).formulation.stationarity.residuals(Q, pr.params)
    free = np.abs(np.diff(Q, axis=0)).max(axis=1) < pr.options.max_step - 1e-4
    inner = free[:-1] & free[1:]
    assert rel[1:-1][inner].max() < 1e-6


def test_end_to_end_report_states_every_target_with_its_measurement():
    from planner.studies.e2e_report import markdown, targets

    stage = {"load": 0.1, "initial": 0.6, "continuation": 0.05, "nlp": 0.0, "report": 0.01, "compared": 0.0,
             "timing": 0.1, "write": 0.01, "total": 0.87}
    e2e = {"problems": {"a": stage, "b": {**stage, "initial": 0.05, "total": 0.32}},
           "process": {"import casadi, pinocchio": 0.2, "redplan check 3.2": 0.35,
                       "redplan plan 3.2 (warm cache)": 1.3, "redplan plan 3.2 (empty cache)": 4.0},
           "panda": {"gravity": [{"samples": 1000, "total": 0.3, "initial": 0.2},
                                 {"samples": 5000, "total": 1.0, "initial": 0.2}],
                     "manipulability": [{"samples": 1000, "total": 0.8, "initial": 0.1},
                                        {"samples": 5000, "total": 3.6, "initial": 0.1}]}}
    rows = targets(e2e)
    assert len(rows) == 6
    assert rows[0][2] is False and "(a)" in rows[0][1]  # 0.6 s start against 0.16 s of the rest
    assert [ok for _, _, ok in rows[1:]] == [False, True, False, False, True]
    assert "any criterion (gravity, manipulability)" in rows[4][0]  # the slowest criterion decides
    assert rows[4][1] == "worst 0.80 s (manipulability); gravity 0.30 s"
    assert rows[5][1] == "at most 4.5x for 5x the samples (manipulability)"
    e2e["panda"]["manipulability"][1]["total"] = 6.0
    assert targets(e2e)[5][2] is False
    text = markdown(e2e)
    assert "| a |" in text and "Targets (issue 18)" in text and text.count("| no |") == 5
    assert "| manipulability | 5000 | 6.000 | 0.100 |" in text


def test_the_batch_target_compares_the_baseline_revision_with_this_code():
    from planner.studies.e2e_report import markdown, targets
    from planner.studies.endtoend import BASELINE_REVISION

    stage = {"load": 0.1, "initial": 0.05, "continuation": 0.05, "nlp": 0.0, "report": 0.01, "compared": 0.0,
             "timing": 0.1, "write": 0.01, "total": 0.32}
    e2e = {"problems": {"a": stage}, "process": {"import casadi, pinocchio": 0.2, "redplan check 3.2": 0.35,
                                                 "redplan plan 3.2 (warm cache)": 0.7,
                                                 "redplan plan 3.2 (empty cache)": 1.0},
           "panda": {"gravity": [{"samples": 1000, "total": 0.1, "initial": 0.05},
                                 {"samples": 5000, "total": 0.4, "initial": 0.05}]},
           "batch": {"per-start": 30.0, "batched": 20.0},
           "baseline_batch": {"revision": BASELINE_REVISION, "tasks": 12, "baseline": 42.0, "current": 13.9},
           "whole": {"panda_pose_line_gravity": {"warm": 0.68, "cold": 1.85}}}
    (row,) = [r for r in targets(e2e) if "redplan batch" in r[0]]
    assert BASELINE_REVISION in row[0] and row[1] == "42.0 s / 13.9 s = 3.02x" and row[2] is True
    e2e["baseline_batch"]["current"] = 14.1
    assert [r for r in targets(e2e) if "redplan batch" in r[0]][0][2] is False
    assert f"| {BASELINE_REVISION} | 42.0 |" in markdown(e2e)
    assert "| panda_pose_line_gravity | 0.68 | 1.85 |" in markdown(e2e)


def test_the_obstacle_target_takes_the_continuous_reference_only_where_no_motion_follows_the_per_sample_one():
    """Issue 16's row: within 1 % of the per-sample constrained reference; where that is missed
    and the best motion found (the fine continuous reference) is more than 1 % above it, within
    1 % of that motion; a missed per-sample reference that a motion does follow stays missed."""
    from planner.studies.e2e_report import targets

    stage = {"load": 0.1, "initial": 0.05, "continuation": 0.05, "nlp": 0.0, "report": 0.01, "compared": 0.0,
             "timing": 0.1, "write": 0.01, "total": 0.32}
    case = {"reference": 1.0, "summed": 3.2, "reference_jumps": 49, "fine_continuous_reference": 3.22,
            "fine_grid": 720, "with": 1.5, "without": 0.04, "samples": 200}
    e2e = {"problems": {"a": stage}, "process": {"import casadi, pinocchio": 0.2, "redplan check 3.2": 0.35,
                                                 "redplan plan 3.2 (warm cache)": 0.7,
                                                 "redplan plan 3.2 (empty cache)": 1.0},
           "panda": {"gravity": [{"samples": 1000, "total": 0.1, "initial": 0.05},
                                 {"samples": 5000, "total": 0.4, "initial": 0.05}]},
           "collision": {"jumping": case, "close": {**case, "summed": 1.005},
                         "followable": {**case, "fine_continuous_reference": 1.005},
                         "worse": {**case, "summed": 3.3}}}
    rows = {r[0].split(":")[0]: r for r in targets(e2e) if r[0].startswith("(issue 16)")}
    jumping = rows["(issue 16) jumping"]
    assert jumping[2] is True and "per sample 3.2000 (its minimisers jump at 49 steps)" in jumping[1]
    assert "continuous 0.9938 (720 values per joint; the best motion found is 3.22x" in jumping[1]
    assert rows["(issue 16) close"][2] is True and "continuous" not in rows["(issue 16) close"][1]
    assert rows["(issue 16) followable"][2] is False
    assert rows["(issue 16) worse"][2] is False  # 3.3 / 3.22 = 1.025


def test_the_timing_modes_table_has_a_row_per_mode():
    from planner.studies.timing_modes import MODES, timing_markdown

    rows = [{"task": "panda pose line", "samples": 200, "mode": m, "time_s": 0.1 * (i + 1), "duration_s": 1.0,
             "vs_toppra": float(i + 1)} for i, m in enumerate(MODES)]
    text = timing_markdown(rows)
    assert all(f"| {m} |" in text for m in MODES) and "| panda pose line | 200 | jerk_limit | 0.6 | 6 | 1 |" in text
