"""The top level's optimum at one sample with a set of sample bounds b(q; p) >= 0 active.

With the active rows A held as equalities, Newton's method solves

    [dL/dq - C^T mu - B_A^T nu;  c;  b_A] = 0,    w = [q; mu; nu],  B = db/dq,

L the objective (or |q - q_prev|^2 / 2 without one). The active set is settled at the
sample: a multiplier of the wrong sign (nu_i < 0: the bound pushes the optimum the wrong
way) releases its bound, a bound broken by the point (b_i < 0) is added, until neither
happens (KKT: stationarity, feasibility, nu >= 0, complementarity); then the reduced
Hessian on the null space of [C; B_A] must have no negative direction (a minimum).
`region_continuation` follows a path this way, sample by sample.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.numerics.codegen import NumpyFunction, numpy_function
from planner.solve.continuation import ContinuationResult
from planner.solve.kkt import KKTSystem, damped_newton
from planner.solve.sample import SampleSolver

ROUNDS = 8  # active-set changes tried at one sample


class BoundedPoint(NamedTuple):
    """A KKT point with bounds active: z = [q; mu], nu (one per bound row, 0 where inactive)."""

    z: np.ndarray
    nu: np.ndarray
    active: np.ndarray  # bool, one per bound row
    ok: bool


class ActiveSetSolver:
    """Newton on the KKT system with the active rows of `bounds` ((q, p) -> b) held."""

    def __init__(self, kkt: KKTSystem, bounds: ca.Function) -> None:
        self.kkt = kkt
        self.n, self.nz = kkt.n, kkt.z_size
        self.rows = int(bounds.size1_out(0))
        self._bounds = bounds

    @cached_property
    def derivatives(self) -> NumpyFunction:
        """(q, p, nu) -> (b, db/dq, d2(nu^T b)/dq2), compiled."""
        f = self._bounds
        q, p = ca.SX.sym("q", self.n), ca.SX.sym("p", f.size1_in(1))
        nu = ca.SX.sym("nu", self.rows)
        b = f(q, p)
        H = ca.hessian(ca.dot(nu, b), q)[0]
        return numpy_function(ca.Function("bound_rows", [q, p, nu], [b, ca.jacobian(b, q), H]))

    def values(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        return self.derivatives(q, p, np.zeros(self.rows))[0].ravel()

    def newton(self, z0: np.ndarray, nu0: np.ndarray, p: np.ndarray, q_prev: np.ndarray,
               active: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Newton with the rows `active` held: (z, nu (all rows, 0 inactive), converged)."""
        A = np.flatnonzero(active)
        n, nz, a = self.n, self.nz, len(A)
        kkt = self.kkt.at(p, q_prev)

        def fun(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            z, nu_a = w[:nz], w[nz:]
            nu = np.zeros(self.rows)
            nu[A] = nu_a
            F, Jz = kkt(z)
            b, B, H = self.derivatives(z[:n], p, nu)
            BA = B[A]
            F = F.ravel().copy()
            F[:n] -= BA.T @ nu_a
            J = np.zeros((nz + a, nz + a))
            J[:nz, :nz] = Jz
            J[:n, :n] -= H
            J[:n, nz:] = -BA.T
            J[nz:, :n] = BA
            return np.concatenate([F, b.ravel()[A]]), J

        w, ok = damped_newton(fun, np.concatenate([z0, nu0[A]]))
        nu = np.zeros(self.rows)
        nu[A] = w[nz:]
        return w[:nz], nu, ok

    def solve(self, z0: np.ndarray, nu0: np.ndarray, p: np.ndarray, q_prev: np.ndarray,
              active: np.ndarray) -> BoundedPoint:
        """The KKT point with its active set settled (module docstring), from z0 and the
        guess `active`. Where that does not end at a minimum (Newton does not converge with a
        bound far from z0 held, or with two that cannot hold together; or it ends at a saddle
        of the criterion), the guess is made again: from z0 itself (the bounds within
        `tolerances.TOLERANCE_ACTIVE` of 0 there), none, then each bound alone."""
        near = self.values(z0[: self.n], p) < tolerances.TOLERANCE_ACTIVE
        point = self._settled(z0, nu0, p, q_prev, active)
        tried = [active]
        for guess in (near, np.zeros_like(active), *np.eye(self.rows, dtype=bool)):
            if point.ok:
                break
            if any(np.array_equal(guess, g) for g in tried):
                continue
            tried.append(guess)
            point = self._settled(z0, np.where(guess, nu0, 0.0), p, q_prev, guess)
        return point

    def _settled(self, z0: np.ndarray, nu0: np.ndarray, p: np.ndarray, q_prev: np.ndarray,
                 active: np.ndarray) -> BoundedPoint:
        """`solve` from one guess of the active set: a bound whose multiplier has the wrong sign
        released, a broken bound held, until neither happens (at most ROUNDS changes)."""
        active = active.copy()
        for _ in range(ROUNDS):
            z, nu, ok = self.newton(z0, nu0, p, q_prev, active)
            if not ok:
                return BoundedPoint(z, nu, active, False)
            b = self.values(z[: self.n], p)
            wrong = active & (nu < -tolerances.MULTIPLIER_SIGN)
            broken = ~active & (b < -tolerances.IN_REGION)
            if not wrong.any() and not broken.any():
                return BoundedPoint(z, nu, active, self.is_minimum(z, nu, p, active))
            if wrong.any():  # release the bound that pushes hardest the wrong way
                active[int(np.argmin(np.where(wrong, nu, np.inf)))] = False
            else:  # hold the bound broken furthest
                active[int(np.argmin(np.where(broken, b, np.inf)))] = True
            z0, nu0 = z, nu
        return BoundedPoint(z0, nu0, active, False)

    def is_minimum(self, z: np.ndarray, nu: np.ndarray, p: np.ndarray, active: np.ndarray) -> bool:
        """The reduced Hessian of L - mu^T c - nu^T b on the null space of [C; B_A] has no
        negative direction."""
        if not self.kkt.has_L:
            return True
        n = self.n
        K = self.kkt.at(p, z[:n])(z)[1]
        _, B, H = self.derivatives(z[:n], p, nu)
        C = np.vstack([K[n:, :n], B[active]])
        if C.shape[0] >= n:
            return True
        return bool(self.kkt.are_minima((K[:n, :n] - H)[None], C[None], np.zeros(n, dtype=int),
                                        classes=False)[0][0])

    def multipliers(self, q: np.ndarray, p: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares multipliers (mu, nu) of dL/dq = C^T mu + B_A^T nu at q: the start of
        `solve` from a point found otherwise (the per-sample optimiser's)."""
        n, nz = self.n, self.nz
        F, Jz = self.kkt.at(p, q)(np.concatenate([q, np.zeros(nz - n)]))
        _, B, _ = self.derivatives(q, p, np.zeros(self.rows))
        M = np.hstack([-Jz[:n, n:], B[active].T])
        x = np.linalg.lstsq(M, F[:n], rcond=None)[0]
        nu = np.zeros(self.rows)
        nu[np.flatnonzero(active)] = x[nz - n:]
        return np.concatenate([q, x[: nz - n]]), nu


def region_continuation(solver: SampleSolver, bounds: ca.Function, q_first: np.ndarray, *,
                        progress: Callable[[int], None] | None = None) -> ContinuationResult:
    """The continuation along the path with the sample bounds b(q; p) >= 0 (a tolerance region):
    every sample the top level's KKT point with its active set settled (`ActiveSetSolver.solve`),
    warm-started from the previous one; where that fails (a joint limit, a fold, the step bound)
    the per-sample optimiser with the bounds, its point then polished the same way. q_first
    must lie inside the region (the optimiser moves it there otherwise)."""
    form = solver.form
    pr = form.problem
    P, N, n = pr.params, pr.samples.N, form.n
    aset = ActiveSetSolver(solver.kkt, bounds)
    res = ContinuationResult(np.zeros((N, n)), np.zeros((N, form.z_size)))
    q = q_first if aset.values(q_first, P[0]).min(initial=np.inf) >= -tolerances.IN_REGION else \
        _optimum(solver, q_first, 0, q_first)
    active = aset.values(q, P[0]) < tolerances.TOLERANCE_ACTIVE
    z, nu = aset.multipliers(q, P[0], active)
    z_before = z
    for j in range(N):
        if j:
            guess = 2 * z - z_before if j > 1 else z
            point = aset.solve(guess, nu, P[j], res.Q[j - 1], active)
            if not _accepted(solver, point, res.Q[j - 1]):
                point = _by_optimiser(solver, aset, guess[:n], j, res.Q[j - 1])
                res.optimiser_samples.append(j)
            else:
                res.newton_samples += 1
            z_before, z, nu, active = z, point.z, point.nu, point.active
        res.Q[j], res.Z[j] = z[:n], z
        res.classes[j] = "min"
        side = solver.bounds.side(res.Q[j][None])[0]
        if side.any():
            res.limited.append(j)
            res.sides[j] = side
        if progress is not None:
            progress(j)
    return res


def _accepted(solver: SampleSolver, point: BoundedPoint, q_prev: np.ndarray) -> bool:
    q = point.z[: solver.n]
    return (point.ok and bool(solver.bounds.contains(q))
            and np.abs(q - q_prev).max() <= solver.max_step * (1 + tolerances.STEP_RTOL))


def _by_optimiser(solver: SampleSolver, aset: ActiveSetSolver, q0: np.ndarray, j: int,
                  q_prev: np.ndarray) -> BoundedPoint:
    """Sample j's per-sample optimum inside the region, polished by the active-set Newton
    where no joint limit holds it (its multipliers then least squares)."""
    p = solver.form.problem.params[j]
    q = _optimum(solver, q0, j, q_prev)
    active = aset.values(q, p) < tolerances.TOLERANCE_ACTIVE_OPTIMISER
    z, nu = aset.multipliers(q, p, active)
    if solver.bounds.side(q[None]).any():
        return BoundedPoint(z, nu, active, True)
    point = aset.solve(z, nu, p, q_prev, active)
    polished = point.ok and np.abs(point.z[: len(q)] - q).max() < tolerances.POLISH_DISTANCE
    return point if polished and bool(solver.bounds.contains(point.z[: len(q)])) else BoundedPoint(z, nu, active, True)


def _optimum(solver: SampleSolver, q0: np.ndarray, j: int, q_prev: np.ndarray) -> np.ndarray:
    """Sample j's per-sample optimum with the bounds, from the previous sample's configuration
    q_prev (inside the region) or else from q0."""
    pr = solver.form.problem
    opt = solver.optimiser
    p = pr.params[j]
    for x in (q_prev, q0):
        q, ok = opt.optimise(opt.onto_path(x, p), p, q_prev, 0.0)
        if ok:
            return q
    raise PlanningError("no configuration inside the tolerance region and within the joint limits meets the path "
                        "here (the per-sample optimiser found none from the previous sample's); widen path.tolerance",
                        sample=j, time=float(pr.samples.t[j]))
