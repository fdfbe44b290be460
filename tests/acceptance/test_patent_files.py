"""Every patent case file's numbers equal the closed forms its comment states:
tip points from the initial angles, initial criterion values, the case 3.5 / 3.6 point."""

from __future__ import annotations

import numpy as np
import pytest

from planner.criteria import make_criterion
from tests.helpers import patent, planar_tip

Y_35 = (1 + np.sqrt(7)) / np.sqrt(2)


@pytest.mark.parametrize("case,theta0,tip0", [
    ("3_1", [90, -45, 45], [np.sqrt(2), 1.0]),
    ("3_2", [45, -45, 90], [np.sqrt(2), 1.0]),
    ("3_3", [60, -60, 60], [1.5, np.sqrt(3) / 2]),
    ("3_4", [90, 0, -90], [1.0, 0.0]),
])
def test_initial_angles_put_the_tip_on_the_stated_point(case, theta0, tip0):
    pr = patent(case)
    th = np.radians(theta0)
    np.testing.assert_allclose(planar_tip(th), tip0, atol=1e-12)
    np.testing.assert_allclose(np.cumsum(pr.q_start), th, atol=1e-12)  # absolute angles of the file's start
    first = pr.samples.positions[0]
    tol = 0.0100001 if case == "3_1" else 1e-12  # 3.1: y_d = 1.01, the pressed surface
    np.testing.assert_allclose(first, tip0, atol=tol)


def test_case_3_3_and_3_4_start_at_the_stated_values():
    pr = patent("3_3")
    assert pr.levels[0].directs[0].bound.target == pytest.approx(30.0, abs=1e-12)  # M_11(theta_0)
    pr = patent("3_4")
    assert pr.levels[0].directs[0].bound.target == pytest.approx(10.0, abs=1e-12)  # c_22(theta_0)


@pytest.mark.parametrize("case", ["3_5", "3_6"])
def test_cases_3_5_and_3_6_put_the_tip_where_the_patent_does(case):
    pr = patent(case)
    np.testing.assert_allclose(pr.samples.positions[0], [0.0, Y_35], atol=1e-15)
    # the patent's elbow-up optimum of case 3.5 reaches that point
    np.testing.assert_allclose(planar_tip(np.radians([90, 52.09, 127.91])), [0.0, Y_35], atol=2e-4)


def test_case_3_5_optimum_is_the_patents():
    from planner.planning import plan

    r = plan(patent("3_5"))
    np.testing.assert_allclose(np.degrees(r.theta[0]), [90, 52.09, 127.91], atol=0.01)
    assert r.sample_class[0] == "min"
    sens = make_criterion("sensitivity", {"joint_errors": list(np.radians([5, 1, 1])), "weights": [0, 1]})
    assert sens.bind(r.problem.ctx).value(r.Q[0]) < 1e-20
