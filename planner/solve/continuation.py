"""Initial guess by continuation along the path (design.md §6, §12).

At every sample the top level's square KKT system [dL/dq - C^T mu; e; h - hd] = 0
is solved by Newton's method from a secant predictor. A sample is accepted when
Newton converges, the step from the previous sample stays below `max_step`,
joint limits hold and (for minimised criteria) the reduced Hessian says the
point is not a maximum or saddle. Otherwise a per-sample Ipopt problem
(minimise the top level subject to the task and the joint limits, close to the
previous sample) finds the constrained optimum, which may lie on another branch
of stationary points (a fold, design.md §12), or, where tracked functions cannot
be met, their weighted least-squares compromise (the fallback of §5).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner.errors import UnreachablePathError
from planner.numerics.codegen import NumpyFunction, compiled_nlpsol, numpy_function, try_compiled
from planner.solve.conditions import classes_from, reduced_eigenvalues
from planner.solve.formulation import Formulation

log = logging.getLogger(__name__)

NEWTON_TOL = 1e-11
NEWTON_MAX_IT = 25
PROJECTION_STEPS = 8  # Gauss-Newton steps of an optimiser start onto the task constraints


@dataclass
class SampleSolution:
    q: np.ndarray
    z: np.ndarray
    ok: bool  # hard rows met
    newton: bool  # solved by Newton (not by the per-sample optimiser)
    at_limit: bool = False
    side: np.ndarray | None = None  # -1 / +1 where a joint is held at its lower / upper limit


@dataclass
class ContinuationResult:
    Q: np.ndarray  # N x n
    Z: np.ndarray  # N x z_size (q and KKT multipliers)
    newton_samples: int
    optimiser_samples: list[int] = field(default_factory=list)  # branch switches
    fallback: list[int] = field(default_factory=list)  # hard rows not met
    limited: list[int] = field(default_factory=list)  # a joint limit holds the optimum
    sides: dict[int, np.ndarray] = field(default_factory=dict)  # active bounds of limited samples
    classes: dict[int, str] = field(default_factory=dict)  # reduced-Hessian classes found on the way


class SampleSolver:
    """Newton and per-sample optimisation for one problem (built once)."""

    def __init__(self, form: Formulation) -> None:
        self.form = form
        pr = form.problem
        self.n, self.m, self.k = form.n, form.m, form.k
        self.lower = np.where(np.isfinite(pr.robot.lower), pr.robot.lower, -np.inf)
        self.upper = np.where(np.isfinite(pr.robot.upper), pr.robot.upper, np.inf)
        self.max_step = pr.options.max_step
        self.sense_min = form.has_L
        self.hd = pr.levels[0].h_target
        self.robot = pr.robot

    # ---- Newton --------------------------------------------------------------------
    def _kkt(self, p: np.ndarray, q_prev: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """z -> (F, dF/dz) of the KKT system at one sample, as numpy. The careful path calls it
        hundreds of times per plan, so it goes to the compiled code through a buffer
        (`codegen.NumpyFunction`: a few us a call against about 30 us through CasADi)."""
        f = self.form.direct("kkt")
        hd = self.hd

        def fun(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            F, Jz = f(z, p, hd, q_prev)
            return F.ravel(), Jz

        return fun

    def newton(self, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray) -> tuple[np.ndarray, bool]:
        return damped_newton(self._kkt(p, q_prev), z0)

    def newton_active(self, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray,
                      side: np.ndarray) -> tuple[np.ndarray, bool]:
        """Newton on the KKT system with the joints where side != 0 held at their bound
        (side -1: lower, +1: upper); unknowns [q; mu; nu], nu the bound multipliers."""
        A = np.flatnonzero(side)
        n, nz = self.n, self.form.z_size
        E = np.zeros((n, len(A)))
        E[A, np.arange(len(A))] = 1.0
        b = np.where(side[A] < 0, self.lower[A], self.upper[A])
        kkt = self._kkt(p, q_prev)

        def fun(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            z, nu = w[:nz], w[nz:]
            F, Jz = kkt(z)
            F[:n] -= E @ nu
            top = np.hstack([Jz, np.zeros((nz, len(A)))])
            top[:n, nz:] = -E
            bottom = np.hstack([E.T, np.zeros((len(A), nz - n + len(A)))])
            return np.concatenate([F, z[A] - b]), np.vstack([top, bottom])

        return damped_newton(fun, np.concatenate([z0, np.zeros(len(A))]))

    def is_minimum(self, z: np.ndarray, p: np.ndarray, side: np.ndarray | None = None) -> bool:
        """Reduced Hessian of the Lagrangian is not negative in any direction (min or degenerate);
        joints held at a bound (side != 0) are constraints too."""
        side = np.zeros(self.n, dtype=int) if side is None else side
        if not self.form.has_L:
            return True
        n = self.n
        # the KKT matrix [[H, -C^T], [C, 0]]; q_prev enters it only when there is no L
        K = self._kkt(p, z[:n])(z[: self.form.z_size])[1]
        return bool(self.are_minima(K[None, :n, :n], K[None, n:, :n], side, classes=False)[0][0])

    def are_minima(self, H: np.ndarray, C: np.ndarray, side: np.ndarray, *,
                   classes: bool = True) -> tuple[np.ndarray, list[str] | None]:
        """`is_minimum` at many samples at once from their Lagrangian Hessians H (N x n x n)
        and constraint Jacobians C (N x (m + k) x n), with the joints where side != 0 held
        at a bound at every sample; and, with no joint held, the samples' classes as
        `StationarityModel.classify` reports them (same reduced Hessian), so the report
        need not evaluate them again."""
        N = len(H)
        if not self.form.has_L or N == 0:
            return np.ones(N, dtype=bool), None
        n = self.n
        if side.any():
            E = np.eye(n)[np.flatnonzero(side)]
            C = np.concatenate([C, np.broadcast_to(E, (N, *E.shape))], axis=1)
            if C.shape[1] >= n:
                return np.ones(N, dtype=bool), None
        ev = reduced_eigenvalues(H, C)
        ok = ev.min(axis=1) >= -1e-7 * np.maximum(np.abs(ev).max(axis=1), 1e-12)
        return ok, (None if side.any() or not classes else classes_from(ev, H))

    def initial_multipliers(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Least-squares KKT multipliers at q (mu with dL/dq = C^T mu)."""
        extra = self.form.z_size - self.n
        if extra == 0:
            return q.copy()
        F, Jz = self._kkt(p, q)(np.concatenate([q, np.zeros(extra)]))
        g = F[: self.n]
        CT = -Jz[: self.n, self.n :]  # top block of dF/dmu is -C^T
        return np.concatenate([q, np.linalg.lstsq(CT, g, rcond=None)[0]])

    # ---- per-sample optimiser ---------------------------------------------------------
    def _sample_nlp(self) -> dict:
        """min L(q) (+ 1e3 |h - h_d|_w^2 for tracked rows) + wreg |q - q_prev|^2 s.t. e(q; p) = 0."""
        form = self.form
        q = form.q
        qprev = ca.SX.sym("qprev", self.n)
        wreg = ca.SX.sym("wreg")
        top = form.problem.levels[0]
        J = ca.SX(0)
        if form.has_L:
            J += top.L
        if top.directs:
            J += 1e3 * ca.sumsqr((top.h - form.hd) * ca.DM(top.h_weight))
        J += wreg * ca.sumsqr(q - qprev)
        return {"x": q, "p": ca.vertcat(form.p, form.hd, qprev, wreg), "f": J, "g": form.e}

    @cached_property
    def _ipopt(self) -> Callable[..., dict]:
        opts = {"ipopt.print_level": 0, "print_time": False, "show_eval_warnings": False, "ipopt.sb": "yes",
                "calc_lam_p": False, "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 300}
        return compiled_nlpsol("sample", "ipopt", self._sample_nlp(), opts)

    @cached_property
    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint bounds as the per-sample NLPs take them (+-1e20 where unbounded)."""
        return (np.where(np.isfinite(self.lower), self.lower, -1e20),
                np.where(np.isfinite(self.upper), self.upper, 1e20))

    @cached_property
    def _box_dm(self) -> tuple[ca.DM, ca.DM]:
        return ca.DM(self._box[0]), ca.DM(self._box[1])  # converted once (about 15 us each)

    @cached_property
    def _sqp(self) -> Callable[..., dict]:
        """CasADi's SQP with the exact Hessian, its negative eigenvalues reflected (the start may
        be a saddle), and the qrqp QP solver: about 0.2 ms per solve on these 3-7 variable
        problems, where Ipopt's fixed cost is about 1 ms (`optimise` says when it is used)."""
        quiet = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
        opts = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
                "qpsol": "qrqp", "qpsol_options": quiet, "convexify_strategy": "eigen-reflect",
                "max_iter": 100, "tol_pr": 1e-12, "tol_du": 1e-12, "error_on_fail": False}
        return compiled_nlpsol("sample_sqp", "sqpmethod", self._sample_nlp(), opts)

    def optimise(self, q0: np.ndarray, p: np.ndarray, q_prev: np.ndarray, wreg: float, *,
                 expect: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Local optimum of the per-sample problem from q0, by Ipopt.

        `expect` is a minimum Newton found at this sample, rejected for its joint step. CasADi's
        SQP tries first then, and its result is taken when it is that point:
        confirming a nearby optimum costs the SQP a fraction of Ipopt's fixed cost. Anything
        else (another optimum, a failure) goes to Ipopt, whose optimum from a start is what
        the plans are built on: from the same starts the SQP reached other, mostly worse,
        optima on some batch plans (case 3.4 under impact: 13 % worse)."""
        x0 = np.clip(q0, *self._box)
        par = np.concatenate([p, self.hd, q_prev, [wreg]])
        lbx, ubx = self._box_dm
        if expect is not None:
            sol = self._sqp(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
            q = self.robot.wrap(np.array(sol["x"]).ravel(), ref=q_prev)
            # converged or stalled at it (its own tolerance test is stricter than Newton's)
            if np.abs(q - expect).max() < 1e-7:
                return expect.copy(), True
        sol = self._ipopt(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        stats = self._ipopt.stats()
        q = self.robot.wrap(np.array(sol["x"]).ravel(), ref=q_prev)
        feasible = float(np.abs(np.array(sol["g"])).max(initial=0)) < 1e-9
        return q, bool(stats["success"] or feasible)

    def best_of(self, starts: list[np.ndarray], p: np.ndarray, q_prev: np.ndarray,
                wreg: float, expect: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Per-sample optimum from several starts: the lowest objective, and among
        (nearly) equal objectives the one nearest the previous sample (no branch jumps)."""
        cands = []
        f = self._top_level
        unique = [x for i, x in enumerate(starts) if not any(np.array_equal(x, y) for y in starts[:i])]
        for x0 in unique:  # the same start twice would give the same optimum twice
            q, ok = self.optimise(self.onto_path(x0, p), p, q_prev, wreg, expect=expect)
            if ok:
                L, h = f(q)
                cands.append((float(L[0, 0]) + float(np.sum(h**2)), float(np.abs(q - q_prev).max()), q))
        if not cands:
            return self.optimise(q_prev, p, q_prev, wreg)[0], False
        best = min(c[0] for c in cands)
        tol = 1e-6 * max(1.0, abs(best))
        return min((c for c in cands if c[0] <= best + tol), key=lambda c: c[1])[2], True

    @cached_property
    def _top_level(self) -> NumpyFunction:
        """q -> (top level objective, weighted tracking residuals), compiled, on numpy."""
        return numpy_function(self.form.level_functions[0])

    @cached_property
    def _projector(self) -> NumpyFunction:
        """(q0, p, hd) -> (q, max |c(q)|): `PROJECTION_STEPS` minimum-norm Gauss-Newton steps
        q <- q - C^T (C C^T + 1e-12 I)^-1 c(q) onto the task constraints c = [e; h - hd],
        unrolled into one compiled function (one call instead of a Python loop; the tiny
        damping keeps a constant zero row, e.g. z of a planar arm, from making it singular)."""
        form = self.form
        rows = form.constraints.shape[0]
        fc = ca.Function("c", [form.q, form.p, form.hd], [form.constraints, form.constraint_jacobian])
        q0 = ca.SX.sym("q0", self.n)
        q = q0
        for _ in range(PROJECTION_STEPS):
            c, C = fc(q, form.p, form.hd)
            q = q - C.T @ ca.solve(C @ C.T + 1e-12 * ca.DM.eye(rows), c)
        return numpy_function(ca.Function("onto_path", [q0, form.p, form.hd],
                                          [q, ca.mmax(ca.fabs(fc(q, form.p, form.hd)[0]))]))

    def onto_path(self, q0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """q0 moved onto this sample's task constraints by Gauss-Newton (`_projector`); q0 itself
        where that does not converge or leaves the joint limits (Ipopt's start would be clipped
        back off the constraints). Started on the constraints, Ipopt descends along them: from
        the previous sample's point at the fold of case 3.2 it took 35 iterations, most of
        them trading feasibility against the criterion in its filter and a restoration phase."""
        q, res = self._projector(q0, p, self.hd)
        q = q.ravel()
        return q if float(res[0, 0]) < 1e-12 and self._within_limits(q) else q0

    def hard_rows_ok(self, q: np.ndarray, p: np.ndarray) -> bool:
        """Top-level direct functions met (stationarity is checked by Newton/KKT)."""
        if not self.k:
            return True
        top = self.form.top
        h = self._top_level(q)[1].ravel()
        return bool(np.abs(h).max() <= 1e-8 * max(1.0, float(np.abs(top.h_weight * top.h_target).max())))

    # ---- one sample ---------------------------------------------------------------------
    def solve_sample(self, guess: np.ndarray, z_prev: np.ndarray | None, p: np.ndarray,
                     q_prev: np.ndarray, check_step: bool) -> SampleSolution:
        z0 = z_prev.copy() if z_prev is not None else self.initial_multipliers(guess, p)
        z0[: self.n] = guess
        z, ok = self.newton(z0, p, q_prev)
        q = z[: self.n]
        # Newton's point, tested once: within the limits and a minimum (where L is minimised),
        # then its step
        regular = ok and self._acceptable(q, z, p, q_prev, check_step=False)
        step_ok = not check_step or np.abs(q - q_prev).max() <= self.max_step
        if regular and step_ok:
            return SampleSolution(q, z, True, True)
        if self.form.has_L:
            # a joint limit may hold the optimum: Newton with the active bounds as equalities
            side = self.bound_side(q_prev)
            if ok:
                side = np.where(q < self.lower, -1, np.where(q > self.upper, 1, side))
            got = self.solve_active(z0, p, q_prev, side, check_step)
            if got is not None:
                return got
        # constrained optimum near the previous sample; then polish its stationarity by Newton
        wreg = 1e-8 if self.form.has_L else 1e-6
        # a minimum within the limits, rejected for its step only: the optimum the SQP may confirm
        expect = q if regular else None
        q_opt, feasible = self.best_of([guess, q_prev], p, q_prev, wreg, expect=expect)
        if not feasible:
            return SampleSolution(q_opt, np.concatenate([q_opt, z0[self.n :]]), False, False)
        if expect is not None and np.array_equal(q_opt, expect):
            z_opt = z  # Newton's KKT point itself, polished already; its step stays too large
        else:
            z1, ok1 = self.newton(self.initial_multipliers(q_opt, p), p, q_prev)
            if ok1 and np.abs(z1[: self.n] - q_opt).max() < 1e-4 and self._acceptable(
                    z1[: self.n], z1, p, q_prev, check_step):
                return SampleSolution(z1[: self.n], z1, True, False)
            z_opt = self.initial_multipliers(q_opt, p)
        # with L, a constrained optimum that Newton cannot polish is fine only where a joint
        # limit holds it (the stationarity is then with respect to the bound)
        side = self.bound_side(q_opt)
        at_limit = bool(side.any())
        ok = self.hard_rows_ok(q_opt, p) and (not self.form.has_L or at_limit)
        return SampleSolution(q_opt, z_opt, ok, False, at_limit, side if at_limit else None)

    def bound_side(self, q: np.ndarray, tol: float = 1e-7) -> np.ndarray:
        """-1 / +1 where q sits at its lower / upper limit, else 0."""
        return np.where(np.abs(q - self.lower) < tol, -1, np.where(np.abs(q - self.upper) < tol, 1, 0))

    def solve_active(self, z0, p, q_prev, side, check_step: bool) -> SampleSolution | None:
        """Active-set Newton: add violated joints, drop bounds with the wrong multiplier sign."""
        if not side.any():
            return None
        nz = self.form.z_size
        for _ in range(4):
            w, ok = self.newton_active(z0, p, q_prev, side)
            if not ok:
                return None
            q, nu = w[: self.n], w[nz:]
            A = np.flatnonzero(side)
            wrong = A[nu * -side[A] < -1e-10]  # lower bound needs nu >= 0, upper nu <= 0
            if wrong.size:
                side = side.copy()
                side[wrong] = 0
                if not side.any():
                    return None
                continue
            viol = (q < self.lower - 1e-9) | (q > self.upper + 1e-9)
            if viol.any():
                side = np.where(q < self.lower - 1e-9, -1, np.where(q > self.upper + 1e-9, 1, side))
                continue
            if check_step and np.abs(q - q_prev).max() > self.max_step:
                return None
            if not self.is_minimum(w, p, side):
                return None
            return SampleSolution(q, w[:nz], True, True, True, side)
        return None

    def in_limits(self, q: np.ndarray) -> np.ndarray:
        """Per row of q (N x n, or one configuration): within the joint limits (1e-9 tolerance)."""
        return ((q >= self.lower - 1e-9) & (q <= self.upper + 1e-9)).all(axis=-1)

    def _within_limits(self, q: np.ndarray) -> bool:
        return bool(self.in_limits(q))

    def _acceptable(self, q, z, p, q_prev, check_step: bool) -> bool:
        if not self._within_limits(q):
            return False
        if check_step and np.abs(q - q_prev).max() > self.max_step:
            return False
        return not (self.sense_min and not self.is_minimum(z, p))


def damped_newton(fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                  w0: np.ndarray) -> tuple[np.ndarray, bool]:
    """Newton's method with step halving on the max-norm of the residual."""
    w = w0.copy()
    F, J = fun(w)
    norm = np.abs(F).max(initial=0.0)
    for _ in range(NEWTON_MAX_IT):
        if norm < NEWTON_TOL:
            return w, True
        try:
            dw = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            return w, False
        if not np.all(np.isfinite(dw)):
            return w, False
        step = 1.0
        for _ in range(12):
            wt = w + step * dw
            Ft, Jt = fun(wt)
            nt = np.abs(Ft).max(initial=0.0)
            if nt < norm or nt < NEWTON_TOL:
                break
            step *= 0.5
        else:
            return w, False
        w, F, J, norm = wt, Ft, Jt, nt
    return w, norm < NEWTON_TOL * 10


CHUNKS = (4, 8, 16, 32, 64)  # samples per compiled Newton sweep; the size adapts to failures


SWEEP_NEWTON_IT = 4  # Newton iterations of a compiled sweep step (a good predictor needs 2-3)


class SweepRun(NamedTuple):
    """One sweep's samples: W = [q; mu; nu] (rows), KKT residual max-norms (inf where the
    sweep failed), Lagrangian Hessians H (N x n x n) and constraint Jacobians C (N x (m + k) x n)."""

    W: np.ndarray
    R: np.ndarray
    H: np.ndarray
    C: np.ndarray


class NewtonSweep:
    """Newton's method at a run of consecutive samples in one CasADi call.

    One step of the sweep is the continuation at one sample: the secant predictor
    q = 2 q_{k-1} - q_{k-2} with the previous multipliers, then undamped Newton on the
    KKT system with a given set of joints held at a bound,
        [(1 - a) o (dL/dq - C^T mu) + a o (q - b); c] = 0,
    a_i = 1 for a held joint (b_i its bound), else 0. The bound multipliers follow after
    the solve, nu = a o (dL/dq - C^T mu): they enter the full system [dL/dq - C^T mu - nu;
    c; a o (q - b) + (1 - a) o nu] linearly, so Newton's iterates in (q, mu) are the same
    and the linear solves are n unknowns smaller. `mapaccum` chains the steps, so a run of
    samples costs one call instead of a Python loop with several calls per Newton
    iteration. Each step also returns the KKT matrix at its solution, whose blocks are the
    Lagrangian Hessian and the constraint Jacobian the second-order test needs.

    A step runs `SWEEP_NEWTON_IT` iterations, compiled when a C compiler is available
    (`planner.numerics.codegen`; CasADi's rootfinder cannot be code-generated, and its structural
    rank check rejects a task row with a zero Jacobian, e.g. z of a planar arm). The
    caller validates the run afterwards (residual, limits, step, multiplier signs,
    second-order condition) and hands the first rejected sample to `SampleSolver`, whose
    damped Newton, active-set Newton and per-sample optimiser handle folds and changes of
    the active set.
    """

    def __init__(self, form: Formulation) -> None:
        self.form = form
        n, nz = form.n, form.z_size
        n_p, n_h = form.p.shape[0], form.hd.shape[0]
        z = ca.SX.sym("z", nz)  # [q; mu]
        par = ca.SX.sym("par", n_p + n_h + 3 * n)  # [p; hd; q_prev; a; b]
        a, bnd = par[n_p + n_h + n : n_p + n_h + 2 * n], par[n_p + n_h + 2 * n :]
        F, Jz = form.kkt(z, par[:n_p], par[n_p : n_p + n_h], par[n_p + n_h : n_p + n_h + n])
        Fr = ca.vertcat((1 - a) * F[:n] + a * (z[:n] - bnd), F[n:])
        held = ca.diag(1 - a) @ Jz[:n, :] + ca.horzcat(ca.diag(a), ca.SX(n, nz - n))
        kkt = ca.Function("kkt_held", [z, par], [Fr, ca.vertcat(held, Jz[n:, :]), F, Jz])
        X = ca.MX.sym("X", nz + 2 * n)  # [z_{k-1}; nu_{k-1}; q_{k-2}]
        U = ca.MX.sym("U", n_p + n_h + 2 * n)  # [p_k; hd; a; b]
        q1, q2 = X[:n], X[nz + n :]
        pk = ca.vertcat(U[: n_p + n_h], q1, U[n_p + n_h :])
        zk = ca.vertcat(2 * q1 - q2, X[n:nz])

        def step_to(zi: ca.MX) -> ca.Function:
            """The next state [z; nu; q_{k-1}], the residual max-norm and vec(KKT matrix) at zi."""
            Fr_i, _, F_i, Jz_i = kkt(zi, pk)
            nu = pk[n_p + n_h + n : n_p + n_h + 2 * n] * F_i[:n]
            return ca.Function("sweep_step", [X, U],
                               [ca.vertcat(zi, nu, q1), ca.mmax(ca.fabs(Fr_i)), ca.vec(Jz_i)])

        zi = zk
        for _ in range(SWEEP_NEWTON_IT):
            Fr_i, Jr_i, _, _ = kkt(zi, pk)
            zi = zi - ca.solve(Jr_i, Fr_i, "qr")
        step = step_to(zi)
        compiled = try_compiled(step)
        self.compiled = compiled is not None
        self.step = compiled or step
        self._sweeps: dict[int, NumpyFunction] = {}

    def sweep(self, size: int) -> NumpyFunction:
        """`size` steps chained, called on numpy arrays (no DM conversion of the results)."""
        if size not in self._sweeps:
            self._sweeps[size] = NumpyFunction(self.step.mapaccum(f"sweep{size}", size))
        return self._sweeps[size]

    def run(self, w_prev: np.ndarray, q_prev2: np.ndarray, U: np.ndarray) -> SweepRun:
        """The samples whose [p; hd; a; b] are the rows of U, from the previous sample's
        w = [q; mu; nu] and the one before's q."""
        size = next((c for c in CHUNKS if c >= len(U)), CHUNKS[-1])
        pad = np.vstack([U, np.repeat(U[-1:], size - len(U), axis=0)])  # repeated last sample: converges at once
        n, nz = self.form.n, self.form.z_size
        try:
            X, R, K = self.sweep(size)(np.concatenate([w_prev, q_prev2]), pad.T)
        except RuntimeError:  # a singular Newton matrix stops the compiled sweep: the careful path decides
            nan = np.full((len(U), nz, nz), np.nan)
            return SweepRun(np.full((len(U), nz + n), np.nan), np.full(len(U), np.inf), nan[:, :n, :n], nan[:, n:, :n])
        K = K[:, : len(U)].T.reshape(len(U), nz, nz).transpose(0, 2, 1)  # columns were stacked
        return SweepRun(X[: nz + n, : len(U)].T, R.ravel()[: len(U)], K[:, :n, :n], K[:, n:, :n])


def _accepted_prefix(solver: SampleSolver, run: SweepRun, q_before: np.ndarray,
                     side: np.ndarray) -> tuple[int, list[str] | None]:
    """How many leading samples of a sweep meet every test `SampleSolver` applies to a Newton
    or active-set Newton sample: converged, within the joint limits, step below max_step,
    bound multipliers of the right sign and (for minimised criteria) a minimum of the
    reduced Hessian. Vectorised over the sweep. Also the accepted samples' classes (or None)."""
    n, nz = solver.n, solver.form.z_size
    W, R = run.W, run.R
    Q = W[:, :n]
    ok = np.isfinite(R) & (R <= 10 * NEWTON_TOL) & np.isfinite(W).all(axis=1)
    ok &= solver.in_limits(Q)
    steps = np.abs(np.diff(np.vstack([q_before, Q]), axis=0)).max(axis=1)
    ok &= steps <= solver.max_step
    A = np.flatnonzero(side)
    if A.size:  # a lower bound needs nu >= 0, an upper one nu <= 0
        ok &= (W[:, nz + A] * -side[A] >= -1e-10).all(axis=1)
    bad = np.flatnonzero(~ok)
    count = int(bad[0]) if bad.size else len(W)
    classes = None
    if solver.sense_min and count:
        mins, classes = solver.are_minima(run.H[:count], run.C[:count], side)
        bad = np.flatnonzero(~mins)
        count = int(bad[0]) if bad.size else count
    return count, (classes[:count] if classes is not None else None)


def continuation(form: Formulation, q_first: np.ndarray, *, progress: Callable[[int], None] | None = None,
                 sweeps: bool = True) -> ContinuationResult:
    """Solve every sample in order, warm-started from the previous ones: runs of samples by
    `NewtonSweep`, each rejected sample by `SampleSolver.solve_sample` (every sample with
    `sweeps=False`, the reference the sweeps are tested against)."""
    pr = form.problem
    P = pr.params
    N = len(P)
    solver = form.sample_solver
    sweep: NewtonSweep = form.memo("newton_sweep", lambda: NewtonSweep(form))
    HD = np.tile(pr.levels[0].h_target, (N, 1))
    bound = {-1: solver.lower, 1: solver.upper}
    Q = np.zeros((N, form.n))
    Z = np.zeros((N, form.z_size))
    res = ContinuationResult(Q, Z, 0)

    def one_sample(k: int) -> bool:
        if k == 0:
            guess, q_prev, z_prev = q_first, q_first, None
        else:
            guess, q_prev, z_prev = (Q[0] if k == 1 else 2 * Q[k - 1] - Q[k - 2]), Q[k - 1], Z[k - 1]
        # sample 0 has no predecessor: the given start need not be stationary
        sol = solver.solve_sample(guess, z_prev, P[k], q_prev, check_step=k > 0)
        if sol.at_limit:
            res.limited.append(k)
            if sol.side is not None:
                res.sides[k] = sol.side
        if not sol.newton:
            # where the task itself cannot be met the path is unreachable
            e_pos, e_rot = pr.task_errors(sol.q[None], slice(k, k + 1))
            if max(e_pos[0], e_rot[0]) > 1e-6:
                raise UnreachablePathError(
                    f"the path is not reachable: task error {max(e_pos[0], e_rot[0]):.3g} (m or rad) at the "
                    "closest configuration within the joint limits",
                    sample=k, time=float(pr.samples.t[k]))
            if sol.ok:
                res.optimiser_samples.append(k)
            else:
                res.fallback.append(k)
        else:
            res.newton_samples += 1
        Q[k], Z[k] = sol.q, sol.z
        if progress is not None:
            progress(k)
        return sol.newton

    def careful(k: int, until: int) -> int:
        """The per-sample path from sample k on, at least to `until`, then to the first sample
        Newton solves (to the end without sweeps); the sample after the last one done."""
        while k < N:
            regular = one_sample(k)
            k += 1
            if regular and k >= until and sweeps:
                break
        return k

    # the start need not be stationary (nor regular), and sample 1's predictor is the start
    # itself: both go the careful way, as does every sample after one Newton could not solve
    k = careful(0, 2)
    n = form.n
    size = CHUNKS[-1]
    while k < N:
        # the largest chunk that fits what is left (padding a chunk wastes its evaluations)
        size = min(size, max([c for c in CHUNKS if c <= N - k], default=CHUNKS[0]))
        stop = min(N, k + size)
        # the run keeps the previous sample's active bounds (none, mostly)
        side = res.sides.get(k - 1, np.zeros(n, dtype=int))
        held = (side != 0).astype(float)
        b = np.where(side < 0, bound[-1], np.where(side > 0, bound[1], 0.0))
        U = np.hstack([P[k:stop], HD[k:stop], np.tile(np.concatenate([held, b]), (stop - k, 1))])
        w_prev = np.concatenate([Z[k - 1], np.zeros(n)])
        run = sweep.run(w_prev, Q[k - 2] if k >= 2 else Q[0], U)
        good, classes = _accepted_prefix(solver, run, Q[k - 1], side)
        W = run.W
        if classes is not None:
            res.classes.update(zip(range(k, k + good), classes, strict=True))
        Z[k : k + good] = W[:good, : form.z_size]
        Q[k : k + good] = W[:good, :n]
        res.newton_samples += good
        if side.any():
            res.limited.extend(range(k, k + good))
            res.sides.update({j: side for j in range(k, k + good)})
        if progress is not None:
            for j in range(k, k + good):
                progress(j)
        k += good
        if k < stop:  # a rejected sample: the careful path until Newton succeeds, then short sweeps
            k = careful(k, k + 1)
            size = CHUNKS[0]
        else:
            size = min(2 * size, CHUNKS[-1])
    return res
