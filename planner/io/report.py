"""Quantities reported along a plan: every applicable criterion, task values, link points."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.criteria import CATALOGUE, make_criterion
from planner.errors import PlannerError
from planner.task.problem import Problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CriterionSeries:
    name: str
    unit: str
    sense: str
    values: np.ndarray  # N


def task_params(problem: Problem, name: str) -> dict:
    """Parameters the task gives criterion `name` (its first use), in SI; else {}."""
    for lv in problem.levels:
        for t in lv.objectives + lv.directs:
            if t.bound.name == name:
                crit = t.bound.criterion
                out = {k: v for k, v in crit.values.items() if v is not None}
                out["sense"] = crit.sense
                return out
    return {}


def evaluate_catalogue(problem: Problem, Q: np.ndarray, names: list[str] | None = None) -> dict[str, CriterionSeries]:
    """Every catalogue criterion that applies to the robot, along the rows of Q.

    Criteria the task uses keep the task's parameters; the others use their
    defaults. Criteria that cannot apply (joint_limits without finite limits)
    are left out.
    """
    out: dict[str, CriterionSeries] = {}
    for name in names or list(CATALOGUE):
        try:
            crit = make_criterion(name, task_params(problem, name))
            b = crit.bind(problem.ctx)
            out[name] = CriterionSeries(name, crit.unit, crit.sense, b.values(Q))
        except PlannerError as exc:
            log.debug("criterion %s not evaluated: %s", name, exc)
    return out


def task_values(problem: Problem, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """y (N x m) and y_desired (N x m) in the rows' order.

    Position rows in m, phi in rad; orientation `full` as rotation vectors
    log3(R_d(s_0)^T R) relative to the first desired orientation (absolute
    rotation vectors flip sign at half turns, such as a tool pointing down);
    orientation `axis` as the components of the frame axis along the two
    directions perpendicular to the desired one (desired 0).
    """
    import pinocchio as pin

    ts = problem.taskspace
    smp = problem.samples
    pos, phi, Rs = ts.values(Q)
    cols_y = [pos]
    cols_d = [smp.positions]
    if ts.spec.has_phi and smp.phi is not None:
        cols_y.append(phi[:, None])
        cols_d.append(smp.phi[:, None])
    if ts.spec.orientation == "full" and smp.rotations is not None:
        R0 = smp.rotations[0]
        cols_y.append(np.array([pin.log3(R0.T @ R) for R in Rs]))
        cols_d.append(np.array([pin.log3(R0.T @ R) for R in smp.rotations]))
    elif ts.spec.orientation == "axis":
        P = problem.params
        k0 = len(ts.spec.positions)
        a = Rs[:, :, {"x": 0, "y": 1, "z": 2}[ts.spec.axis]]
        b1, b2 = P[:, k0 : k0 + 3], P[:, k0 + 3 : k0 + 6]
        cols_y.append(np.stack([np.einsum("ki,ki->k", b1, a), np.einsum("ki,ki->k", b2, a)], axis=1))
        cols_d.append(np.zeros((len(Q), 2)))
    return np.hstack(cols_y), np.hstack(cols_d)


def link_points(problem: Problem, Q: np.ndarray) -> np.ndarray:
    """World positions of every joint origin and the task frame: N x (n + 1) x 3."""
    sym = problem.sym
    pts = [sym._oMi[j.pin_id].p for j in problem.robot.joints] + [problem.taskspace.pose.p]
    f = ca.Function("pts", [sym.q], [ca.horzcat(*pts)]).map(len(Q))
    A = np.array(f(Q.T))  # 3 x (n+1)*N
    return A.reshape(3, len(Q), len(pts)).transpose(1, 2, 0)
