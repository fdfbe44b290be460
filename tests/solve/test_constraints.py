"""Inequality constraints behind one protocol: the problem's constraints come from the registry,
the NLPs take their boxes and rows, and each constraint names the samples it holds."""

from __future__ import annotations

import numpy as np

from planner.planning import plan, planner_for
from planner.planning.avoidance import clearance_function
from planner.solve import constraints as cs
from planner.solve.transcription import box_of
from planner.task.load import load_problem
from tests.helpers import PATENT, patent


def test_the_registry_gives_every_problem_its_joint_limits_and_obstacles_their_clearance():
    free = cs.constraints_of(patent("3_2"))
    assert [c.name for c in free] == ["joint_limits"]
    post = cs.constraints_of(load_problem(PATENT.parent / "obstacles" / "case_3_2_post.yaml"))
    assert [c.name for c in post] == ["joint_limits", "clearance"]
    assert post[1].rows() is not None and post[0].rows() is None and post[1].box() is None


def test_joint_limits_hold_the_samples_at_a_bound(plans):
    r = plans["3_1"]
    limits = cs.JointLimits(r.problem.robot.bounds)
    idx = np.arange(len(r.Q))
    held = limits.active(r.Q, idx)
    np.testing.assert_array_equal(held, np.flatnonzero(r.active_limits.any(axis=1)))
    lo, hi = limits.box()
    assert np.all(r.Q[held] <= hi + 1e-7) and np.all(r.Q[held] >= lo - 1e-7)


def test_a_clearance_constraint_names_the_samples_an_obstacle_holds():
    pr = load_problem(PATENT.parent / "obstacles" / "case_3_1_post.yaml")
    r = plan(pr)
    g = cs.Clearance(clearance_function(planner_for(pr).rebound(r.Q[0]), None))
    active = g.active(r.Q, np.arange(len(r.Q)))
    assert set(r.held_by_obstacle) <= set(active.tolist()) and len(active) >= len(r.held_by_obstacle) > 10
    # the rows (capsules against spheres along the post's axis, at most its distance) may be
    # below 0 at held samples solved on the exact distance; the capsules themselves keep the margin
    assert np.all(g.values(r.Q) >= -1e-3)
    assert pr.scene.clearance(r.Q, remembered=False).distance.min() >= pr.margin - 1e-9


def test_a_registered_box_constraint_reaches_the_nlps(monkeypatch):
    pr = patent("3_2")
    lo, hi = pr.robot.bounds.lower.copy(), pr.robot.bounds.upper.copy()
    tight = (np.full(pr.n, -1.0), np.full(pr.n, 2.0))

    class Box:
        name = "box"

        def box(self):
            return tight

        def rows(self):
            return None

        def active(self, Q, idx):
            return idx[((Q[idx] <= tight[0] + 1e-7) | (Q[idx] >= tight[1] - 1e-7)).any(axis=1)]

    monkeypatch.setitem(cs.CONSTRAINTS, "box", lambda problem: Box())
    constraints = cs.constraints_of(pr)
    assert [c.name for c in constraints] == ["joint_limits", "box"]
    blo, bhi = box_of(planner_for(pr).formulation, constraints)
    np.testing.assert_array_equal(blo, np.maximum(lo, -1.0))
    np.testing.assert_array_equal(bhi, np.minimum(hi, 2.0))
    stacked = cs.stacked_rows(constraints)
    assert stacked is None  # boxes only: no rows


def test_rows_of_several_constraints_are_stacked():
    import casadi as ca

    q = ca.SX.sym("q", 2)
    a = cs.Clearance(ca.Function("a", [q], [q[0] - 1]))
    b = cs.Clearance(ca.Function("b", [q], [ca.vertcat(q[1], q[0] + q[1])]))
    f = cs.stacked_rows([a, b])
    np.testing.assert_allclose(np.asarray(f([3.0, 4.0])).ravel(), [2.0, 4.0, 7.0])
    assert cs.stacked_rows([a]) is a.function
