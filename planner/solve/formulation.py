"""Per-sample symbolic pieces of a problem, built once and shared by every stage.

Symbols: q (n), p (per-sample task parameters), hd (targets of the top level's
direct functions), lam (multipliers). The top level's hard rows are
- cofactor form:   [h - hd; Phi],  Phi = N([J; dh/dq]) dL/dtheta      (k + 1 rows)
- multiplier form: [h - hd; dL/dq - [de/dq; dh/dq]^T lam]             (k + n rows)
(design.md §3). The continuation always uses the multiplier (KKT) form, whose
solutions are exactly the stationary points of either form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner.errors import InputError
from planner.numerics.cache import FunctionCache
from planner.numerics.codegen import NumpyFunction, numpy_function
from planner.solve.conditions import StationarityModel
from planner.task.problem import Level, Problem


class DirectKey(NamedTuple):
    name: str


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
        return self._cache.get(DirectKey(name), lambda: numpy_function(getattr(self, name)))

    def __post_init__(self) -> None:
        pr = self.problem
        self.q = pr.sym.q
        self.p = ca.SX.sym("p", pr.taskspace.param_size)
        self.top: Level = pr.levels[0]
        self.hd = ca.SX.sym("hd", len(self.top.directs))
        self.e = pr.taskspace.residual(self.p)
        self.J = pr.taskspace.jacobian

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
    def has_L(self) -> bool:
        return self.top.L is not None

    @cached_property
    def form(self) -> str:
        f = self.problem.options.form
        if not self.has_L:
            return "none"
        r_left = self.n - self.m - self.k
        if f == "auto":
            return "cofactor" if r_left == 1 else "multiplier"
        if f == "cofactor" and r_left != 1:
            raise InputError(f"the cofactor form needs exactly one free direction (have {r_left}); use multiplier",
                             field="redundancy.form")
        return f

    @cached_property
    def stationarity(self) -> StationarityModel:
        return StationarityModel(self.q, self.p, self.problem.robot.S, self.top.L, self.e, self.J, self.top.h)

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
    def hard_row_scale(self) -> np.ndarray:
        """Scale of each hard row for the relative fallback penalty (1 for Phi rows)."""
        out = [t.scale for t in self.top.directs]
        out += [1.0] * (self.n_hard_rows - len(out))
        return np.array(out)

    # ---- continuation system (always KKT form) -------------------------------------
    @cached_property
    def constraints(self) -> ca.SX:
        """The top level's per-sample equalities c = [e; h - hd] (m + k rows)."""
        return ca.vertcat(self.e, self.top.h - self.hd) if self.k else self.e

    @cached_property
    def constraint_jacobian(self) -> ca.SX:
        return ca.jacobian(self.constraints, self.q)

    @cached_property
    def kkt(self) -> ca.Function:
        """F(z, p, hd, q_prev) and dF/dz, z = [q; mu] (or z = q when square without L)."""
        qprev = ca.SX.sym("qprev", self.n)
        r_free = self.n - self.m - self.k
        C, c = self.constraint_jacobian, self.constraints
        if self.has_L or r_free > 0:
            L = self.top.L if self.top.L is not None else 0.5 * ca.sumsqr(self.q - qprev)
            mu = ca.SX.sym("mu", self.m + self.k)
            z = ca.vertcat(self.q, mu)
            F = ca.vertcat(ca.gradient(L, self.q) - C.T @ mu, c)
        else:
            z = self.q
            F = c
        return ca.Function("kkt", [z, self.p, self.hd, qprev], [F, ca.jacobian(F, z)])

    @property
    def z_size(self) -> int:
        return self.kkt.size1_in(0)

    # ---- level objectives ------------------------------------------------------------
    @cached_property
    def level_functions(self) -> list[ca.Function]:
        """Per level: (q) -> (objective, tracking residuals weighted)."""
        out = []
        for lv in self.problem.levels:
            L = lv.L if lv.L is not None else ca.SX(0)
            h = (lv.h - ca.DM(lv.h_target)) * ca.DM(lv.h_weight) if lv.directs else ca.SX(0, 1)
            out.append(ca.Function(f"level{lv.priority}", [self.q], [L, h]))
        return out

    @cached_property
    def top_cost(self) -> ca.Function:
        """q -> the top level's objective plus its squared weighted tracking residuals."""
        L, h = self.level_functions[0](self.q)
        return ca.Function("top_cost", [self.q], [L + ca.sumsqr(h)])
