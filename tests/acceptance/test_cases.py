"""Acceptance: the patent's case studies and real-robot tasks, planned through the Python API."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from planner.planning import plan
from tests.helpers import planar_tip, problem_from

G = 9.81


@pytest.mark.parametrize("case", ["3_1", "3_2", "3_3", "3_4"])
def test_patent_cases_track_and_stay_stationary(plans, case):
    r = plans[case]
    assert r.worst_task_error <= 1e-9
    ok = np.setdiff1d(np.arange(len(r.Q)), r.fallback)
    assert len(ok) > len(r.Q) // 2
    assert r.residual_rel[ok].max(initial=0) <= 1e-8
    if case in ("3_3", "3_4"):
        # the kinematic function (M_11, c_22) is held constant where it is held
        assert np.abs(r.tracking_error[ok]).max() <= 1e-8 * max(1.0, abs(r.problem.levels[0].h_target[0]))
    assert len(r.sample_class) == len(r.Q) and set(r.sample_class) <= {"min", "max", "saddle", "degenerate", "none"}
    if case in ("3_1", "3_2"):
        assert r.sample_class.count("min") == len(r.Q)
    assert r.max_joint_step <= np.radians(5) + 1e-9


def test_case_3_3_holds_the_closed_form_inertia(plans):
    r = plans["3_3"]
    q = r.Q  # relative joints
    M11 = 40 + 30 * np.cos(q[:, 1]) + 10 * np.cos(q[:, 2]) + 10 * np.cos(q[:, 1] + q[:, 2])
    np.testing.assert_allclose(M11, 30.0, atol=1e-8)


def test_case_3_4_holds_the_closed_form_compliance(plans):
    th = plans["3_4"].theta
    c22 = 10 * (np.cos(th) ** 2).sum(axis=1)
    np.testing.assert_allclose(c22, 10.0, atol=1e-8)


def _per_sample_reference(problem) -> float:
    """Minimise L = (5 g cos th3)^2 subject to the tip at every sample (SLSQP, warm start)."""
    th = np.radians([45.0, -45.0, 90.0])
    total = 0.0
    for y in problem.samples.positions:
        res = minimize(lambda x: (5 * G * np.cos(x[2])) ** 2, th,
                       jac=lambda x: np.array([0, 0, -50 * G**2 * np.cos(x[2]) * np.sin(x[2])]),
                       constraints=[{"type": "eq", "fun": lambda x, y=y: planar_tip(x) - y,
                                     "jac": lambda x: np.vstack([-np.sin(x), np.cos(x)])}],
                       method="SLSQP", options={"ftol": 1e-12, "maxiter": 200})
        th = res.x
        total += res.fun
    return total


def test_case_3_2_close_to_per_sample_reference(plans):
    r = plans["3_2"]
    ref = _per_sample_reference(r.problem)
    got = r.integrated("gravity")
    assert got <= 1.02 * ref
    assert np.degrees(r.max_joint_step) <= 5 + 1e-6
    # the fold where links 1 and 2 align is reported, not hidden
    assert r.status == "fallback" and r.fallback


def _panda_task(tasks, *, coords_only=False, N=100):
    d = {
        "robot": {"model": "panda"},
        "path": {"coordinates": ["x", "y", "z"], "time": [0, 3], "samples": N,
                 "line": {"start": [0.45, -0.25, 0.45], "end": [0.45, 0.25, 0.35]}},
        "initial": "optimal",
        "redundancy": {"tasks": tasks},
        "timing": {"method": "none"},
    }
    if not coords_only:
        d["path"].update({"orientation": "full", "rpy": [180, 0, 0]})
    return d


def test_panda_pose_line_gravity():
    r = plan(problem_from(_panda_task([{"criterion": "gravity"}])))
    rob = r.problem.robot
    assert r.problem.r == 1 and r.form == "cofactor"
    assert r.worst_task_error <= 1e-9
    assert r.worst_residual <= 1e-8
    assert np.all(rob.lower - 1e-9 <= r.Q) and np.all(rob.upper + 1e-9 >= r.Q)
    assert set(r.sample_class) == {"min"}


def test_panda_position_two_levels_keeps_level_one():
    one = plan(problem_from(_panda_task([{"criterion": "gravity"}], coords_only=True)))
    two = plan(problem_from(_panda_task([{"criterion": "gravity"}, {"criterion": "posture", "priority": 2}],
                                        coords_only=True)))
    assert two.problem.r == 4 and two.form == "multiplier"
    assert two.worst_task_error <= 1e-9
    slack = two.problem.options.slack
    assert two.level_integrals[0] <= one.level_integrals[0] * (1 + slack) + 1e-12
    # and level 2 was optimised: not worse than where level 1 alone left it
    post = two.problem.levels[1].objectives[0].bound
    assert post.values(two.Q).sum() <= post.values(one.Q).sum() + 1e-9
