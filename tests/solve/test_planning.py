"""Planning: start, continuation, sweeps, windows, NLPs and their failure reports."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from planner.diagnostics import NoteKind
from planner.errors import InputError, PlanningError, StepBoundError, UnreachablePathError
from planner.planning import Planner, PlanSettings, plan, planner_for, run_pipeline
from planner.studies.bench import PANDA_POS
from tests.helpers import patent, planar_task, problem_from

G = 9.81


@pytest.mark.parametrize("crit,limits", [
    ({"criterion": "sensitivity", "joint_errors": [5, 1, 1], "weights": [0, 1]}, {"q1": [45, 135], "q3": [0, 180]}),
    ({"criterion": "impact", "normal": [0, 1], "approach_velocity": [0, 1]}, {"q1": [45, 135], "q3": [0, 180]}),
    ({"criterion": "gravity", "weights": [1, 1, 1]}, {"q1": [60, 135], "q3": [0, 180]}),
    ({"criterion": "ee_mass"}, {"q1": [45, 135], "q3": [0, 180]}),
])
def test_initial_optimal_is_the_global_optimum(crit, limits):
    tip = np.array([0.0, (1 + np.sqrt(7)) / np.sqrt(2)])
    d = planar_task(path={"coordinates": ["x", "y"], "point": tip.tolist()},
                    redundancy={"tasks": [crit]})
    d["robot"]["joint_limits"] = limits
    pr = problem_from(d)
    r = plan(pr)
    b = r.problem.levels[0].objectives[0].bound
    sign = -1 if b.sense == "max" else 1

    def ik(t1):  # th1 -> elbow-up configuration of links 2-3, or None
        w = tip - [np.cos(t1), np.sin(t1)]
        dist = np.linalg.norm(w)
        if dist > 2:
            return None
        a, c = np.arctan2(w[1], w[0]), np.arccos(dist / 2)
        th = np.array([t1, a - c, a + c])  # th2 < th3: q3 = th3 - th2 >= 0
        return th

    lo, hi = np.radians(limits["q1"])
    sweep = [t for t in np.linspace(lo, hi, 20001) if ik(t) is not None]
    vals = [sign * b.value(r.problem.robot.q_from_theta(ik(t))) for t in sweep]
    i = int(np.argmin(vals))
    a_, b_ = sweep[max(i - 1, 0)], sweep[min(i + 1, len(sweep) - 1)]
    best = minimize_scalar(lambda t: sign * b.value(r.problem.robot.q_from_theta(ik(t))),
                           bounds=(a_, b_), method="bounded", options={"xatol": 1e-10}).x
    np.testing.assert_allclose(np.degrees(r.theta[0]), np.degrees(ik(best)), atol=0.01)


def test_bounds_exclude_unconstrained_optimum():
    """th1 limited to [100, 135] deg: the optimum sits on the bound, and is found."""
    tip = [0.0, (1 + np.sqrt(7)) / np.sqrt(2)]
    d = planar_task(path={"coordinates": ["x", "y"], "point": tip},
                    redundancy={"tasks": [{"criterion": "sensitivity", "joint_errors": [5, 1, 1], "weights": [0, 1]}]})
    d["robot"]["joint_limits"] = {"q1": [100, 135], "q3": [0, 180]}
    r = plan(problem_from(d))
    assert np.degrees(r.theta[0, 0]) == pytest.approx(100.0, abs=0.01)


def test_cofactor_and_multiplier_forms_agree():
    for case in ("3_1", "3_2"):
        pr = patent(case, samples=80)
        a = plan(pr)
        task = pr.task.model_copy(update={"redundancy": pr.task.redundancy.model_copy(update={"form": "multiplier"})})
        from planner.task.problem import build_problem

        b = plan(build_problem(task, pr.text, pr.base_dir))
        assert a.form == "cofactor" and b.form == "multiplier"
        assert np.abs(a.Q - b.Q).max() <= 1e-6


def test_cofactor_and_multiplier_stationary_points_coincide():
    """On a fixed tip point, both forms solved from the same start reach the same configuration."""
    tip = [1.2, 0.9]
    for form in ("cofactor", "multiplier"):
        d = planar_task(path={"coordinates": ["x", "y"], "point": tip},
                        redundancy={"form": form, "tasks": [{"criterion": "gravity", "weights": [0, 0, 1]}]})
        r = plan(problem_from(d))
        assert r.form == form
        if form == "cofactor":
            q_cof = r.Q[0]
        else:
            np.testing.assert_allclose(r.Q[0], q_cof, atol=1e-8)
    th = r.theta[0]
    assert abs(np.sin(th[1] - th[0]) * np.sin(2 * th[2])) < 1e-8


def test_global_search_beats_a_worse_local_branch():
    """With `initial: optimal` the global search chooses the start too; the local plan follows
    the branch of the optimum at s_0 (84.98, -73.41, 34.21 deg), 14 % worse over the path."""
    local = plan(problem_from(planar_task()))
    np.testing.assert_allclose(np.degrees(local.theta[0]), [84.98, -73.41, 34.21], atol=0.01)
    glob = plan(problem_from(planar_task(redundancy={"search": "global", "tasks": [{"criterion": "gravity"}]})))
    assert glob.integrated() < 0.95 * local.integrated()
    assert np.degrees(glob.max_joint_step) <= 5 + 1e-6
    assert glob.worst_task_error <= 1e-9


def test_global_search_starts_where_the_task_gives_its_start():
    """A given start is where the robot is: the global branch starts there (from that start this
    path's cheapest branch is the local one)."""
    init = {"angles": [84.98, -73.41, 34.21], "tolerance": 1e-3}
    local = plan(problem_from(planar_task(initial=init)))
    glob = plan(problem_from(planar_task(initial=init, redundancy={"search": "global",
                                                                   "tasks": [{"criterion": "gravity"}]})))
    np.testing.assert_allclose(glob.Q[0], local.Q[0], atol=1e-12)
    assert glob.integrated() == pytest.approx(local.integrated(), rel=1e-9)


def test_unreachable_path_names_first_sample():
    d = planar_task(path={"coordinates": ["x", "y"], "time": [0, 1], "samples": 21,
                          "line": {"start": [2.0, 0.0], "end": [3.5, 0.0]}},
                    initial={"angles": [60, -60, 0]})
    with pytest.raises(UnreachablePathError) as e:
        plan(problem_from(d))
    assert e.value.sample is not None and 0 < e.value.sample < 21
    t = e.value.time
    # x = 2 + 1.5 t: the named sample is the first one beyond the arm's 3 m reach
    assert 2.0 + 1.5 * t > 3.0 and 2.0 + 1.5 * (t - 0.05) <= 3.0


def test_too_many_hard_rows_is_an_input_error():
    d = planar_task(redundancy={"tasks": [{"criterion": "joint_inertia", "joint": 1},
                                          {"criterion": "compliance", "entry": [1, 1]}]})
    with pytest.raises(InputError, match="redundancy"):
        problem_from(d)


def test_planning_errors_are_planner_errors():
    assert issubclass(UnreachablePathError, PlanningError)


@pytest.mark.parametrize("which", ["3_2", "panda_limits"])
def test_newton_sweeps_match_the_per_sample_continuation(which):
    """Case 3.2 has folds and square-root singularities, the Panda task joints held at limits:
    the sweeps hand every sample they cannot accept to the per-sample path, so the result is
    the per-sample continuation's."""
    if which == "3_2":
        pr = patent("3_2")
    else:
        task = {k: v for k, v in PANDA_POS.items() if k != "name"}
        pr = problem_from({**task, "path": {**task["path"], "samples": 80}})
    planner = Planner(pr)
    fast = planner.continuation(pr.q_start)
    slow = planner.continuation(pr.q_start, sweeps=False)
    np.testing.assert_allclose(fast.Q, slow.Q, rtol=0, atol=1e-9)
    assert (fast.unmet, fast.optimiser_samples) == (slow.unmet, slow.optimiser_samples)
    assert sorted(fast.limited) == sorted(slow.limited)
    assert fast.newton_samples == slow.newton_samples
    if which == "panda_limits":
        assert len(fast.limited) > 10  # the case exercises sweeps with held joints


def test_sqp_confirmation_leaves_the_continuation_unchanged():
    """Where Newton found a minimum it could not accept for its joint step (case 3.2 near its
    square-root singularities) the per-sample optimiser tries CasADi's SQP first and takes its
    result only when it is that minimum. With Ipopt alone the continuation is the same."""
    pr = patent("3_2")
    planner = Planner(pr)
    fast = planner.continuation(pr.q_start)
    assert planner.solver.optimiser.sqp_iterations > 0  # it was tried
    ipopt_only = Planner(patent("3_2"))
    ipopt_only.solver.optimiser.use_sqp = False
    ref = ipopt_only.continuation(pr.q_start)
    assert (fast.unmet, fast.optimiser_samples) == (ref.unmet, ref.optimiser_samples)
    fallback = fast.unmet
    regular = np.setdiff1d(np.arange(len(fast.Q)), fallback)
    np.testing.assert_allclose(fast.Q[regular], ref.Q[regular], rtol=0, atol=1e-9)
    # a fallback sample keeps the optimiser's point (only the window NLP's start): Newton's KKT
    # point with the SQP, Ipopt's without. At the fold of 3.2 the optimum lies where links 1
    # and 2 align (q2 = 0), ill-conditioned: Newton stops at q2 = -2e-10,
    # Ipopt at -1.1e-7
    np.testing.assert_allclose(fast.Q[fallback], ref.Q[fallback], rtol=0, atol=1e-6)


@pytest.mark.parametrize("which", ["3_1", "3_2", "panda_pose"])
def test_classes_found_by_the_sweeps_are_the_reported_classification(plans, which):
    """The report reuses the sweeps' reduced-Hessian classes: they must be what
    `StationarityModel.classify` says at the final plan."""
    if which == "panda_pose":
        from planner.studies.bench import PANDA_POSE

        task = {k: v for k, v in PANDA_POSE.items() if k != "name"}
        r = plan(problem_from({**task, "path": {**task["path"], "samples": 60}}))
    else:
        r = plans[which]
    sm = planner_for(r.problem).formulation.stationarity
    assert r.sample_class == sm.classify(r.Q, r.problem.params)


def test_classes_of_samples_held_at_a_joint_limit_come_from_the_sweeps():
    """The Panda pose line under ee_mass holds a joint at its limit all along: the sweeps classify
    those samples by the Lagrangian Hessian at the least-squares multipliers from their own
    Hessians and the equalities' curvature (`KKTSystem.held_classes`), as `classify` does from
    the criterion's second derivatives."""
    from planner.studies.bench import PANDA_POSE

    task = {k: v for k, v in PANDA_POSE.items() if k not in ("name", "initial")}
    task = {**task, "initial": "optimal", "redundancy": {"tasks": [{"criterion": "ee_mass"}]},
            "path": {**task["path"], "samples": 60}}
    r = plan(problem_from(task))
    held = np.flatnonzero(r.active_limits.any(axis=1))
    assert len(held) > 50
    planner = planner_for(r.problem)
    cont = planner.continuation(r.Q[0])
    assert set(held[held > 1]) <= set(cont.classes)  # the sweeps' (samples 0 and 1 go the careful way)
    assert [cont.classes[k] for k in held[held > 1]] == [r.sample_class[k] for k in held[held > 1]]
    assert r.sample_class == planner.formulation.stationarity.classify(r.Q, r.problem.params)
    assert len(set(r.sample_class)) > 1  # the classes differ along the path: the test can tell them apart


def test_one_joint_limit_taking_over_from_another_stays_on_newton():
    """Minimising the Panda's M_11 along the pose line holds joint 1 at its lower limit, then
    joint 3 at its upper one. Where the hand-over happens Newton's free point crosses joint 3's
    limit while joint 1 is still held: both together are more than the one free direction, so
    the active-set Newton tries each alone, and the per-sample optimiser is needed at most at
    the hand-over sample (it took 14 samples after it before)."""
    from planner.studies.bench import PANDA_POSE

    task = {k: v for k, v in PANDA_POSE.items() if k not in ("name", "initial")}
    task = {**task, "initial": "optimal", "redundancy": {"tasks": [{"criterion": "joint_inertia", "sense": "min"}]},
            "path": {**task["path"], "samples": 200}}
    r = plan(problem_from(task))
    held = r.active_limits
    assert held[:, 0].sum() > 50 and held[:, 2].sum() > 50 and not (held[:, 0] & held[:, 2]).any()
    assert len(r.switched) <= 1 and r.status.value == "optimal"


def _xarm7_circle_under_gravity():
    from planner.api import load_problem
    from tests.helpers import ROOT

    def gravity(task):
        entry = task.redundancy.tasks[0].model_copy(update={"criterion": "gravity", "weights": None})
        return task.model_copy(update={"redundancy": task.redundancy.model_copy(update={"tasks": [entry]})})

    return load_problem(ROOT / "problems" / "robots" / "xarm7_circle_coupling.yaml", overrides=gravity)


def _failing_windows(monkeypatch, first: int | None = None) -> list[int]:
    """Window NLP solves fail (the first `first` of them; all with None); returns the sizes built."""
    import dataclasses

    import planner.planning.planner as planning

    build = planning.build_window_nlp
    sizes: list[int] = []
    calls = [0]

    def failing(form, M, **kw):
        sizes.append(M)
        w = build(form, M, **kw)
        solve = w.solve

        def solve_or_fail(*a, **k):
            calls[0] += 1
            sol = solve(*a, **k)
            if first is None or calls[0] <= first:
                return dataclasses.replace(sol, success=False, status="Forced_Failure")
            return sol

        w.solve = solve_or_fail
        return w

    monkeypatch.setattr(planning, "build_window_nlp", failing)
    return sizes


def _from_reference_start(pr):
    """`pr` planned from the reference search's optimal start (one Ipopt solve per start): the
    branch these tests were written for (the batched search finds an optimum 4e-5 lower)."""
    import dataclasses

    from planner.planning import planner_for
    from planner.solve.initial import initial_optimum_reference

    q = initial_optimum_reference(planner_for(pr).solver, starts=pr.options.starts).q
    return dataclasses.replace(pr.rebound(q), q_start=q)


def test_windows_within_reach_spread_the_xarm7_jumps_at_once():
    """xarm7 circle scored under gravity: the branch ends in folds with jumps of up to 46 deg.
    Windows grown until their held ends are within reach at max_step spread them at the first
    solve, and every joint step of the plan is within max_step."""
    pr = _from_reference_start(_xarm7_circle_under_gravity())
    r = plan(pr)
    assert not r.notes_of(NoteKind.WINDOW_RETRY)
    assert r.solver_status == "Solve_Succeeded" and r.status == "fallback"
    assert r.max_joint_step <= pr.options.max_step * (1 + 1e-9)
    assert r.worst_task_error < 1e-9
    (windows,) = r.notes_of(NoteKind.STEP_WINDOWS)
    assert set(r.fallback) <= set(windows.samples)


def test_a_failed_window_is_solved_again_over_wider_windows(monkeypatch):
    sizes = _failing_windows(monkeypatch, first=1)
    pr = _xarm7_circle_under_gravity()
    r = plan(pr)
    (retry,) = r.notes_of(NoteKind.WINDOW_RETRY)
    assert retry.data["status"] == "Forced_Failure" and len(sizes) == 2 and sizes[1] > sizes[0]
    assert r.max_joint_step <= pr.options.max_step * (1 + 1e-9)


def test_a_jump_no_window_can_spread_ends_the_plan_naming_the_samples_and_the_bound(monkeypatch):
    """A plan that would keep joint steps above max_step is not returned: StepBoundError names
    where and by how much."""
    _failing_windows(monkeypatch)
    pr = _xarm7_circle_under_gravity()
    with pytest.raises(StepBoundError) as info:
        plan(pr, widen_windows=False)
    err = info.value
    assert err.samples and err.sample == err.samples[0] and err.time == pytest.approx(pr.samples.t[err.sample])
    assert err.largest > 5 * err.max_step and err.max_step == pr.options.max_step
    assert "redundancy.max_step" in str(err) and f"{np.degrees(err.largest):.3g} deg" in str(err)


def test_when_every_window_fails_the_plan_ends_naming_the_continuations_jumps(monkeypatch):
    """Every widened window NLP failing is the same outcome as no widening: the continuation's
    jumps, after the same samples, and ever wider windows were tried."""
    sizes = _failing_windows(monkeypatch)
    with pytest.raises(StepBoundError) as unwidened:
        plan(_xarm7_circle_under_gravity(), widen_windows=False)
    sizes.clear()
    with pytest.raises(StepBoundError) as widened:
        plan(_xarm7_circle_under_gravity())
    assert len(sizes) >= 2 and sizes == sorted(sizes)
    assert widened.value.samples == unwidened.value.samples


def test_an_impossible_max_step_is_exit_1_not_a_plan_with_large_steps():
    task = {k: v for k, v in PANDA_POS.items() if k != "name"}
    pr = problem_from({**task, "path": {**task["path"], "samples": 20},
                       "redundancy": {**task["redundancy"], "max_step": 1e-9}})
    with pytest.raises(StepBoundError):
        plan(pr)


def test_a_fine_sampling_of_case_3_2_spreads_its_fold_jumps():
    """At N = 10000 the default step bound (995 deg over the path) is 0.1 deg per sample: the
    folds' jumps, 2.2 deg there with a bound of 5 deg per sample, are spread by the window NLP
    over windows grown to their fast stretches; no step exceeds the bound."""
    pr = patent("3_2", samples=10000)
    assert pr.options.max_step == pytest.approx(np.radians(5.0) * 199 / 9999)
    r = plan(pr)
    assert r.max_joint_step <= pr.options.max_step * (1 + 1e-9)
    assert r.worst_task_error < 1e-9


def test_optimiser_starts_are_moved_onto_the_task_constraints_within_the_limits():
    task = {k: v for k, v in PANDA_POS.items() if k != "name"}
    pr = problem_from({**task, "path": {**task["path"], "samples": 10}})
    sv = Planner(pr).solver.optimiser
    rng = np.random.default_rng(3)
    moved = 0
    for _ in range(20):
        q0 = pr.q_start + rng.normal(scale=0.05, size=pr.n)
        q = sv.onto_path(q0, pr.params[5])
        if q is q0:  # not converged, or it would leave the joint limits
            continue
        moved += 1
        e_pos, _ = pr.task_errors(q[None], slice(5, 6))
        assert e_pos[0] < 1e-11
        assert np.all(q >= pr.robot.lower - 1e-9) and np.all(q <= pr.robot.upper + 1e-9)
    assert moved >= 10
    # a start whose projection would leave the limits comes back unchanged
    q0 = pr.q_start + rng.normal(scale=0.05, size=pr.n)
    assert sv.onto_path(q0, pr.params[5]) is not q0
    from planner.model.limits import JointBounds

    sv.bounds = JointBounds(q0 - 1e-6, q0 + 1e-6)  # limits the projected start leaves
    assert sv.onto_path(q0, pr.params[5]) is q0


def test_virtual_machine_sweep_plans_a_task_row_with_a_zero_jacobian(monkeypatch):
    # z of a planar arm: CasADi's rootfinder rejected the structurally singular KKT matrix
    # when nothing was compiled; the sweep's own Newton steps leave it to the careful path
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    pr = problem_from({"robot": {"model": "planar3r", "joint_coordinates": "relative"},
                       "path": {"coordinates": ["x", "z"], "time": [0, 1], "samples": 6,
                                "line": {"start": [1.2, 0.0], "end": [1.5, 0.0]}},
                       "initial": "optimal", "redundancy": {"tasks": [{"criterion": "compliance"}]},
                       "timing": {"method": "none"}})
    r = plan(pr)
    assert r.worst_task_error < 1e-9


def test_the_optimal_start_rebinds_numbers_and_shares_every_function():
    """`initial: optimal`: the rebound problem's coefficients are those of the same task with
    the optimum given as its start, and its planner shares the search planner's functions
    and solvers (no function is built twice)."""
    from planner.api import load_problem
    from tests.helpers import ROOT

    pr = load_problem(ROOT / "problems" / "robots" / "panda_payload_line.yaml", samples=20)
    planner = Planner(pr)
    r = run_pipeline(planner, PlanSettings())
    q0 = planner.initial_optimum()
    rebound = planner.rebound(q0)
    assert rebound.formulation is not planner.formulation
    assert rebound.formulation.kkt is planner.formulation.kkt  # the same symbolic functions
    assert rebound.solver.optimiser.ipopt is planner.solver.optimiser.ipopt  # the same solver
    task = pr.task.model_copy(update={"initial": pr.task.initial.model_copy(update={
        "optimal": False, "angles": list(np.degrees(pr.robot.theta(q0)))})})
    from planner.task.problem import build_problem

    given = build_problem(task, pr.text, pr.base_dir)
    np.testing.assert_allclose(rebound.problem.coefficients, given.coefficients, rtol=1e-12)
    again = run_pipeline(planner, PlanSettings())
    np.testing.assert_array_equal(again.Q, r.Q)


def test_a_closed_path_reports_its_cyclic_error_and_an_open_one_none(plans):
    r = plans["3_2"]
    assert r.problem.samples.closed
    # case 3.2 ends at the mirror elbow: th1 and th2 swap
    np.testing.assert_allclose(np.degrees(r.theta[-1]), [-45, 45, 90], atol=1e-6)
    assert r.cyclic_error == pytest.approx(np.linalg.norm(r.Q[-1] - r.Q[0]))
    assert r.cyclic_error > 1.0
    open_path = plan(problem_from(planar_task(path={"coordinates": ["x", "y"], "time": [0, 1], "samples": 10,
                                                    "line": {"start": [1.2, 0.6], "end": [1.5, 0.3]}})))
    assert open_path.cyclic_error is None


def test_cyclic_true_makes_case_3_2_end_where_it_starts():
    from planner.diagnostics import NoteKind

    pr = patent("3_2")
    task = pr.task.model_copy(update={"redundancy": pr.task.redundancy.model_copy(update={"cyclic": True})})
    from planner.task.problem import build_problem

    r = plan(build_problem(task, pr.text, pr.base_dir))
    assert r.cyclic_error is not None and r.cyclic_error <= 1e-6
    assert r.worst_task_error <= 1e-9 and r.max_joint_step <= pr.options.max_step * (1 + 1e-9)
    (note,) = r.notes_of(NoteKind.CYCLIC)
    assert note.data["after"] <= 1e-6 < note.data["before"]
    # samples that give way are listed as fallback; the rest stay stationary
    ok = np.setdiff1d(np.arange(len(r.Q)), r.fallback)
    assert r.residual_rel[ok].max() <= 1e-8


def test_a_repeated_cyclic_plan_returns_to_the_same_joints_every_cycle():
    pr = patent("3_2", samples=100)
    red = pr.task.redundancy.model_copy(update={"cyclic": True})
    task = pr.task.model_copy(update={"redundancy": red, "path": pr.task.path.model_copy(update={"repeat": 3})})
    from planner.task.problem import build_problem

    rep = build_problem(task, pr.text, pr.base_dir)
    assert rep.samples.N == 3 * 99 + 1 and rep.samples.t[-1] == pytest.approx(3 * 4 * np.pi)
    r = plan(rep)
    for c in range(4):
        np.testing.assert_array_equal(r.Q[c * 99], r.Q[0])
    assert r.worst_task_error <= 1e-9


def test_repeating_a_plan_that_does_not_close_is_exit_1():
    pr = patent("3_2", samples=60)
    task = pr.task.model_copy(update={"path": pr.task.path.model_copy(update={"repeat": 2})})
    from planner.task.problem import build_problem

    with pytest.raises(PlanningError, match="redundancy.cyclic"):
        plan(build_problem(task, pr.text, pr.base_dir))


def test_an_open_path_cannot_repeat():
    d = planar_task()
    d["path"] = {**d["path"], "repeat": 2}
    with pytest.raises(InputError, match="closed") as info:
        problem_from(d)
    assert info.value.field == "path.repeat"


def test_a_cyclic_circle_of_two_turns_returns_to_the_same_joints_each_turn():
    d = planar_task(path={"coordinates": ["x", "y"], "time": [0, 8], "samples": 81,
                          "circle": {"center": [1.6, 0.3], "radius": 0.3, "turns": 2}},
                    redundancy={"cyclic": True, "tasks": [{"criterion": "gravity"}]})
    pr = problem_from(d)
    assert pr.options.repeat == 2 and pr.samples.N == 81 and pr.samples.t[-1] == pytest.approx(8.0)
    r = plan(pr)
    np.testing.assert_array_equal(r.Q[40], r.Q[0])
    np.testing.assert_array_equal(r.Q[80], r.Q[0])
    assert r.worst_task_error <= 1e-9


def test_the_manifold_sweep_leaves_out_reversed_orientations():
    """The task rows of a full orientation vanish at a half turn about the frame's axis too: a
    sweep node there (a Panda pose at s_0 with a lower gravity cost than any true optimum) is no
    configuration of the task, and the sweep leaves it out."""
    import dataclasses

    from planner.api import load_problem
    from planner.planning import planner_for
    from planner.solve.globalsearch import sweep_manifold
    from tests.helpers import ROOT

    pr = load_problem(ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml")
    sub = dataclasses.replace(pr, samples=pr.samples.take(slice(0, 1)))
    (nodes,) = sweep_manifold(Planner(sub, planner_for(pr).formulation).formulation, grid=60, seeds=2)
    e_pos, e_rot = pr.task_errors(nodes, np.zeros(len(nodes), dtype=int))
    assert len(nodes) > 5 and max(e_pos.max(), e_rot.max()) < 1e-9


@pytest.mark.parametrize("samples", [100, 200])
def test_where_the_global_optimums_branch_folds_the_plan_follows_the_branch_of_least_summed_criterion(samples):
    """The Panda pose line under payload_gravity: the branch of the global optimum at s_0 ends
    in a fold near t = 0.7 s (the per-sample optimum lies on another branch, beyond max_step);
    the next optimum's branch reaches the end regularly with less criterion summed over the
    samples. The plan follows that branch at every sampling, and says why. Checked against the
    plan from the global optimum given as the start (its jump spread by the window NLP), in the
    same scales."""
    import functools

    from planner.studies.endtoend import _with_criterion
    from planner.task.load import load_problem
    from planner.task.schema import Initial
    from tests.helpers import ROOT

    task = ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"
    over = functools.partial(_with_criterion, criterion="payload_gravity")
    pr = load_problem(task, samples=samples, overrides=over)
    r = plan(pr)
    note = next(n for n in r.notes if n.kind is NoteKind.INITIAL_OPTIMAL)
    assert note.data["ended"] == "fold" and note.data["value"] > note.data["global_value"], note.text
    fold_time = note.data["ended_time"]
    assert 0.6 < fold_time < 0.8
    assert r.status.value == "optimal" and not r.switched and r.worst_task_error < 1e-9
    best = planner_for(pr).initial_search().q
    start = Initial(angles=np.degrees(best).tolist(), tolerance=1e-6)
    folded = plan(load_problem(task, samples=samples,
                               overrides=lambda t: over(t).model_copy(update={"initial": start})))
    assert np.abs(folded.Q[0] - best).max() < 1e-6 and folded.status.value != "optimal"  # the jump spread
    form = planner_for(pr).formulation
    assert form.top_costs(r.Q, pr.params).sum() < form.top_costs(folded.Q, pr.params).sum()


def test_a_start_where_the_criterion_is_singular_everywhere_is_a_planning_error():
    """The planar arm's tip at its base: every configuration that reaches it folds the arm, where
    the end-effector mass (J M^-1 J^T)^-1 is not finite; the search says so instead of failing
    inside an eigen-decomposition (found by the CLI property test)."""
    d = {"robot": {"model": "planar3r", "joint_coordinates": "relative"},
         "path": {"coordinates": ["x", "z"], "time": [0, 1], "samples": 1, "point": [0.0, 0.0]},
         "initial": "optimal", "redundancy": {"tasks": [{"criterion": "ee_mass"}]}, "timing": {"method": "none"}}
    with pytest.raises(PlanningError, match="not finite"):
        plan(problem_from(d))
