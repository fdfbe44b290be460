"""Kinematic functions: optimality conditions and direct functions.

For a criterion L(q) the additional task is its stationarity on the self-motion
manifold {q : f(q) = Y_d}:

- cofactor form (r = 1):   Phi(q) = N_e(q) dL/dtheta = 0, N_e the generalised
  cross product of the rows of J_e (its i-th entry is (-1)^(i+1) times the
  determinant of J_e without column i), so N_e J_e^T = 0;
- multiplier form (any r): dL/dq - J_e^T lambda - (dh/dq)^T mu = 0 with
  multipliers lambda (m) and mu (one per direct function h at the same level).

Direct functions h(q) = h_d add rows of their own; with both present,
stationarity is taken on the smaller manifold where f and h are fixed.

Second-order classification uses the reduced Hessian of the Lagrangian
Z^T (d2L/dq2 - sum lambda_i d2e_i/dq2 - sum mu_j d2h_j/dq2) Z, Z an orthonormal
basis of the null space of the active constraint Jacobian.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import casadi as ca
import numpy as np

from planner import tolerances
from planner.numerics.cache import FunctionCache
from planner.numerics.codegen import compiled_lazily, derived_key

Form = Literal["cofactor", "multiplier"]
SampleClass = Literal["min", "max", "saddle", "degenerate", "none"]


def cofactor_vector(A: ca.SX) -> ca.SX:
    """Generalised cross product of the k = n - 1 rows of A (k x n): N with A N = 0.

    N_i = (-1)^i det(A without column i) (0-based i). For the planar 3R arm in
    absolute angles, J = [[-s1, -s2, -s3], [c1, c2, c3]] gives
    N = [sin(th3 - th2), sin(th1 - th3), sin(th2 - th1)].
    """
    k, n = A.shape
    if k != n - 1:
        raise ValueError(f"cofactor vector needs n - 1 rows, got {k} x {n}")
    cols = []
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        sub = A[:, keep]
        cols.append((-1) ** i * (_det(sub) if k > 0 else ca.SX(1)))
    return ca.vertcat(*cols)


def cofactor_signs(A: np.ndarray, z: np.ndarray) -> np.ndarray:
    """sign(z . N(A)) for a batch (A: K x k x n with k = n - 1, z: K x n), numerically:
    expanding det([A; z^T]) along its last row gives (-1)^k z . N, so no symbolic cofactor
    vector (7 determinants of 6 x 6 minors for a 6-D task on 7 joints) is needed."""
    k = A.shape[1]
    return (-1) ** k * np.sign(np.linalg.det(np.concatenate([A, z[:, None, :]], axis=1)))


def _unvec(flat: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """N x rows x cols matrices from the rows of `flat`, each a `ca.vec` (column-major)."""
    return flat.reshape(len(flat), cols, rows).transpose(0, 2, 1)


def _det(A: ca.SX) -> ca.SX:
    """Determinant by Laplace expansion with shared minors (k <= 7 is cheap)."""
    k = A.shape[0]
    if k == 1:
        return A[0, 0]
    if k == 2:
        return A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    # dynamic programming over column subsets, expanding rows top to bottom
    minors: dict[tuple[int, ...], ca.SX] = {(c,): A[k - 1, c] for c in range(k)}
    for size in range(2, k + 1):
        row = k - size
        new: dict[tuple[int, ...], ca.SX] = {}
        for cols in itertools.combinations(range(k), size):
            acc = ca.SX(0)
            for pos, c in enumerate(cols):
                rest = cols[:pos] + cols[pos + 1 :]
                acc += (-1) ** pos * A[row, c] * minors[rest]
            new[cols] = acc
        minors = new
    return minors[tuple(range(k))]


def null_bases(A: np.ndarray) -> np.ndarray:
    """Orthonormal null-space bases (N x n x (n - k)) of a stack of full-row-rank k x n
    matrices (N x k x n), from complete QR factorisations of their transposes (three
    times cheaper than batched SVD)."""
    k = A.shape[1]
    Qf, _ = np.linalg.qr(A.transpose(0, 2, 1), mode="complete")
    return Qf[:, :, k:]


def least_squares_multipliers(C: np.ndarray, g: np.ndarray) -> np.ndarray:
    """lam (N x rows) minimising |g - C^T lam| at each of a stack of constraint Jacobians C
    (N x rows x n) and gradients g (N x n), by batched pseudo-inverses (a task row can be
    degenerate, e.g. z of a planar arm)."""
    return np.einsum("kij,kj->ki", np.linalg.pinv(C.transpose(0, 2, 1)), g)


def reduced_eigenvalues(H: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Eigenvalues (N x r) of the reduced Hessians Z^T H Z, Z orthonormal null bases of C
    (H: N x n x n, C: N x rows x n)."""
    Z = null_bases(C)
    return np.linalg.eigvalsh(Z.transpose(0, 2, 1) @ H @ Z)


def classes_from(ev: np.ndarray, H: np.ndarray, rtol: float = tolerances.MINIMUM_RTOL) -> list[SampleClass]:
    """Sample classes from reduced-Hessian eigenvalues, zero within rtol |H|_2."""
    # |H|_2 of the symmetric Hessians from their eigenvalues
    tol = rtol * np.maximum(np.abs(np.linalg.eigvalsh(H)).max(axis=1), tolerances.TINY)[:, None]
    # first match wins: min, max, degenerate, saddle
    cls = np.where((ev > tol).all(axis=1), "min",
                   np.where((ev < -tol).all(axis=1), "max",
                            np.where((np.abs(ev) <= tol).any(axis=1), "degenerate", "saddle")))
    return cls.tolist()


@dataclass
class StationarityModel:
    """Symbolic and numeric optimality conditions for one priority level.

    q: model coordinates; S: q = S theta; L: combined criterion of the level
    (None when the level only tracks direct functions); e: task residual e(q; p);
    J: geometric task Jacobian (model coordinates); h: direct functions (k).
    """

    q: ca.SX
    p: ca.SX
    S: np.ndarray
    L: ca.SX | None
    e: ca.SX
    J: ca.SX
    h: ca.SX  # k x 1 (possibly 0 x 1)
    _cache: FunctionCache = field(default_factory=FunctionCache, init=False, repr=False)

    @property
    def objective(self) -> ca.SX:
        """L, for the methods that need one (a level without L has no optimality condition)."""
        if self.L is None:
            raise ValueError("this level has no criterion to be stationary")
        return self.L

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def m(self) -> int:
        return self.e.shape[0]

    @property
    def k(self) -> int:
        return self.h.shape[0]

    @property
    def r_left(self) -> int:
        """Degrees of freedom the optimisation part acts on."""
        return self.n - self.m - self.k

    @cached_property
    def A_user(self) -> ca.SX:
        """Constraint Jacobian rows [J; dh/dq^T] in user coordinates."""
        Su = ca.DM(self.S)
        rows = [self.J @ Su]
        if self.k:
            rows.append(ca.jacobian(self.h, self.q) @ Su)
        return ca.vertcat(*rows)

    @cached_property
    def grad_user(self) -> ca.SX:
        return ca.DM(self.S).T @ ca.gradient(self.objective, self.q)

    def phi_cofactor(self) -> ca.SX:
        """Phi = N(A) dL/dtheta (1 row); needs r_left == 1."""
        return ca.dot(cofactor_vector(self.A_user), self.grad_user)

    def phi_multiplier(self, lam: ca.SX) -> ca.SX:
        """dL/dq - [de/dq; dh/dq]^T [lambda; mu] (n rows)."""
        C = ca.vertcat(ca.jacobian(self.e, self.q), ca.jacobian(self.h, self.q)) if self.k else ca.jacobian(
            self.e, self.q
        )
        return ca.gradient(self.objective, self.q) - C.T @ lam

    # ---- numerics over many samples (mapped CasADi functions, batched numpy) ---------------
    @cached_property
    def _primitives(self) -> ca.Function:
        """What the numeric functions below are derived from (their compile-cache key)."""
        return ca.Function("stationarity", [self.q, self.p], [self.objective, self.e, self.J, self.h])

    def _compiled(self, name: str, build: Callable[[], ca.Function]) -> ca.Function:
        return compiled_lazily(name, derived_key(f"{name} S={np.asarray(self.S).tolist()}", [self._primitives],
                                                 [__name__]), build)

    @cached_property
    def _report_fn(self) -> ca.Function:
        return self._compiled("report", lambda: ca.Function(
            "report", [self.q, self.p], [ca.vec(self.A_user), self.grad_user, self.objective]))

    @cached_property
    def _constraints(self) -> ca.SX:
        """c = [e; h] (m + k rows), the equalities the multipliers belong to."""
        return ca.vertcat(self.e, self.h) if self.k else self.e

    def _constraint_function(self) -> ca.Function:
        C = ca.jacobian(self._constraints, self.q)
        g = ca.gradient(self.objective, self.q)
        return ca.Function("constraint_jac", [self.q, self.p], [ca.vec(C), g])

    @cached_property
    def _constraint_fn(self) -> ca.Function:
        return self._compiled("constraint_jac", self._constraint_function)

    def _lagrangian_function(self) -> ca.Function:
        lam = ca.SX.sym("lam", self.m + self.k)
        c = self._constraints
        H = ca.hessian(self.objective - ca.dot(lam, c), self.q)[0]
        return ca.Function("lagrangian_hessian", [self.q, self.p, lam], [ca.vec(H), ca.vec(ca.jacobian(c, self.q))])

    @cached_property
    def _lagrangian_fn(self) -> ca.Function:
        return self._compiled("lagrangian_hessian", self._lagrangian_function)

    def _mapped(self, f: ca.Function, *args: np.ndarray) -> list[np.ndarray]:
        """f over the rows of every argument; outputs as N x (output size) arrays."""
        N = len(args[0])
        return [o.T for o in self._cache.mapped(f, N)(*[np.asarray(a, dtype=float).T for a in args])]

    def hessians(self, Q: np.ndarray, P: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hessians of the Lagrangian L - lam^T [e; h] (N x n x n) and constraint Jacobians
        (N x (m + k) x n) at the rows of Q, P and lam (the multipliers)."""
        H, C = self._mapped(self._lagrangian_fn, Q, P, lam)
        return H.reshape(len(Q), self.n, self.n), _unvec(C, self.m + self.k, self.n)  # H is symmetric

    def residuals(self, Q: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reporting residual per sample: (N x r_left) values of Z^T dL/dtheta, and the
        relative residual |Z^T dL/dtheta| / max_k |dL/dtheta(q_k)| (Z orthonormal; for
        r_left = 1 its sign follows the cofactor vector). The denominator is the
        criterion's gradient scale along the plan, not the local gradient, which
        vanishes at unconstrained optima."""
        N = len(Q)
        r = max(self.r_left, 0)
        if self.L is None or r == 0:
            return np.zeros((N, r)), np.zeros(N)
        A, g, L = self._mapped(self._report_fn, Q, P)
        A = _unvec(A, self.m + self.k, self.n)
        Z = null_bases(A)  # N x n x r
        if r == 1:
            Z[cofactor_signs(A, Z[:, :, 0]) < 0] *= -1
        out = np.einsum("kir,ki->kr", Z, g)
        # floor: where the criterion sits at an unconstrained optimum everywhere, its gradient
        # is zero and so is any meaningful residual
        denom = max(np.linalg.norm(g, axis=1).max(), tolerances.GRADIENT_FLOOR * (1.0 + np.abs(L).max()))
        return out, np.linalg.norm(out, axis=1) / denom

    def classify(self, Q: np.ndarray, P: np.ndarray, *, rtol: float = tolerances.MINIMUM_RTOL) -> list[SampleClass]:
        """Class of every sample from the reduced Hessian of the Lagrangian."""
        N = len(Q)
        if self.L is None or self.r_left <= 0:
            return ["none"] * N
        C, g = self._mapped(self._constraint_fn, Q, P)
        C = _unvec(C, self.m + self.k, self.n)
        H, _ = self.hessians(Q, P, least_squares_multipliers(C, g))  # dL/dq = C^T lam
        return classes_from(reduced_eigenvalues(H, C), H, rtol)
