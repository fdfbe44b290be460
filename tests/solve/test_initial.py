"""The batched optimal-start search against the reference search (one Ipopt solve per start)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.api import load_problem
from planner.planning import planner_for
from planner.solve.initial import StartBatch, _traced, initial_optimum_reference, initial_search
from planner.solve.manifold import on_curve, trace
from tests.helpers import ROOT

# a planar arm; a full pose (reversed rotations also meet the residual); a tool axis (reversed
# axes too); a joint limit holding the optimum with a flat wrist roll (z1)
PROBLEMS = ["patent/case_3_6_impact.yaml", "robots/panda_pose_line_gravity.yaml",
            "robots/panda_drill_axis.yaml", "robots/z1_ee_mass.yaml"]


@pytest.mark.parametrize("name", PROBLEMS)
def test_the_batched_search_is_at_least_as_good_as_one_ipopt_solve_per_start(name):
    pr = load_problem(ROOT / "problems" / name, samples=5)
    solver = planner_for(pr).solver
    fast = initial_search(solver, starts=pr.options.starts)
    ref = initial_optimum_reference(solver, starts=pr.options.starts)
    assert fast.value <= ref.value + 1e-9 * max(1.0, abs(ref.value))
    assert fast.polished_by_ipopt <= 4 < ref.polished_by_ipopt  # Ipopt only polishes
    e_pos, e_rot = pr.task_errors(fast.q[None], slice(0, 1))
    assert max(e_pos[0], e_rot[0]) < 1e-9
    assert pr.robot.bounds.contains(fast.q)


def test_a_dense_search_finds_nothing_better():
    """Eight times the starts: the 48-start optimum of the Panda pose line is the global one."""
    pr = load_problem(ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", samples=5)
    solver = planner_for(pr).solver
    fast = initial_search(solver, starts=48)
    dense = initial_search(solver, starts=384, seed=1)
    assert fast.value <= dense.value + 1e-9 * max(1.0, abs(dense.value))


def test_starts_reach_the_pose_itself_not_its_reversal_and_stay_within_the_limits():
    """The rotation residual vee(skew(R_d^T R)) is also zero at rotations by pi from R_d; the
    projection's first phase (R - R_d) reaches only R_d, every iterate within the limits."""
    pr = load_problem(ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", samples=5)
    solver = planner_for(pr).solver
    batch = StartBatch(solver, pr.params[0])
    lo, hi = pr.robot.bounds.start_box()
    X = np.random.default_rng(3).uniform(lo, hi, size=(64, pr.n))
    Q, res = batch.onto_path(X.copy())
    on = res < 1e-12
    assert on.sum() >= 8
    assert pr.robot.bounds.contains(Q).all()
    e_pos, e_rot = pr.task_errors(Q[on], np.zeros(int(on.sum()), dtype=int))
    assert np.maximum(e_pos, e_rot).max() < 1e-9
    Qc, resc = batch.least_squares(batch.constraint_rows, X.copy(), 40, 1e-12)  # the residual alone
    e_pos, e_rot = pr.task_errors(Qc[resc < 1e-12], np.zeros(int((resc < 1e-12).sum()), dtype=int))
    assert np.isclose(e_rot, np.pi).any()  # ... reaches reversed rotations too


@pytest.mark.parametrize("name", ["robots/panda_pose_line_gravity.yaml", "robots/ur5_tool_axis_force.yaml"])
def test_for_one_free_direction_the_start_is_certified_by_tracing_the_curves_through_the_starts(name):
    """Every start lies on a traced self-motion curve, every curve closes, and no node of them
    within the limits is below the start found (the UR5's tool axis: eight curves, one per
    inverse-kinematics branch)."""
    pr = load_problem(ROOT / "problems" / name, samples=5)
    fast = initial_search(planner_for(pr).solver, starts=pr.options.starts)
    cert = fast.certificate
    assert cert is not None and cert.closed and cert.curves >= 1
    assert cert.lowest >= fast.value - 1e-9 * max(1.0, abs(fast.value))


def test_a_lower_minimum_along_a_traced_curve_is_found_and_polished():
    """From a worse local optimum of the xArm7's circle start alone, the trace of its curve reaches
    the best optimum of the 48-start search where the two lie on one curve."""
    pr = load_problem(ROOT / "problems" / "robots" / "xarm7_circle_gravity.yaml", samples=5)
    solver = planner_for(pr).solver
    full = initial_search(solver, starts=pr.options.starts)
    batch = StartBatch(solver, pr.params[0])
    (best_curve,) = trace(solver.form, batch.constraint_rows, full.q[None], pr.params[0], batch.hd)
    worse = [c for c in full.candidates[1:] if on_curve(solver.form, [best_curve], c.q[None])[0]]
    assert worse and worse[0].value > full.value + 1e-5
    more, cert = _traced(batch, solver, worse[0].q[None], worse[0].value)
    assert cert.improved and cert.curves == 1 and cert.closed
    assert min(c.value for c, _ in more) == pytest.approx(full.value, rel=1e-9)


def test_the_start_search_reports_its_progress():
    """A long start search (a planar arm of 64 links took minutes) shows where it is: the
    descent's iterations and the polish of each candidate reach the progress callback."""
    from planner.planning import plan

    heard: list[tuple[str, int, int]] = []
    pr = load_problem(ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", samples=20)
    pr = dataclasses.replace(pr, task=pr.task.model_copy(update={
        "initial": pr.task.initial.model_copy(update={"reuse": False})}))  # the search itself, not its answer
    plan(pr, progress=lambda stage, done, total: heard.append((stage, done, total)))
    stages = {s for s, _, _ in heard}
    assert {"optimal start: descent", "optimal start: polish", "continuation"} <= stages
    assert all(0 <= done <= total for _, done, total in heard)


@pytest.fixture
def searches(monkeypatch) -> list[int]:
    """One entry per start search run (`Planner.initial_search`) while the test runs."""
    import planner.planning.start as start_step

    calls: list[int] = []
    planner_class = start_step.reused_search.__globals__["Planner"]
    real = planner_class.initial_search

    def counted(self, **kw):
        calls.append(1)
        return real(self, **kw)

    monkeypatch.setattr(planner_class, "initial_search", counted)
    return calls


def test_a_task_planned_again_reuses_the_start_search_and_checks_it(searches):
    """The second plan of a task starts from the first's search (no search runs; the same plan);
    another criterion weight is another key; an entry damaged on disk (its start moved off the
    path) is searched again; initial.reuse: false always searches."""
    from planner.numerics.arrays_cache import array_cache_dir
    from planner.planning import plan

    calls = searches
    task = ROOT / "problems" / "patent" / "case_3_6_impact.yaml"
    first = plan(load_problem(task, samples=30))
    again = plan(load_problem(task, samples=40))  # the sample count is not part of the key
    assert len(calls) == 1
    np.testing.assert_array_equal(first.Q[0], again.Q[0])
    for entry in (array_cache_dir() / "start_search").glob("*.npz"):
        with np.load(entry) as z:
            arrays = {k: np.array(z[k]) for k in z.files}
        arrays["q"] = arrays["q"] + 0.05
        np.savez(entry, **arrays)
    damaged = plan(load_problem(task, samples=30))
    assert len(calls) == 2
    np.testing.assert_allclose(damaged.Q[0], first.Q[0], atol=1e-9)
    plan(load_problem(task, samples=30))  # the damaged entry was written again
    assert len(calls) == 2
    pr = load_problem(task, samples=30)
    pr = dataclasses.replace(pr, task=pr.task.model_copy(update={
        "initial": pr.task.initial.model_copy(update={"reuse": False})}))
    plan(pr)
    assert len(calls) == 3


def test_one_command_searches_the_start_once_with_reuse_off(searches):
    """initial.reuse: false searches in every plan, except that one command planning the task again
    with more samples (`plan_and_time`'s refinement, `start_cache.one_command`) hands the first
    search's answer on: the same key, the same answer."""
    from planner.planning import plan
    from planner.planning.start_cache import one_command

    calls = searches
    task = ROOT / "problems" / "patent" / "case_3_6_impact.yaml"
    pr = load_problem(task, samples=30)
    pr = dataclasses.replace(pr, task=pr.task.model_copy(update={
        "initial": pr.task.initial.model_copy(update={"reuse": False})}))
    with one_command():
        first = plan(pr)
        again = plan(pr.resampled(59))
    assert len(calls) == 1
    np.testing.assert_array_equal(first.Q[0], again.Q[0])
    plan(pr)  # outside the command: searched again
    assert len(calls) == 2
