"""What every criterion shares: parameters, validation, binding to a task.

A criterion is a function L(q) to minimise or maximise, or a function h(q) to
track. It is written once, as a CasADi expression of the
quantities in `Context` (all in the user's coordinates theta); numeric values
and gradients come from the same expression, so they cannot disagree.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Literal

import casadi as ca
import numpy as np

from planner.errors import CriterionParameterError, NotApplicableError, UnknownNameError, shown
from planner.model.collision import CollisionScene
from planner.model.robots import Robot
from planner.model.symbolic import SymbolicModel, UserQuantities
from planner.model.taskspace import TaskSpace
from planner.numerics import spd
from planner.numerics.cache import FunctionCache

Sense = Literal["min", "max", "track"]
Length = Literal["n", "m", "scalar", "entry", "joint", "choice", "names"]


@dataclass(frozen=True)
class Param:
    """One criterion parameter. `length` is n (per joint), m (per task row) or scalar."""

    name: str
    length: Length
    unit: str
    doc: str
    default: Any = None
    angle: bool = False  # converted from the task file's angle unit
    positive: bool = False  # every entry must be > 0
    nonnegative: bool = False
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Context:
    """Symbolic quantities a criterion may use (user coordinates theta)."""

    robot: Robot
    sym: SymbolicModel
    user: UserQuantities
    task: TaskSpace
    q0: np.ndarray  # initial configuration, model coordinates
    scene: CollisionScene | None = None  # the task's environment (obstacles), if it has one

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def m(self) -> int:
        return self.task.m

    @cached_property
    def J(self) -> ca.SX:
        """Task Jacobian in user coordinates, m x n."""
        return self.task.jacobian @ self.user.S

    @cached_property
    def Jv(self) -> ca.SX:
        """Linear Jacobian of the task frame origin, 3 x n, user coordinates."""
        return ca.jacobian(self.task.pose.p, self.sym.q) @ self.user.S

    @cached_property
    def M(self) -> ca.SX:
        return self.user.M

    @cached_property
    def G(self) -> ca.SX:
        return self.user.G

    @cached_property
    def M_factors(self) -> spd.LDL:
        """LDL^T factors of M (the mass matrix is positive definite)."""
        return spd.ldl(self.M)

    @cached_property
    def Minv_JT(self) -> ca.SX:
        return spd.solve(self.M_factors, self.J.T)

    @cached_property
    def Lambda_inv(self) -> ca.SX:
        """Inverse end-effector mass matrix J M^-1 J^T (m x m)."""
        A = self.J @ self.Minv_JT
        return 0.5 * (A + A.T)

    def value_at_q0(self, expr: ca.SX) -> float:
        return float(ca.Function("v0", [self.sym.q], [expr])(self.q0))


class Criterion(ABC):
    """Base of the catalogue. Subclasses set the class attributes and `expression`."""

    name: ClassVar[str]
    summary: ClassVar[str]
    formula: ClassVar[str]
    unit: ClassVar[str]
    params: ClassVar[tuple[Param, ...]] = ()
    default_sense: ClassVar[Sense] = "min"
    senses: ClassVar[tuple[Sense, ...]] = ("min",)
    needs_masses: ClassVar[bool] = False  # its formula has M(q) or G(q): the robot must have link masses

    def __init__(self, **values: Any) -> None:
        known = {p.name for p in self.params}
        unknown = set(values) - known - {"sense"}
        if unknown:
            raise UnknownNameError(
                f"parameter of criterion {self.name!r}", sorted(unknown)[0], sorted(known | {"sense"})
            )
        self.values: dict[str, Any] = {p.name: values.get(p.name, p.default) for p in self.params}
        sense = values.get("sense")
        self.sense: Sense = self._resolve_sense(sense)
        for p in self.params:
            self._check_sign(p)

    # ---- parameters ------------------------------------------------------------
    def _resolve_sense(self, sense: str | None) -> Sense:
        s = sense or self.default_sense
        if s not in self.senses:
            raise CriterionParameterError(self.name, "sense", f"must be one of {list(self.senses)}, got {s!r}")
        return s  # type: ignore[return-value]

    def _check_sign(self, p: Param) -> None:
        v = self.values[p.name]
        if v is None or p.length in ("choice", "joint", "entry", "names"):
            if p.choices and v is not None and v not in p.choices:
                raise CriterionParameterError(self.name, p.name, f"must be one of {list(p.choices)}, got {v!r}")
            return
        arr = self._floats(p.name, v)
        if not np.all(np.isfinite(arr)):
            raise CriterionParameterError(self.name, p.name, "values must be finite numbers")
        if p.positive and np.any(arr <= 0):
            raise CriterionParameterError(self.name, p.name, f"every value must be > 0, got {arr.tolist()}")
        if p.nonnegative and np.any(arr < 0):
            raise CriterionParameterError(self.name, p.name, f"every value must be >= 0, got {arr.tolist()}")

    def _floats(self, name: str, v: Any) -> np.ndarray:
        """A number or a flat list of numbers as a float array (booleans and text are mistakes)."""
        items = list(np.ravel(v)) if isinstance(v, np.ndarray) else v if isinstance(v, (list, tuple)) else [v]
        if not all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                   for x in items):
            raise CriterionParameterError(self.name, name, f"expected a number or a list of numbers, got {shown(v)}")
        return np.atleast_1d(np.asarray(v, dtype=float))

    def vector(self, ctx: Context, name: str, fill: float | None = None) -> np.ndarray | None:
        """Parameter `name` as a float vector of its declared length, validated."""
        p = next(p for p in self.params if p.name == name)
        v = self.values[name]
        size = {"n": ctx.n, "m": ctx.m, "scalar": 1}[p.length]
        if v is None:
            return None if fill is None else np.full(size, float(fill))
        arr = self._floats(name, v)
        if arr.shape != (size,):
            what = {
                "n": f"one per joint ({', '.join(ctx.robot.joint_names)})",
                "m": f"one per task row ({', '.join(ctx.task.spec.labels)})",
                "scalar": "a single number",
            }[p.length]
            raise CriterionParameterError(self.name, name, f"expected {size} values, {what}; got {arr.size}")
        return arr

    def scalar(self, name: str) -> float:
        return float(self.values[name])

    # ---- the criterion ------------------------------------------------------------
    @abstractmethod
    def expression(self, ctx: Context) -> ca.SX:
        """L(q) (or h(q) when tracked) as a CasADi expression of ctx.sym.q."""

    def target(self, ctx: Context, expr: ca.SX) -> float:
        """Desired value h_d of a tracked criterion (default: value at q0)."""
        v = self.values.get("value")
        return ctx.value_at_q0(expr) if v is None else float(v)

    def uses_start(self) -> bool:
        """Whether the expression itself depends on the initial configuration ctx.q0."""
        return False

    def bind(self, ctx: Context) -> BoundCriterion:
        if self.needs_masses and ctx.robot.massless_links:
            links = ctx.robot.massless_links
            raise NotApplicableError(self.name, "criterion", (
                f"it needs the links' masses, and the robot file gives none for {', '.join(links)} (no <inertial>): "
                "add them to the file, or choose a criterion that needs no masses (manipulability, "
                "mechanical_advantage, velocity_ratio, sensitivity, compliance, joint_limits, posture)"))
        expr = self.expression(ctx)
        return BoundCriterion(self, expr, ctx)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "summary": self.summary,
            "formula": self.formula,
            "unit": self.unit,
            "sense": self.default_sense,
            "senses": list(self.senses),
            "params": [
                {"name": p.name, "length": p.length, "unit": p.unit, "doc": p.doc, "default": p.default}
                for p in self.params
            ],
        }


@dataclass
class BoundCriterion:
    """A criterion bound to a robot and task: expression, sense, target, numerics."""

    criterion: Criterion
    expr: ca.SX
    ctx: Context
    _fn: ca.Function | None = field(default=None, repr=False)
    _cache: FunctionCache = field(default_factory=FunctionCache, repr=False, compare=False)  # mapped values by N

    @property
    def name(self) -> str:
        return self.criterion.name

    @property
    def sense(self) -> Sense:
        return self.criterion.sense

    @cached_property
    def target(self) -> float | None:
        return self.criterion.target(self.ctx, self.expr) if self.sense == "track" else None

    @cached_property
    def function(self) -> ca.Function:
        q = self.ctx.sym.q
        return ca.Function(self.name, [q], [self.expr, ca.gradient(self.expr, q)])

    def value(self, q: np.ndarray) -> float:
        return float(self.function(q)[0])

    @cached_property
    def _value_fn(self) -> ca.Function:
        return ca.Function("v", [self.ctx.sym.q], [self.expr])

    def values(self, Q: np.ndarray) -> np.ndarray:
        """Value at every row of Q (N x n), vectorised with map."""
        f = self._cache.mapped(self._value_fn, len(Q))
        return f(np.asarray(Q).T)[0].ravel()

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """dL/dq in model coordinates."""
        return np.array(self.function(q)[1]).ravel()


def as_entry(criterion: str, value: Sequence[int] | None, m: int) -> tuple[int, int] | None:
    if value is None:
        return None
    ok = isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
    if not ok or not all(isinstance(v, (int, float)) and float(v).is_integer() and 1 <= int(v) <= m for v in value):
        raise CriterionParameterError(criterion, "entry", f"expected [i, j] with 1 <= i, j <= {m}, got {value}")
    return int(value[0]) - 1, int(value[1]) - 1


def as_mapping(values: Mapping[str, Any] | None) -> dict[str, Any]:
    return dict(values or {})


def make_context(robot: Robot, spec, q0: np.ndarray, frame: str | None = None,
                 sym: SymbolicModel | None = None, axis_reference: np.ndarray | None = None,
                 scene: CollisionScene | None = None) -> Context:
    """Context for `robot` with task rows `spec` (a TaskSpaceSpec) at initial q0, among `scene`'s
    obstacles."""
    sym = sym or SymbolicModel(robot)
    task = TaskSpace(sym, spec, frame, axis_reference=axis_reference)
    return Context(robot=robot, sym=sym, user=sym.user(frame), task=task, q0=np.asarray(q0, dtype=float),
                   scene=scene)
