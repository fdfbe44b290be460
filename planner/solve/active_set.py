"""The top level's optimum at one sample with a set of sample bounds b(q; p) >= 0 active.

With the active rows A held as equalities, Newton's method solves

    [dL/dq - C^T mu - B_A^T nu;  c;  b_A] = 0,    w = [q; mu; nu],  B = db/dq,

L the objective (or |q - q_prev|^2 / 2 without one). The active set is settled at the
sample: a multiplier of the wrong sign (nu_i < 0: the bound pushes the optimum the wrong
way) releases its bound, a bound broken by the point (b_i < 0) is added, until neither
happens (KKT: stationarity, feasibility, nu >= 0, complementarity); then the reduced
Hessian on the null space of [C; B_A] must have no negative direction (a minimum).
"""

from __future__ import annotations

from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.numerics.codegen import NumpyFunction, numpy_function
from planner.solve.kkt import KKTSystem, damped_newton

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
        guess `active`."""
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
