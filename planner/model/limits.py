"""Joint bounds: the one owner of their finite substitutes and of the limit tests.

A robot's bounds are -inf / +inf where a joint has none. Each consumer needs a
different finite stand-in, named here once: NLP bounds (Ipopt reads +-1e20 as
none), a box to draw random starts from (one turn, +-pi), and the reference
configuration of an unbounded joint (+-pi/4 around zero). Whether q is within
the limits, and which joints sit at a bound, are decided here with the
tolerances of `planner.tolerances`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import tolerances

NLP_INFINITY = 1e20  # Ipopt's "no bound"
START_HALF_RANGE = np.pi  # rad: random starts of an unbounded joint lie in one turn
REFERENCE_HALF_RANGE = np.pi / 4  # rad: reference configuration span of an unbounded joint


@dataclass(frozen=True, eq=False)
class JointBounds:
    """lower and upper [rad or m] per model joint; -inf / +inf where unbounded."""

    lower: np.ndarray
    upper: np.ndarray

    def nlp_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounds as NLP solvers take them (+-1e20 where unbounded)."""
        return _finite(self.lower, -NLP_INFINITY), _finite(self.upper, NLP_INFINITY)

    def start_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Where random starts are drawn (one turn where unbounded)."""
        return _finite(self.lower, -START_HALF_RANGE), _finite(self.upper, START_HALF_RANGE)

    def middle(self) -> np.ndarray:
        """The reference configuration: mid-range, +-pi/4 around zero where unbounded."""
        return 0.5 * (_finite(self.lower, -REFERENCE_HALF_RANGE) + _finite(self.upper, REFERENCE_HALF_RANGE))

    def contains(self, q: np.ndarray, tol: float = tolerances.IN_LIMITS) -> np.ndarray:
        """Per row of q (N x n, or one configuration): within the limits."""
        return np.asarray(((q >= self.lower - tol) & (q <= self.upper + tol)).all(axis=-1))

    def side(self, q: np.ndarray, tol: float = tolerances.AT_LIMIT) -> np.ndarray:
        """-1 / +1 where q sits at its lower / upper bound, else 0 (same shape as q)."""
        return np.where(np.abs(q - self.lower) < tol, -1, np.where(np.abs(q - self.upper) < tol, 1, 0))

    def violated(self, q: np.ndarray, tol: float = tolerances.IN_LIMITS) -> np.ndarray:
        """-1 / +1 where q is below / above its bound by more than tol, else 0."""
        return np.where(q < self.lower - tol, -1, np.where(q > self.upper + tol, 1, 0))

    def bound_of(self, side: np.ndarray) -> np.ndarray:
        """The bound each joint with side -1 / +1 is held at (0 where side is 0)."""
        return np.where(side < 0, self.lower, np.where(side > 0, self.upper, 0.0))


def _finite(a: np.ndarray, fill: float) -> np.ndarray:
    return np.where(np.isfinite(a), a, fill)
