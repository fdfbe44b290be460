"""An exact-geometry per-sample reference for plans among obstacles.

At every sample, scipy's SLSQP minimises the top level's objective (its objective plus
squared tracking residuals, `Formulation.top_cost`) subject to the task rows e(q; p_k) = 0,
the joint limits, and d_m(q) >= margin for every checked pair m that comes within
`NEAR` of the margin at the plan's configuration, d_m measured by coal on the collision
geometry itself; SLSQP differentiates the distances by finite differences (not by the
witness points the planner uses). It starts from the plan's configuration (its own branch),
so it is the per-sample constrained optimum next to the plan: what a per-sample optimiser
on the exact geometry (Drake's IK with a minimum-distance constraint, a hard QP barrier)
reaches there.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from planner.planning import planner_for

NEAR = 0.05  # m: pairs farther than margin + this from the plan's configuration get no constraint
SLSQP_TOL = 1e-12
FD_STEP = 1e-7  # rad: SLSQP's finite-difference step of the distances


class ExactReference(NamedTuple):
    total: float  # sum_k of the reference's top cost
    plan_total: float  # the plan's, in the same units
    worse: int  # samples where the plan's top cost is above the reference's by more than 1e-9 relative
    failed: int  # samples SLSQP did not solve (their plan's cost counted instead)


def exact_reference(result: Any) -> ExactReference:
    """The per-sample exact-geometry reference of `result` (module docstring)."""
    pr = result.problem
    form = planner_for(pr).formulation
    scene = pr.scene
    cost = ca.Function("c", [form.q, form.p], [form.top_cost(form.q, form.p), ca.gradient(
        form.top_cost(form.q, form.p), form.q)])
    rows = ca.Function("e", [form.q, form.p], [form.e, ca.jacobian(form.e, form.q)])
    lo, hi = pr.robot.bounds.nlp_box()
    total = plan_total = 0.0
    worse = failed = 0
    for k, q0 in enumerate(result.Q):
        p = pr.params[k]
        own = float(cost(q0, p)[0])
        plan_total += own
        near = [m for m, d in enumerate(scene.pair_distances(q0).values()) if d < pr.margin + NEAR]
        cons = [{"type": "eq", "fun": lambda q, p=p: np.asarray(rows(q, p)[0]).ravel(),
                 "jac": lambda q, p=p: np.asarray(rows(q, p)[1])}]
        if near:
            cons.append({"type": "ineq", "fun": lambda q, near=near: _distances(scene, q, near) - pr.margin})
        res = minimize(lambda q, p=p: tuple(np.asarray(v).ravel() for v in cost(q, p)), q0, jac=True,
                       method="SLSQP", bounds=list(zip(lo, hi, strict=True)), constraints=cons,
                       options={"ftol": SLSQP_TOL, "maxiter": 200, "eps": FD_STEP})
        ok = res.success and np.abs(np.asarray(rows(res.x, p)[0])).max() < 1e-9 and (
            not near or _distances(scene, res.x, near).min() >= pr.margin - 1e-9)
        ref = float(cost(res.x, p)[0]) if ok else own
        failed += not ok
        worse += own > ref + 1e-9 * max(1.0, abs(ref))
        total += min(ref, own)
    return ExactReference(total, plan_total, worse, failed)


def _distances(scene: Any, q: np.ndarray, pairs: list[int]) -> np.ndarray:
    """coal's distances of the checked pairs `pairs` at q [m]."""
    robot = scene.robot
    pin.updateGeometryPlacements(robot.model, scene.data, scene.geom, scene.gdata, robot.pin_q(q))
    return np.array([pin.computeDistance(scene.geom, scene.gdata, m).min_distance for m in pairs])
