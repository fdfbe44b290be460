"""The symbolic LDL^T factorisation against numpy, and finite at singular matrices."""

from __future__ import annotations

import casadi as ca
import numpy as np

from planner.numerics import spd


def _functions(k: int, cols: int) -> ca.Function:
    S = ca.SX.sym("S", k, cols)
    B = ca.SX.sym("B", k, 3)
    f = spd.ldl(S @ S.T)
    return ca.Function("f", [S, B], [spd.det(f), spd.solve(f, B), spd.inverse_trace(f), f.L, f.d])


def test_ldl_matches_numpy_on_positive_definite_matrices():
    rng = np.random.default_rng(4)
    for k in (1, 2, 3, 6):
        fun = _functions(k, k + 1)
        for _ in range(20):
            S, B = rng.normal(size=(k, k + 1)), rng.normal(size=(k, 3))
            A = S @ S.T
            det, X, tr, L, d = (np.array(v) for v in fun(S, B))
            np.testing.assert_allclose(L @ np.diag(d.ravel()) @ L.T, A, rtol=0, atol=1e-12 * np.abs(A).max())
            assert np.allclose(np.triu(L, 1), 0) and np.allclose(np.diag(L), 1)
            assert abs(det.item() / np.linalg.det(A) - 1) < 1e-10
            np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-9, atol=1e-12)
            assert abs(tr.item() / np.trace(np.linalg.inv(A)) - 1) < 1e-10


def test_singular_matrices_give_finite_factors_and_a_floored_determinant():
    """Rank-deficient A (two equal rows of S, or a zero row) would divide by a zero pivot; the
    pivots are floored at PIVOT_FLOOR tr(A), so everything stays finite and det(A) is as small
    as the floor makes it."""
    fun = _functions(6, 7)
    rng = np.random.default_rng(5)
    S, B = rng.normal(size=(6, 7)), rng.normal(size=(6, 3))
    for row, value in ((5, S[4]), (2, np.zeros(7))):
        T = S.copy()
        T[row] = value
        det, X, tr, L, d = (np.array(v) for v in fun(T, B))
        assert all(np.isfinite(v).all() for v in (det, X, tr, L, d))
        A = T @ T.T
        assert d.min() >= spd.PIVOT_FLOOR * np.trace(A) * (1 - 1e-12)
        # det = the floored pivot times the rest's determinant, at most its diagonal's product (Hadamard)
        rest = np.prod(np.delete(np.diag(A), row))
        assert 0 <= det.item() <= 2 * spd.PIVOT_FLOOR * np.trace(A) * rest
