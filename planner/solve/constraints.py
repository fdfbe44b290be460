"""Inequality constraints on one configuration, behind one protocol.

A constraint is a small object with one job (mink's `limits/` is the model): it
gives the rows every solve stage imposes and tells at which samples it holds the
optimum. Two kinds of row exist:

- a *box* on q itself, lower <= q <= upper (joint limits): the NLPs take it as
  variable bounds, the continuation's active set and the per-sample optimiser as
  bounds on the joints;
- *rows* c(q) >= 0 given as a CasADi function of q (clearance): the NLPs impose
  them at every free sample and at the midpoint of every step, the continuation
  follows one that becomes active (`planner.solve.clearance`);
- *sample rows* b(q; p) >= 0 of the sample's parameters p (a tolerance region's
  bounds about the sample's target): the NLPs and the per-sample optimiser impose
  them at every free sample, the continuation holds the active ones as equalities
  (`planner.solve.active_set`).

Where a constraint is active the stationarity condition holds with respect to it
(KKT), and `active` names the samples: the plan reports them as held by it. A new
constraint is one class implementing `Inequality` and one
`register_constraint` of the factory that makes it for a problem: `constraints_of(problem)`
is what the per-sample optimiser, the continuation's active set and the NLPs start from.
The obstacle pass refines the clearance rows along a plan (a URDF robot's cover rows near
it) into a `Clearance` of its own.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from planner import tolerances
from planner.model.limits import JointBounds
from planner.numerics.codegen import NumpyFunction
from planner.task.problem import Problem


class Inequality(Protocol):
    """A family of inequality rows on one configuration q (n)."""

    @property
    def name(self) -> str:
        """What the plan's reports call the constraint."""

    def box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds on q itself (-inf / +inf where none), or None where the constraint has rows."""

    def rows(self) -> ca.Function | None:
        """q -> rows that must be >= 0, or None where the constraint is a box."""

    def sample_rows(self) -> ca.Function | None:
        """(q, p) -> rows that must be >= 0 at a sample of parameters p (`Problem.params` row), or
        None where the rows do not depend on the sample."""

    def active(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """The samples of idx (of the plan Q, N x n) where the constraint holds the optimum."""


@dataclass(frozen=True)
class JointLimits:
    """lower <= q <= upper, the robot's joint bounds (the limits used by the plan)."""

    bounds: JointBounds
    name: str = "joint_limits"

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.bounds.lower, self.bounds.upper

    def rows(self) -> None:
        return None

    def sample_rows(self) -> None:
        return None

    def active(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """A joint within `tolerances.AT_LIMIT` of its bound holds the sample."""
        return idx[(self.bounds.side(Q[idx]) != 0).any(axis=1)]

    def sides(self, Q: np.ndarray) -> np.ndarray:
        """N x n: -1 / +1 where a joint sits at its lower / upper bound, else 0."""
        return np.asarray(self.bounds.side(Q))


@dataclass(frozen=True)
class Clearance:
    """g(q) >= floor: the smooth minimum of the clearance rows (distance minus the margin kept),
    one row per configuration. `floor` (N, <= 0): where the rows may go below zero (a URDF
    robot's cover calibrated against its links); None for zero everywhere."""

    function: ca.Function
    floor: np.ndarray | None = None
    name: str = "clearance"

    def box(self) -> None:
        return None

    def rows(self) -> ca.Function:
        return self.function

    def sample_rows(self) -> None:
        return None

    def values(self, Q: np.ndarray) -> np.ndarray:
        """N: the row's value at every configuration of Q."""
        return np.asarray(self.function.map(len(Q))(Q.T)).min(axis=0, initial=np.inf)

    def active(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """The row active at the sample itself or at the midpoint of a step to or from it
        (the rows the NLPs impose), within `tolerances.CLEARANCE_ACTIVE` of its floor."""
        N = len(Q)
        f = np.zeros(N) if self.floor is None else self.floor
        at = self.values(Q) - f < tolerances.CLEARANCE_ACTIVE
        mid = self.values(0.5 * (Q[1:] + Q[:-1])) - np.maximum(f[1:], f[:-1]) < tolerances.CLEARANCE_ACTIVE
        held = at.copy()
        held[:-1] |= mid
        held[1:] |= mid
        return idx[held[idx]]


def stacked_rows(constraints: Sequence[Inequality]) -> ca.Function | None:
    """q -> the rows of every constraint that has rows, stacked (None where none has)."""
    functions = [f for f in (c.rows() for c in constraints) if f is not None]
    if not functions:
        return None
    if len(functions) == 1:
        return functions[0]
    q = ca.SX.sym("q", functions[0].size1_in(0))
    return ca.Function("inequalities", [q], [ca.vertcat(*(f(q) for f in functions))])


def stacked_sample_rows(constraints: Sequence[Inequality]) -> ca.Function | None:
    """(q, p) -> the sample rows of every constraint that has them, stacked (None where none has)."""
    functions = [f for f in (c.sample_rows() for c in constraints) if f is not None]
    if len(functions) <= 1:
        return functions[0] if functions else None
    q, p = ca.SX.sym("q", functions[0].size1_in(0)), ca.SX.sym("p", functions[0].size1_in(1))
    return ca.Function("sample_inequalities", [q, p], [ca.vertcat(*(f(q, p) for f in functions))])


ConstraintFactory = Callable[[Problem], "Inequality | None"]
CONSTRAINTS: dict[str, ConstraintFactory] = {}


def register_constraint(name: str, factory: ConstraintFactory) -> None:
    """Constraints of kind `name`: `factory(problem)` makes them (None where they do not apply)."""
    CONSTRAINTS[name] = factory


def constraints_of(problem: Problem) -> tuple[Inequality, ...]:
    """The inequality constraints of `problem`, in registration order."""
    return tuple(c for c in (make(problem) for make in CONSTRAINTS.values()) if c is not None)


def joint_limits_of(constraints: Sequence[Inequality]) -> JointLimits:
    """The joint limits among `constraints`."""
    return next(c for c in constraints if isinstance(c, JointLimits))


@dataclass(frozen=True, eq=False)
class ObstacleClearance:
    """The links' cover against every obstacle, one smooth minimum per configuration, less the
    margin (`CollisionScene.obstacle_function`, built on first use): the per-sample optimiser's
    clearance row, which it keeps no lower than at the previous sample."""

    problem: Problem
    name: str = "clearance"

    def box(self) -> None:
        return None

    def sample_rows(self) -> None:
        return None

    @functools.cache  # noqa: B019 - one function per constraint object, which lives with its problem
    def rows(self) -> ca.Function | None:
        pr = self.problem
        assert pr.scene is not None
        return pr.scene.obstacle_function(pr.sym, pr.margin, tolerances.CLEARANCE_SOFTNESS)

    def active(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        f = self.rows()
        return idx[:0] if f is None else Clearance(f).active(Q, idx)


@dataclass(frozen=True, eq=False)
class ToleranceBounds:
    """b(q; p) >= 0: the bounds of the path's tolerance region about each sample's target
    (`planner.model.tolerance`), rows named by `ToleranceRegion.bound_names`."""

    problem: Problem
    name: str = "tolerance"

    def box(self) -> None:
        return None

    def rows(self) -> None:
        return None

    @functools.cache  # noqa: B019 - one function per constraint object, which lives with its problem
    def sample_rows(self) -> ca.Function:
        pr = self.problem
        p = ca.SX.sym("p", pr.params.shape[1])
        b = pr.taskspace.region_bounds(p[: pr.taskspace.param_size])
        return ca.Function("tolerance", [pr.sym.q, p], [b])

    @property
    def names(self) -> list[str]:
        region = self.problem.taskspace.spec.tolerance
        return [] if region is None else region.bound_names

    def values(self, Q: np.ndarray, P: np.ndarray | None = None) -> np.ndarray:
        """N x rows: the bounds' rows at the configurations Q of the samples P (default: the
        problem's own)."""
        P = self.problem.params if P is None else P
        if not len(Q):
            return np.zeros((0, len(self.names)))
        return self._mapped(len(Q))(Q.T, P.T)[0].T.reshape(len(Q), -1)

    @functools.cache  # noqa: B019 - a few sample counts per problem, which the constraint lives with
    def _mapped(self, N: int) -> NumpyFunction:
        return NumpyFunction(self.sample_rows().map(N))

    def held(self, Q: np.ndarray) -> list[str]:
        """Per sample: the bounds active there, joined by '|' ('' where none is)."""
        at = self.values(Q) < tolerances.TOLERANCE_ACTIVE
        return ["|".join(n for n, a in zip(self.names, row, strict=True) if a) for row in at]

    def active(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """The samples of idx where a bound is within `tolerances.TOLERANCE_ACTIVE` of its limit."""
        return idx[(self.values(Q[idx], self.problem.params[idx]) < tolerances.TOLERANCE_ACTIVE).any(axis=1)]


def _tolerance_bounds(problem: Problem) -> ToleranceBounds | None:
    return ToleranceBounds(problem) if problem.taskspace.region is not None else None


def tolerance_of(constraints: Sequence[Inequality]) -> ToleranceBounds | None:
    """The tolerance region's bounds among `constraints` (None without a tolerance)."""
    return next((c for c in constraints if isinstance(c, ToleranceBounds)), None)


def _obstacle_clearance(problem: Problem) -> ObstacleClearance | None:
    return None if problem.scene is None or not problem.scene.specs else ObstacleClearance(problem)


register_constraint("joint_limits", lambda problem: JointLimits(problem.robot.bounds))
register_constraint("clearance", _obstacle_clearance)
register_constraint("tolerance", _tolerance_bounds)
