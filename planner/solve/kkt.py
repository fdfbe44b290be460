"""The top level's KKT system at one sample, evaluated on numpy arrays.

With the top level's objective L, task residual e and tracked functions h - h_d,
    F(z) = [dL/dq - C^T mu; e; h - h_d],  z = [q; mu],  C = d[e; h]/dq,
and F = [e; h - h_d] with z = q when the level has no objective and no free
direction. `KKTSystem` gives F and dF/dz, least-squares multipliers, and the
second-order test: the reduced Hessian Z^T (d2L/dq2 - sum mu_i d2c_i/dq2) Z (Z
an orthonormal null basis of C and of the joints held at a bound) has no
negative eigenvalue at a minimum.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner import tolerances
from planner.solve.conditions import SampleClass, classes_from, least_squares_multipliers, reduced_eigenvalues
from planner.solve.formulation import Formulation

Residual = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Residual2 = Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]]  # value, gradient, Hessian


SHORT_STEP = 1.0 / 16  # a Newton step halved to this or less is "short"
MAX_SHORT = 3  # consecutive short steps after which Newton gives up


def _newton_step(F: np.ndarray, J: np.ndarray) -> np.ndarray | None:
    """The Newton step dw = -J^-1 F; None where J is singular or the step is not finite."""
    try:
        dw = np.linalg.solve(J, -F)
    except np.linalg.LinAlgError:
        return None
    return dw if np.all(np.isfinite(dw)) else None


def damped_newton(fun: Residual, w0: np.ndarray, *, tol: float = tolerances.NEWTON,
                  max_iterations: int = 25, max_short: int | None = MAX_SHORT) -> tuple[np.ndarray, bool]:
    """Newton's method with step halving on the max-norm of the residual. It gives up after
    `max_short` consecutive short steps (`SHORT_STEP`; None: never): it is then crawling towards
    a minimum of the residual that is not a root (an optimum beyond a joint limit, say), at a
    dozen evaluations a step, far outside the region where Newton converges."""
    w = w0.copy()
    F, J = fun(w)
    norm = np.abs(F).max(initial=0.0)
    short = 0
    for _ in range(max_iterations):
        if norm < tol:
            return w, True
        dw = _newton_step(F, J)
        if dw is None:
            return w, False
        step = 1.0
        for _ in range(12):
            wt = w + step * dw
            Ft, Jt = fun(wt)
            nt = np.abs(Ft).max(initial=0.0)
            if nt < norm or nt < tol:
                break
            step *= 0.5
        else:
            return w, False
        short = short + 1 if step <= SHORT_STEP and nt >= tol else 0
        if max_short is not None and short >= max_short:
            return wt, False
        w, F, J, norm = wt, Ft, Jt, nt
    return w, norm < tol * 10


def plain_newton(fun: Residual, w0: np.ndarray, *, tol: float = tolerances.NEWTON,
                 max_iterations: int = 12) -> tuple[np.ndarray, bool]:
    """Newton's method with full steps, for a start next to the root (the residual's rows in
    different units may grow at first, which step halving on its max-norm would refuse):
    converged below `tol` within `max_iterations`, or not."""
    w = w0.copy()
    for _ in range(max_iterations):
        F, J = fun(w)
        if np.abs(F).max(initial=0.0) < tol:
            return w, True
        dw = _newton_step(F, J)
        if dw is None:
            return w, False
        w = w + dw
    return w, bool(np.abs(fun(w)[0]).max(initial=0.0) < tol)


class KKTSystem:
    """F, dF/dz, multipliers and the second-order test of one problem's top level."""

    def __init__(self, form: Formulation) -> None:
        self.form = form
        self.n = form.n
        self.z_size = form.z_size
        self.has_L = form.has_L
        self.hd = form.problem.levels[0].h_target

    def at(self, p: np.ndarray, q_prev: np.ndarray) -> Residual:
        """z -> (F, dF/dz) at one sample. The careful path calls it hundreds of times per plan,
        so it goes to the compiled code through a buffer (`NumpyFunction`)."""
        f = self.form.direct("kkt")
        hd = self.hd

        def fun(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            F, Jz = f(z, p, hd, q_prev)
            return F.ravel(), Jz

        return fun

    def newton(self, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray) -> tuple[np.ndarray, bool]:
        return damped_newton(self.at(p, q_prev), z0)

    def newton_held(self, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray, side: np.ndarray,
                    bound: np.ndarray) -> tuple[np.ndarray, bool]:
        """Newton with the joints where side != 0 held at `bound`; unknowns [q; mu; nu], nu the
        bound multipliers."""
        A = np.flatnonzero(side)
        n, nz = self.n, self.z_size
        E = np.zeros((n, len(A)))
        E[A, np.arange(len(A))] = 1.0
        b = bound[A]
        kkt = self.at(p, q_prev)

        def fun(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            z, nu = w[:nz], w[nz:]
            F, Jz = kkt(z)
            F[:n] -= E @ nu
            top = np.hstack([Jz, np.zeros((nz, len(A)))])
            top[:n, nz:] = -E
            bottom = np.hstack([E.T, np.zeros((len(A), nz - n + len(A)))])
            return np.concatenate([F, z[A] - b]), np.vstack([top, bottom])

        return damped_newton(fun, np.concatenate([z0, np.zeros(len(A))]))

    def newton_clear(self, w0: np.ndarray, p: np.ndarray, q_prev: np.ndarray, clearance: Residual2
                     ) -> tuple[np.ndarray, bool]:
        """Newton on the KKT system with the clearance constraint g(q) >= 0 active, unknowns
        w = [q; mu; nu]: [dL/dq - C^T mu - nu dg/dq; c; g] = 0, L the objective or,
        without one, |q - q_prev|^2 / 2. `clearance`: q -> (g, dg/dq, d2g/dq2)."""
        return damped_newton(self.clear_residual(p, q_prev, clearance), w0)

    def clear_residual(self, p: np.ndarray, q_prev: np.ndarray, clearance: Residual2) -> Residual:
        """w = [q; mu; nu] -> (F, dF/dw) of `newton_clear`'s system."""
        n, nz = self.n, self.z_size
        kkt = self.at(p, q_prev)

        def fun(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            z, nu = w[:nz], w[nz]
            F, Jz = kkt(z)
            g, dg, d2g = clearance(z[:n])
            F[:n] -= nu * dg
            J = np.zeros((nz + 1, nz + 1))
            J[:nz, :nz] = Jz
            J[:n, :n] -= nu * d2g
            J[:n, nz] = -dg
            J[nz, :n] = dg
            return np.concatenate([F, [g]]), J

        return fun

    def multipliers(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """z = [q; mu] with the least-squares multipliers of dL/dq = C^T mu at q."""
        extra = self.z_size - self.n
        if extra == 0:
            return q.copy()
        F, Jz = self.at(p, q)(np.concatenate([q, np.zeros(extra)]))
        CT = -Jz[: self.n, self.n :]  # the top block of dF/dmu is -C^T
        return np.concatenate([q, np.linalg.lstsq(CT, F[: self.n], rcond=None)[0]])

    def is_minimum(self, z: np.ndarray, p: np.ndarray, side: np.ndarray | None = None) -> bool:
        """The reduced Hessian has no negative direction (a minimum, or degenerate); joints held
        at a bound (side != 0) are constraints too."""
        if not self.has_L:
            return True
        side = np.zeros(self.n, dtype=int) if side is None else side
        n = self.n
        K = self.at(p, z[:n])(z[: self.z_size])[1]  # [[H, -C^T], [C, 0]]; q_prev enters only without L
        return bool(self.are_minima(K[None, :n, :n], K[None, n:, :n], side, classes=False)[0][0])

    def is_minimum_clear(self, w: np.ndarray, p: np.ndarray, clearance: Residual2) -> bool:
        """`is_minimum` at w = [q; mu; nu] with the clearance active (`newton_clear`): the reduced
        Hessian of L - mu c - nu g on the null space of [C; dg/dq] has no negative direction."""
        if not self.has_L:
            return True
        n, nz = self.n, self.z_size
        K = self.at(p, w[:n])(w[:nz])[1]
        _, dg, d2g = clearance(w[:n])
        C = np.vstack([K[n:, :n], dg[None, :]])
        if C.shape[0] >= n:  # no free direction left on the constraint
            return True
        H = K[:n, :n] - w[nz] * d2g
        return bool(self.are_minima(H[None], C[None], np.zeros(n, dtype=int), classes=False)[0][0])

    def held_classes(self, W: np.ndarray, H: np.ndarray, C: np.ndarray, P: np.ndarray) -> list[SampleClass]:
        """The classes of samples solved with joints held at a bound (W = [q; mu; nu] rows, their
        Lagrangian Hessians H(mu) and constraint Jacobians C), as
        `StationarityModel.classify` reports every sample: the reduced Hessian on the null space
        of C alone, at the least-squares multipliers lam of dL/dq = C^T lam. With the bound,
        dL/dq = C^T mu + nu, so lam differs from mu, and
            H(lam) = H(mu) + d2((mu - lam)^T c)/dq2,
        which needs the equalities' second derivatives only, not the criterion's."""
        n, nz = self.n, self.z_size
        mu = W[:, n:nz]
        g = np.einsum("kri,kr->ki", C, mu) + W[:, nz:]
        H_lam = H + self.form.curvatures(W[:, :n], P, mu - least_squares_multipliers(C, g))
        return classes_from(reduced_eigenvalues(H_lam, C), H_lam)

    def are_minima(self, H: np.ndarray, C: np.ndarray, side: np.ndarray, *,
                   classes: bool = True) -> tuple[np.ndarray, list[SampleClass] | None]:
        """`is_minimum` at many samples at once from their Lagrangian Hessians H (N x n x n) and
        constraint Jacobians C (N x (m + k) x n), the joints where side != 0 held at every
        sample; with no joint held, also the samples' classes (same reduced Hessian)."""
        N = len(H)
        if not self.has_L or N == 0:
            return np.ones(N, dtype=bool), None
        n = self.n
        if side.any():
            E = np.eye(n)[np.flatnonzero(side)]
            C = np.concatenate([C, np.broadcast_to(E, (N, *E.shape))], axis=1)
            if C.shape[1] >= n:
                return np.ones(N, dtype=bool), None
        ev = reduced_eigenvalues(H, C)
        ok = ev.min(axis=1) >= -tolerances.MINIMUM_RTOL * np.maximum(np.abs(ev).max(axis=1), tolerances.TINY)
        return ok, (None if side.any() or not classes else classes_from(ev, H))
