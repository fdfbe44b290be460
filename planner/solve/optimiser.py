"""The per-sample optimiser: the top level's constrained optimum at one sample.

    min_q  L(q) + 1e3 |h(q) - h_d|_w^2 + wreg |q - q_prev|^2   s.t.  e(q; p) = 0,
           lower <= q <= upper,  g(q) >= min(0, g(q_prev)) - 1 mm,  b(q; p) >= 0

(only the tracked term where the level has no objective; g the smooth minimum of the
links' clearances to the task's obstacles less the margin, where it has obstacles: a
branch switch does not land in an obstacle, nor deeper into one the plan is in; b the bounds
of the path's tolerance region, where it has one). Ipopt solves it; where it
only has to confirm a minimum Newton found but rejected for its joint step, CasADi's
SQP tries first (a fraction of Ipopt's fixed cost). Starts are first moved onto the
task constraints by Gauss-Newton, so that the solver descends along them.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.numerics.codegen import NumpyFunction, compiled_nlpsol, numpy_function
from planner.solve.constraints import constraints_of, joint_limits_of, stacked_rows, stacked_sample_rows
from planner.solve.formulation import Formulation


class BuiltKey(NamedTuple):
    name: str


PROJECTION_STEPS = 8  # Gauss-Newton steps of an optimiser start onto the task constraints
CLEARANCE_SPARE = tolerances.CLEARANCE_SPARE  # m: in an obstacle, the optimum may come this much deeper than q_prev
TRACKING_PENALTY = 1e3  # weight of tracked rows in the per-sample objective


class SampleOptimiser:
    """Per-sample optimisation for one problem (solvers built once, on first use)."""

    def __init__(self, form: Formulation) -> None:
        """Numbers (targets) from `form.problem`; solvers shared by every rebinding of it."""
        self.form = form
        self.n = form.n
        robot = form.problem.robot
        self.constraints = constraints_of(form.problem)
        self.bounds = joint_limits_of(self.constraints).bounds
        self.wrap = robot.wrap
        self.hd = form.problem.levels[0].h_target
        self.use_sqp = True  # off: Ipopt alone, the reference the SQP confirmation is tested against

    def _nlp(self) -> dict[str, Any]:
        form = self.form
        q = form.q
        qprev = ca.SX.sym("qprev", self.n)
        wreg = ca.SX.sym("wreg")
        top = form.top
        J = ca.SX(0)
        if form.top_L is not None:
            J += form.top_L
        if top.directs:
            J += TRACKING_PENALTY * ca.sumsqr((top.h - form.hd) * form.top_weights)
        J += wreg * ca.sumsqr(q - qprev)
        g = form.e if self.clearance is None else ca.vertcat(form.e, self.clearance(q))
        if self.region is not None:
            g = ca.vertcat(g, self.region(q, form.p))
        return {"x": q, "p": ca.vertcat(form.p, form.hd, qprev, wreg), "f": J, "g": g}

    @cached_property
    def clearance(self) -> ca.Function | None:
        """q -> g, the rows of the problem's constraints that have rows (the obstacles' clearance
        row; None without)."""
        return self.form.built(BuiltKey("obstacle_clearance"), lambda: stacked_rows(self.constraints))

    @cached_property
    def region(self) -> ca.Function | None:
        """(q, p) -> b, the bounds of the path's tolerance region (None without one)."""
        return stacked_sample_rows(self.constraints)

    @cached_property
    def _n_region(self) -> int:
        return 0 if self.region is None else int(self.region.size1_out(0))

    def _g_bounds(self, q_prev: np.ndarray) -> tuple[Any, Any]:
        """lbg, ubg: the task rows equalities; each clearance row no lower than at q_prev (or 0);
        the tolerance's bounds >= 0."""
        if self.clearance is None and self.region is None:
            return 0, 0
        m = self.form.e.shape[0]
        low = np.zeros(0)
        if self.clearance is not None:
            at = np.asarray(self._clearance_value(q_prev)[0]).ravel()
            low = np.where(at >= 0.0, 0.0, at - CLEARANCE_SPARE)
        low = np.concatenate([np.zeros(m), low, np.zeros(self._n_region)])
        return low, np.concatenate([np.zeros(m), np.full(len(low) - m, np.inf)])

    @cached_property
    def _clearance_value(self) -> NumpyFunction:
        assert self.clearance is not None
        return numpy_function(self.clearance)

    @cached_property
    def _ipopt(self) -> ca.Function:
        opts = {"ipopt.print_level": 0, "print_time": False, "show_eval_warnings": False, "ipopt.sb": "yes",
                "calc_lam_p": False, "ipopt.tol": tolerances.SAMPLE_IPOPT,
                "ipopt.constr_viol_tol": tolerances.SAMPLE_IPOPT, "ipopt.max_iter": 300}
        return self.form.built(BuiltKey("sample_ipopt"), lambda: compiled_nlpsol("sample", "ipopt", self._nlp(), opts))

    @cached_property
    def _sqp(self) -> ca.Function:
        """CasADi's SQP with the exact Hessian, its negative eigenvalues reflected (the start may
        be a saddle), and the qrqp QP solver."""
        quiet = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
        opts = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
                "qpsol": "qrqp", "qpsol_options": quiet, "convexify_strategy": "eigen-reflect",
                "max_iter": 100, "tol_pr": tolerances.SAMPLE_IPOPT, "tol_du": tolerances.SAMPLE_IPOPT,
                "error_on_fail": False}
        return self.form.built(BuiltKey("sample_sqp"),
                               lambda: compiled_nlpsol("sample_sqp", "sqpmethod", self._nlp(), opts))

    @cached_property
    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.bounds.nlp_box()

    @cached_property
    def _box_dm(self) -> tuple[ca.DM, ca.DM]:
        return ca.DM(self._box[0]), ca.DM(self._box[1])  # converted once, not per solve

    @property
    def ipopt(self) -> ca.Function:
        """The per-sample Ipopt solver (built once per formulation, shared by its rebindings)."""
        return self._ipopt

    @property
    def sqp_iterations(self) -> int:
        """Iterations of the SQP's last solve (0 before its first)."""
        return int(self._sqp.stats().get("iter_count", 0)) if "_sqp" in self.__dict__ else 0

    def optimise(self, q0: np.ndarray, p: np.ndarray, q_prev: np.ndarray, wreg: float, *,
                 expect: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Local optimum from q0, and whether it is usable (converged or feasible).

        `expect` is a minimum Newton found at this sample, rejected for its joint step: the SQP
        tries first then, and its result is taken when it is that point. Anything else (another
        optimum, a failure) goes to Ipopt, whose optimum from a start is what the plans are built
        on: from the same starts the SQP reached other, mostly worse, optima on some plans."""
        x0 = np.clip(q0, *self._box)
        par = np.concatenate([p, self.hd, q_prev, [wreg]])
        lbx, ubx = self._box_dm
        lbg, ubg = self._g_bounds(q_prev)
        if expect is not None and self.use_sqp:
            sol = self._sqp(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            q = self.wrap(np.array(sol["x"]).ravel(), ref=q_prev)
            # converged or stalled at it (its own tolerance test is stricter than Newton's)
            if np.abs(q - expect).max() < tolerances.SAME_POINT:
                return expect.copy(), True
        sol = self._ipopt(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = self._ipopt.stats()
        q = self.wrap(np.array(sol["x"]).ravel(), ref=q_prev)
        g = np.array(sol["g"]).ravel()
        m = self.form.e.shape[0]
        feasible = float(np.abs(g[:m]).max(initial=0)) < tolerances.FEASIBLE
        if self.clearance is not None or self.region is not None:
            feasible &= bool((g[m:] >= np.asarray(lbg)[m:] - tolerances.FEASIBLE).all())
        return q, bool(stats["success"] or feasible)

    def best_of(self, starts: list[np.ndarray], p: np.ndarray, q_prev: np.ndarray,
                wreg: float, expect: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """The optimum from several starts: the lowest objective, and among (nearly) equal
        objectives the one nearest the previous sample (no branch jumps)."""
        cands = []
        unique = [x for i, x in enumerate(starts) if not any(np.array_equal(x, y) for y in starts[:i])]
        for x0 in unique:  # the same start twice would give the same optimum twice
            q, ok = self.optimise(self.onto_path(x0, p), p, q_prev, wreg, expect=expect)
            value = self.objective(q, p) if ok else np.nan
            if np.isfinite(value):  # not where the criterion is singular
                cands.append((value, float(np.abs(q - q_prev).max()), q))
        if not cands:
            return self.optimise(q_prev, p, q_prev, wreg)[0], False
        best = min(c[0] for c in cands)
        tol = tolerances.SAME_OPTIMUM_RTOL * max(1.0, abs(best))
        return min((c for c in cands if c[0] <= best + tol), key=lambda c: c[1])[2], True

    def objective(self, q: np.ndarray, p: np.ndarray) -> float:
        """The top level's objective plus its squared weighted tracking residuals at q."""
        L, h = self.top_level(q, p)
        return float(L[0, 0]) + float(np.sum(h**2))

    @cached_property
    def top_level(self) -> NumpyFunction:
        """(q, p) -> (top level objective, weighted tracking residuals), compiled, on numpy."""
        return self.form.built(BuiltKey("top_level"), lambda: numpy_function(self.form.level_functions[0]))

    @property
    def _projector(self) -> NumpyFunction:
        return self.form.built(BuiltKey("onto_path"), self._build_projector)

    @property
    def projection(self) -> ca.Function:
        """(q0, p, hd) -> (q, max |c(q)|), the symbolic function behind `onto_path`."""
        return self.form.built(BuiltKey("onto_path_function"), self._projection_function)

    def _build_projector(self) -> NumpyFunction:
        return numpy_function(self.projection)

    def _projection_function(self) -> ca.Function:
        """(q0, p, hd) -> (q, max |c(q)|): `PROJECTION_STEPS` minimum-norm Gauss-Newton steps
        q <- q - C^T (C C^T + 1e-12 I)^-1 c(q) onto the task constraints c = [e; h - hd],
        unrolled into one compiled function (the tiny damping keeps a constant zero row,
        e.g. z of a planar arm, from making it singular)."""
        form = self.form
        rows = form.constraints.shape[0]
        fc = ca.Function("c", [form.q, form.p, form.hd], [form.constraints, form.constraint_jacobian])
        q0 = ca.SX.sym("q0", self.n)
        q = q0
        for _ in range(PROJECTION_STEPS):
            c, C = fc(q, form.p, form.hd)
            q = q - C.T @ ca.solve(C @ C.T + tolerances.TINY * ca.DM.eye(rows), c)
        return ca.Function("onto_path", [q0, form.p, form.hd], [q, ca.mmax(ca.fabs(fc(q, form.p, form.hd)[0]))])

    def onto_path(self, q0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """q0 moved onto this sample's task constraints; q0 itself where that does not converge
        or leaves the joint limits (the solver's start would be clipped back off them)."""
        q, res = self._projector(q0, p, self.hd)
        q = q.ravel()
        return q if float(res[0, 0]) < tolerances.PROJECTION and bool(self.bounds.contains(q)) else q0
