"""The natural cubic spline through a joint path's samples, with its first two derivatives.

The same spline as `scipy.interpolate.CubicSpline(x, y, bc_type="natural")` (the tests
compare them), in numpy alone: `redplan plan` times every path through it, and importing
`scipy.interpolate` costs more than timing the path.

On knots x_0 < ... < x_{N-1} with steps h_k = x_{k+1} - x_k, the second derivatives m_k at
the knots solve the tridiagonal system (m_0 = m_{N-1} = 0, the natural end conditions)

    h_{k-1} m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_k m_{k+1} = 6 (d_k - d_{k-1}),  d_k = (y_{k+1} - y_k) / h_k,

which is strictly diagonally dominant, so elimination without pivoting (Thomas) is stable.
On [x_k, x_{k+1}], with t = x - x_k,

    y(x) = y_k + b_k t + m_k t^2 / 2 + (m_{k+1} - m_k) t^3 / (6 h_k),  b_k = d_k - h_k (2 m_k + m_{k+1}) / 6,

and outside [x_0, x_{N-1}] the end pieces are extended, as scipy does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NaturalCubicSpline:
    x: np.ndarray  # (N,) increasing knots
    y: np.ndarray  # (N, n) values at the knots
    m: np.ndarray  # (N, n) second derivatives at the knots

    def __call__(self, xi: float | np.ndarray, order: int = 0) -> np.ndarray:
        """The spline (order 0) or its first, second or third derivative (piecewise constant) at
        xi: shape (n,) for a scalar xi, (len(xi), n) for an array."""
        if order not in (0, 1, 2, 3):
            raise ValueError(f"order must be 0, 1, 2 or 3, got {order}")
        xs = np.asarray(xi, dtype=float)
        flat = np.atleast_1d(xs)
        k = np.clip(np.searchsorted(self.x, flat, side="right") - 1, 0, len(self.x) - 2)
        h = (self.x[k + 1] - self.x[k])[:, None]
        t = (flat - self.x[k])[:, None]
        m0, m1, y0 = self.m[k], self.m[k + 1], self.y[k]
        b = (self.y[k + 1] - y0) / h - h * (2 * m0 + m1) / 6
        c3 = (m1 - m0) / (6 * h)
        if order == 0:
            out = y0 + t * (b + t * (m0 / 2 + t * c3))
        elif order == 1:
            out = b + t * (m0 + 3 * t * c3)
        elif order == 2:
            out = m0 + 6 * t * c3
        else:
            out = np.broadcast_to(6 * c3, (len(flat), c3.shape[1])).copy()
        return out[0] if xs.ndim == 0 else out


def natural_cubic_spline(x: np.ndarray, y: np.ndarray) -> NaturalCubicSpline:
    """The natural cubic spline through (x_k, y_k); y of shape (N,) or (N, n), N >= 2."""
    x = np.asarray(x, dtype=float)
    y2 = np.asarray(y, dtype=float).reshape(len(x), -1)
    N = len(x)
    if N < 2 or np.any(np.diff(x) <= 0):
        raise ValueError("a spline needs at least two strictly increasing knots")
    m = np.zeros_like(y2)
    if N > 2:
        h = np.diff(x)
        d = np.diff(y2, axis=0) / h[:, None]
        rhs = 6 * (d[1:] - d[:-1])  # rows k = 1 .. N-2
        diag = 2 * (h[:-1] + h[1:])
        sub = h[1:-1]  # the coupling of rows k and k+1
        # forward elimination, then back substitution (Thomas)
        c = np.zeros(N - 2)
        for i in range(N - 2):
            den = diag[i] - (sub[i - 1] * c[i - 1] if i else 0.0)
            if i < N - 3:
                c[i] = sub[i] / den
            rhs[i] = (rhs[i] - (sub[i - 1] * rhs[i - 1] if i else 0.0)) / den
        for i in range(N - 4, -1, -1):
            rhs[i] -= c[i] * rhs[i + 1]
        m[1:-1] = rhs
    return NaturalCubicSpline(x, y2, m)
