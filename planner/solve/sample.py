"""One sample of the continuation: Newton's point, a joint limit's, or the optimiser's.

At a sample the top level's KKT system is solved by Newton's method from a guess.
The point is accepted when it is within the joint limits, a minimum of the
reduced Hessian (for minimised criteria) and, after the first sample, within
`max_step` of the previous one. Otherwise, in this order: Newton with the joints
that leave their limits held at them (active set), then the per-sample optimiser
(a fold: the optimum lies on another branch), whose point Newton polishes; where
no point meets the tracked rows, their weighted least-squares compromise.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from planner import tolerances
from planner.solve.formulation import Formulation
from planner.solve.kkt import KKTSystem
from planner.solve.optimiser import SampleOptimiser

ACTIVE_SET_ROUNDS = 4


class SampleStatus(Enum):
    """How a sample was solved."""

    NEWTON = "newton"  # a regular KKT point by Newton's method (a held bound included)
    OPTIMISER = "optimiser"  # the per-sample optimiser's optimum (a fold or a limit)
    UNMET = "unmet"  # the top level's hard rows cannot be met here (least-squares compromise)


@dataclass
class SampleSolution:
    q: np.ndarray
    z: np.ndarray  # [q; mu] (and nu where joints are held)
    status: SampleStatus
    side: np.ndarray | None = None  # -1 / +1 where a joint is held at its lower / upper limit

    @property
    def held(self) -> bool:
        """A joint limit holds the optimum."""
        return self.side is not None


class SampleSolver:
    """The per-sample policy of one problem: Newton, active set, optimiser."""

    def __init__(self, form: Formulation) -> None:
        self.form = form
        pr = form.problem
        self.n = form.n
        self.k = form.k
        self.kkt = KKTSystem(form)
        self.optimiser = SampleOptimiser(form)
        self.bounds = self.optimiser.bounds  # the joint limits of the problem's constraints
        self.max_step = pr.options.max_step
        self.sense_min = form.has_L

    def solve(self, guess: np.ndarray, z_prev: np.ndarray | None, p: np.ndarray,
              q_prev: np.ndarray, check_step: bool) -> SampleSolution:
        kkt = self.kkt
        z0 = z_prev.copy() if z_prev is not None else kkt.multipliers(guess, p)
        z0[: self.n] = guess
        z, ok = kkt.newton(z0, p, q_prev)
        q = z[: self.n]
        # Newton's point, tested once: within the limits and a minimum (where L is minimised),
        # then its step
        regular = ok and self.acceptable(q, z, p, q_prev, check_step=False)
        if regular and (not check_step or self._step_ok(q, q_prev)):
            return SampleSolution(q, z, SampleStatus.NEWTON)
        if self.form.has_L:
            # a joint limit may hold the optimum: Newton with the active bounds as equalities,
            # those of the previous sample and those Newton's point crosses; where together they
            # are more than the free directions (one limit taking over from another), each alone
            prev = self.bounds.side(q_prev)
            crossed = np.where(q < self.bounds.lower, -1, np.where(q > self.bounds.upper, 1, 0)) if ok else 0 * prev
            tried: list[np.ndarray] = []
            for side in (np.where(crossed != 0, crossed, prev), crossed, prev):
                if not 0 < np.count_nonzero(side) <= self.form.r_left or any(np.array_equal(side, t) for t in tried):
                    continue
                tried.append(side)
                held = self.solve_held(z0, p, q_prev, side, check_step)
                if held is not None:
                    return held
        return self._optimise(guess, z, z0, p, q_prev, check_step, expect=q if regular else None)

    def _optimise(self, guess: np.ndarray, z: np.ndarray, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray,
                  check_step: bool, expect: np.ndarray | None) -> SampleSolution:
        """The constrained optimum near the previous sample, its stationarity polished by Newton.
        `expect`: a minimum within the limits rejected for its step only, which the SQP may confirm."""
        kkt = self.kkt
        wreg = tolerances.KKT_REGULARISATION if self.form.has_L else tolerances.TRACKING_REGULARISATION
        q_opt, feasible = self.optimiser.best_of([guess, q_prev], p, q_prev, wreg, expect=expect)
        if not feasible:
            return SampleSolution(q_opt, np.concatenate([q_opt, z0[self.n :]]), SampleStatus.UNMET)
        if expect is not None and np.array_equal(q_opt, expect):
            z_opt = z  # Newton's KKT point itself, polished already; its step stays too large
        else:
            z1, ok1 = kkt.newton(kkt.multipliers(q_opt, p), p, q_prev)
            if ok1 and np.abs(z1[: self.n] - q_opt).max() < tolerances.POLISH_DISTANCE and self.acceptable(
                    z1[: self.n], z1, p, q_prev, check_step):
                return SampleSolution(z1[: self.n], z1, SampleStatus.OPTIMISER)
            z_opt = kkt.multipliers(q_opt, p)
        # with L, a constrained optimum that Newton cannot polish is fine only where a joint
        # limit holds it (the stationarity is then with respect to the bound)
        side = self.bounds.side(q_opt)
        at_limit = bool(side.any())
        ok = self.hard_rows_ok(q_opt, p) and (not self.form.has_L or at_limit)
        return SampleSolution(q_opt, z_opt, SampleStatus.OPTIMISER if ok else SampleStatus.UNMET,
                              side if at_limit else None)

    def solve_held(self, z0: np.ndarray, p: np.ndarray, q_prev: np.ndarray, side: np.ndarray,
                   check_step: bool) -> SampleSolution | None:
        """Active-set Newton: add violated joints, release bounds with the wrong multiplier sign."""
        if not side.any():
            return None
        nz = self.form.z_size
        for _ in range(ACTIVE_SET_ROUNDS):
            w, ok = self.kkt.newton_held(z0, p, q_prev, side, self.bounds.bound_of(side))
            if not ok:
                return None
            q, nu = w[: self.n], w[nz:]
            A = np.flatnonzero(side)
            wrong = A[nu * -side[A] < -tolerances.MULTIPLIER_SIGN]  # lower bound needs nu >= 0, upper nu <= 0
            if wrong.size:
                side = side.copy()
                side[wrong] = 0
                if not side.any():
                    return None
                continue
            viol = self.bounds.violated(q)
            if viol.any():
                side = np.where(viol != 0, viol, side)
                continue
            if check_step and not self._step_ok(q, q_prev):
                return None
            if not self.kkt.is_minimum(w, p, side):
                return None
            return SampleSolution(q, w[:nz], SampleStatus.NEWTON, side)
        return None

    def hard_rows_ok(self, q: np.ndarray, p: np.ndarray) -> bool:
        """Top-level tracked functions met (stationarity is checked by Newton/KKT)."""
        if not self.k:
            return True
        top = self.form.top
        h = self.optimiser.top_level(q, p)[1].ravel()
        return bool(np.abs(h).max() <= tolerances.TRACKING_RTOL * max(
            1.0, float(np.abs(top.h_weight * top.h_target).max())))

    def _step_ok(self, q: np.ndarray, q_prev: np.ndarray) -> bool:
        return bool(np.abs(q - q_prev).max() <= self.max_step)

    def acceptable(self, q: np.ndarray, z: np.ndarray, p: np.ndarray, q_prev: np.ndarray, check_step: bool) -> bool:
        """Within the limits, within max_step (when checked) and, for minimised criteria, a minimum."""
        if not self.bounds.contains(q):
            return False
        if check_step and not self._step_ok(q, q_prev):
            return False
        return not (self.sense_min and not self.kkt.is_minimum(z, p))
