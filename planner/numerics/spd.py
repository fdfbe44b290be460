"""Symbolic LDL^T factorisation of symmetric positive (semi)definite CasADi matrices.

A = L diag(d) L^T with L unit lower triangular, by the outer-product algorithm without
pivoting (positive definite matrices need none). Determinants, solves and inverse traces
from it cost O(k^3) operations; CasADi's SX `det` expands by cofactors (O(k!)) and `inv`
and `solve` go through a QR factorisation, several times larger at k = 6, which matters
most in second derivatives (the Newton systems differentiate a criterion twice).

Each pivot is floored at `PIVOT_FLOOR` tr(A): on a positive definite matrix the factors
are exact, and at or near a singular one they stay finite (CasADi's `ldl` divides by a
zero pivot). The floor is relative to the trace, so it is invariant to the matrix's units.
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca

from planner import tolerances

PIVOT_FLOOR = tolerances.PIVOT_FLOOR  # relative to tr(A)


class LDL(NamedTuple):
    """A = L diag(d) L^T: L (k x k, unit lower triangular) and the pivots d (k)."""

    L: ca.SX
    d: ca.SX


def ldl(A: ca.SX) -> LDL:
    """LDL^T factors of the symmetric k x k matrix A (its lower triangle is read)."""
    k = A.shape[0]
    floor = PIVOT_FLOOR * ca.trace(A)
    L = ca.SX.eye(k)
    d = ca.SX.zeros(k)
    for j in range(k):
        dj = A[j, j] - sum((L[j, i] ** 2 * d[i] for i in range(j)), ca.SX(0))
        d[j] = ca.fmax(dj, floor)
        for r in range(j + 1, k):
            L[r, j] = (A[r, j] - sum((L[r, i] * L[j, i] * d[i] for i in range(j)), ca.SX(0))) / d[j]
    return LDL(L, d)


def det(f: LDL) -> ca.SX:
    """det(A) = prod_j d_j."""
    out = f.d[0]
    for j in range(1, f.d.shape[0]):
        out = out * f.d[j]
    return out


def _forward(L: ca.SX, B: ca.SX) -> ca.SX:
    """L^-1 B for unit lower triangular L."""
    X = ca.SX(B)
    for r in range(1, L.shape[0]):
        X[r, :] = X[r, :] - L[r, :r] @ X[:r, :]
    return X


def solve(f: LDL, B: ca.SX) -> ca.SX:
    """A^-1 B = L^-T diag(d)^-1 L^-1 B."""
    Y = _forward(f.L, B) / ca.repmat(f.d, 1, B.shape[1])
    k = f.L.shape[0]
    X = ca.SX(Y)
    for r in range(k - 2, -1, -1):
        X[r, :] = X[r, :] - f.L[r + 1 :, r].T @ X[r + 1 :, :]
    return X


def inverse_trace(f: LDL) -> ca.SX:
    """tr(A^-1) = sum_ij (L^-1)_ij^2 / d_i."""
    Linv = _forward(f.L, ca.SX.eye(f.L.shape[0]))
    return ca.sum1(ca.sum2(Linv**2) / f.d)
