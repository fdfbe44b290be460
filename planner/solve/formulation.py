"""Per-sample symbolic pieces of a problem, built once and shared by every stage.

Symbols: q (n), p (per-sample task parameters), hd (targets of the top level's
direct functions), lam (multipliers). The top level's hard rows are
- cofactor form:   [h - hd; Phi],  Phi = N([J; dh/dq]) dL/dtheta      (k + 1 rows)
- multiplier form: [h - hd; dL/dq - [de/dq; dh/dq]^T lam]             (k + n rows)
. The continuation always uses the multiplier (KKT) form, whose
solutions are exactly the stationary points of either form.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple, TypeVar

import casadi as ca
import numpy as np

from planner.errors import InputError
from planner.numerics.cache import FunctionCache
from planner.numerics.codegen import NumpyFunction, compiled_lazily, derived_key, numpy_function
from planner.solve.conditions import StationarityModel
from planner.task.problem import Level, Problem

T = TypeVar("T")


class DirectKey(NamedTuple):
    name: str


class SymbolicKey(NamedTuple):
    name: str


class CompiledKey(NamedTuple):
    """A property's function compiled (a CasADi Function, to be mapped), not `direct`'s wrapper."""

    name: str


DERIVED_FROM_PRIMITIVES = frozenset({"kkt"})  # `direct` functions keyed by `Formulation.derived_key`


@dataclass(eq=False)
class Formulation:
    """The problem's per-sample symbolic functions, and their numeric twins (`direct`,
    `mapped`), each built once and kept in the formulation's own cache. Solvers and NLPs
    built from them belong to the `Planner` that owns this formulation."""

    problem: Problem
    _cache: FunctionCache = field(default_factory=FunctionCache, init=False, repr=False)

    def mapped(self, f: ca.Function, N: int) -> NumpyFunction:
        """`f.map(N)` on numpy arrays, built once."""
        return self._cache.mapped(f, N)

    def direct(self, name: str) -> NumpyFunction:
        """The function `name` (a property of this class) for numerical evaluation on numpy
        arrays: compiled C when a compiler is available (`planner.numerics.codegen.numpy_function`);
        the property itself stays symbolic, for building larger expressions."""
        if name in DERIVED_FROM_PRIMITIVES:
            return self._cache.get(DirectKey(name), lambda: NumpyFunction(
                compiled_lazily(name, self.derived_key(name), lambda: getattr(self, name))))
        return self._cache.get(DirectKey(name), lambda: numpy_function(getattr(self, name)))

    @cached_property
    def primitives(self) -> ca.Function:
        """(q, p, hd) -> (the top level's criterion, or nothing; its equalities c): what the
        KKT functions are derived from."""
        L = self.top_L if self.top_L is not None else ca.SX(0, 1)
        return ca.Function("primitives", [self.q, self.p, self.hd], [L, self.constraints])

    def derived_key(self, recipe: str, *modules: str) -> str:
        """The compile-cache key of a function the code of this module (and `modules`) derives
        from `primitives` (`planner.numerics.codegen.derived_key`)."""
        return derived_key(f"{recipe} n={self.n} m={self.m} k={self.k}", [self.primitives],
                           [__name__, *modules])

    def built(self, key: Hashable, build: Callable[[], T]) -> T:
        """An object built from these functions once (solvers, sweeps, NLPs), shared by every
        rebinding of the problem (`rebound`)."""
        return self._cache.get(key, build)

    def __post_init__(self) -> None:
        pr = self.problem
        self.q = pr.sym.q
        n_task, n_terms = pr.taskspace.param_size, len(pr.terms)
        # p = [task parameters of the sample; scale of every term; target of every term]
        self.p = ca.SX.sym("p", n_task + 2 * n_terms)
        self.scales = self.p[n_task : n_task + n_terms]
        self.targets = self.p[n_task + n_terms :]
        self.top: Level = pr.levels[0]
        self.hd = ca.SX.sym("hd", len(self.top.directs))
        self.e = pr.taskspace.residual(self.p[:n_task])
        # the exact rows' Jacobian: the geometric one, or de/dq where a tolerance leaves rows out
        self.J = ca.jacobian(self.e, self.q) if pr.taskspace.region is not None else pr.taskspace.jacobian

    def rebound(self, problem: Problem) -> Formulation:
        """These functions for `problem`, the same problem with other coefficients (scales and
        targets: `Problem.rebound`): every symbolic function and built object is shared, only
        the numbers read from the problem change. Not for a problem whose expressions follow
        its start (`Problem.structure_follows_start`)."""
        other = copy.copy(self)
        other.problem = problem
        other.top = problem.levels[0]
        return other

    @cached_property
    def top_L(self) -> ca.SX | None:
        """The top level's objective, its scales parameters (None without an objective)."""
        return self.top.objective(self.scales)

    def level_tracking(self, level: Level) -> ca.SX:
        """(h - h_d) o w / scale of a level's tracked terms, targets and scales parameters."""
        if not level.directs:
            return ca.SX(0, 1)
        target = ca.vertcat(*[self.targets[t.slot] for t in level.directs])
        weight = ca.vertcat(*[t.weight / self.scales[t.slot] for t in level.directs])
        return (level.h - target) * weight

    @cached_property
    def top_weights(self) -> ca.SX:
        """w / scale of the top level's tracked terms (k)."""
        return ca.vertcat(*[t.weight / self.scales[t.slot] for t in self.top.directs]) if self.k else ca.SX(0, 1)

    # ---- sizes ------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.problem.n

    @property
    def m(self) -> int:
        return self.problem.m

    @property
    def k(self) -> int:
        return len(self.top.directs)

    @property
    def r_left(self) -> int:
        """Free directions the top level's optimisation acts on (a held joint takes one)."""
        return self.n - self.m - self.k

    @property
    def has_L(self) -> bool:
        return bool(self.top.objectives)

    @cached_property
    def form(self) -> str:
        f = self.problem.options.form
        if not self.has_L:
            return "none"
        r_left = self.r_left
        if f == "auto":
            return "cofactor" if r_left == 1 else "multiplier"
        if f == "cofactor" and r_left != 1:
            raise InputError(f"the cofactor form needs exactly one free direction (have {r_left}); use multiplier",
                             field="redundancy.form")
        return f

    @cached_property
    def stationarity(self) -> StationarityModel:
        return StationarityModel(self.q, self.p, self.problem.robot.S, self.top_L, self.e, self.J, self.top.h)

    @property
    def n_lam(self) -> int:
        """Multipliers carried by the whole-path NLP (multiplier form only)."""
        return self.m + self.k if self.form == "multiplier" else 0

    @cached_property
    def lam(self) -> ca.SX:
        return ca.SX.sym("lam", self.n_lam)

    @cached_property
    def hard_rows(self) -> ca.SX:
        """The top level's rows (without the task rows), in the chosen form."""
        rows = [self.top.h - self.hd] if self.k else []
        if self.form == "cofactor":
            rows.append(self.stationarity.phi_cofactor())
        elif self.form == "multiplier":
            rows.append(self.stationarity.phi_multiplier(self.lam))
        return ca.vertcat(*rows) if rows else ca.SX(0, 1)

    @property
    def n_hard_rows(self) -> int:
        """Rows of `hard_rows`, known without building them (the cofactor expression is large)."""
        return self.k + {"cofactor": 1, "multiplier": self.n, "none": 0}[self.form]

    @cached_property
    def hard_row_scale(self) -> ca.SX:
        """Scale of each hard row for the relative fallback penalty (1 for Phi rows)."""
        out = [self.scales[t.slot] for t in self.top.directs]
        out += [ca.SX(1.0)] * (self.n_hard_rows - len(out))
        return ca.vertcat(*out) if out else ca.SX(0, 1)

    @cached_property
    def top_direct_scales(self) -> ca.SX:
        return ca.vertcat(*[self.scales[t.slot] for t in self.top.directs]) if self.k else ca.SX(0, 1)

    # ---- continuation system (always KKT form) -------------------------------------
    @cached_property
    def constraints(self) -> ca.SX:
        """The top level's per-sample equalities c = [e; h - hd] (m + k rows)."""
        return ca.vertcat(self.e, self.top.h - self.hd) if self.k else self.e

    @cached_property
    def reach_constraints(self) -> ca.SX:
        """Rows zero where `constraints` are and the task's orientation is not reversed
        (`TaskSpace.reach_residual`): what a start far from the path descends on."""
        e = self.problem.taskspace.reach_residual(self.p[: self.problem.taskspace.param_size])
        return ca.vertcat(e, self.top.h - self.hd) if self.k else e

    @cached_property
    def constraint_jacobian(self) -> ca.SX:
        return ca.jacobian(self.constraints, self.q)

    @property
    def kkt(self) -> ca.Function:
        """F(z, p, hd, q_prev) and dF/dz, z = [q; mu] (or z = q when square without L); built
        on first use (a compiled copy is loaded without it) and shared with every rebinding."""
        return self._cache.get(SymbolicKey("kkt"), self._kkt)

    def _kkt(self) -> ca.Function:
        qprev = ca.SX.sym("qprev", self.n)
        C, c = self.constraint_jacobian, self.constraints
        if self.kkt_has_multipliers:
            L = self.top_L if self.top_L is not None else 0.5 * ca.sumsqr(self.q - qprev)
            mu = ca.SX.sym("mu", self.m + self.k)
            z = ca.vertcat(self.q, mu)
            F = ca.vertcat(ca.gradient(L, self.q) - C.T @ mu, c)
        else:
            z = self.q
            F = c
        return ca.Function("kkt", [z, self.p, self.hd, qprev], [F, ca.jacobian(F, z)])

    @property
    def constraint_curvature(self) -> ca.Function:
        """(q, p, hd, w) -> vec(d2(w^T c)/dq2): the equalities' share of a Lagrangian Hessian
        for multipliers w, without the criterion's second derivatives."""
        w = ca.SX.sym("w", self.m + self.k)
        H = ca.hessian(ca.dot(w, self.constraints), self.q)[0]
        return ca.Function("constraint_curvature", [self.q, self.p, self.hd, w], [ca.vec(H)])

    def curvatures(self, Q: np.ndarray, P: np.ndarray, W: np.ndarray) -> np.ndarray:
        """`constraint_curvature` at the rows of Q, P and W (N x n x n), in one mapped call."""
        f = self._cache.get(CompiledKey("constraint_curvature"), lambda: compiled_lazily(
            "constraint_curvature", self.derived_key("constraint_curvature"), lambda: self.constraint_curvature))
        N = len(Q)
        hd = np.tile(self.problem.levels[0].h_target, (N, 1))
        (out,) = self.mapped(f, N)(Q.T, P.T, hd.T, W.T)
        return out.T.reshape(N, self.n, self.n)  # symmetric: the order of vec does not matter

    @property
    def kkt_has_multipliers(self) -> bool:
        """z = [q; mu] in `kkt`: the level has an objective or a free direction (else z = q)."""
        return self.has_L or self.r_left > 0

    @property
    def z_size(self) -> int:
        """Unknowns of `kkt`, known without building it."""
        return self.n + (self.m + self.k if self.kkt_has_multipliers else 0)

    # ---- level objectives ------------------------------------------------------------
    @cached_property
    def level_functions(self) -> list[ca.Function]:
        """Per level: (q, p) -> (objective, weighted tracking residuals)."""
        out = []
        for lv in self.problem.levels:
            L = lv.objective(self.scales)
            out.append(ca.Function(f"level{lv.priority}", [self.q, self.p],
                                   [L if L is not None else ca.SX(0), self.level_tracking(lv)]))
        return out

    @cached_property
    def top_cost(self) -> ca.Function:
        """(q, p) -> the top level's objective plus its squared weighted tracking residuals."""
        L, h = self.level_functions[0](self.q, self.p)
        return ca.Function("top_cost", [self.q, self.p], [L + ca.sumsqr(h)])

    def top_costs(self, Q: np.ndarray, P: np.ndarray) -> np.ndarray:
        """`top_cost` at every row of Q, with the parameter rows P (or one row for all), in one
        mapped call."""
        P = np.broadcast_to(P, (len(Q), P.shape[-1]))
        return np.asarray(self.mapped(self.top_cost, len(Q))(Q.T, P.T)[0]).ravel()
