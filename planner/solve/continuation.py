"""Initial guess by continuation along the path.

Every sample in order, warm-started from the previous ones: runs of samples by
`NewtonSweep` (one compiled call per run, validated afterwards in one vectorised
pass), each rejected sample by `SampleSolver` (damped Newton, active set, the
per-sample optimiser where a branch ends in a fold). Where the per-sample
optimum does not meet the path, the path is unreachable.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planner import tolerances
from planner.errors import UnreachablePathError
from planner.solve.conditions import SampleClass
from planner.solve.newton import CHUNKS, NewtonSweep, SweepRun
from planner.solve.sample import SampleSolution, SampleSolver, SampleStatus
from planner.task.problem import Problem

log = logging.getLogger(__name__)


@dataclass
class ContinuationResult:
    Q: np.ndarray  # N x n
    Z: np.ndarray  # N x z_size (q and KKT multipliers)
    newton_samples: int = 0
    optimiser_samples: list[int] = field(default_factory=list)  # branch switches (fold or limit)
    unmet: list[int] = field(default_factory=list)  # the top level's hard rows not met
    limited: list[int] = field(default_factory=list)  # a joint limit holds the optimum
    sides: dict[int, np.ndarray] = field(default_factory=dict)  # active bounds of limited samples
    classes: dict[int, SampleClass] = field(default_factory=dict)  # reduced-Hessian classes found on the way

    def record(self, k: int, sol: SampleSolution) -> None:
        """Sample k's solution and what it says about the sample."""
        self.Q[k], self.Z[k] = sol.q, sol.z[: self.Z.shape[1]]
        if sol.side is not None:
            self.limited.append(k)
            self.sides[k] = sol.side
        if sol.status is SampleStatus.NEWTON:
            self.newton_samples += 1
        elif sol.status is SampleStatus.OPTIMISER:
            self.optimiser_samples.append(k)
        else:
            self.unmet.append(k)


def _accepted_prefix(solver: SampleSolver, run: SweepRun, q_before: np.ndarray, side: np.ndarray,
                     P: np.ndarray) -> tuple[int, list[SampleClass] | None]:
    """How many leading samples of a sweep meet every test `SampleSolver` applies to a Newton
    or active-set Newton sample: converged, within the joint limits, step below max_step,
    bound multipliers of the right sign and (for minimised criteria) a minimum of the
    reduced Hessian. Vectorised over the sweep. Also the accepted samples' classes (or None);
    P: the samples' parameter rows."""
    n, nz = solver.n, solver.form.z_size
    W, R = run.W, run.R
    Q = W[:, :n]
    ok = np.isfinite(R) & (R <= tolerances.NEWTON_ACCEPT) & np.isfinite(W).all(axis=1)
    ok &= solver.bounds.contains(Q)
    steps = np.abs(np.diff(np.vstack([q_before, Q]), axis=0)).max(axis=1)
    ok &= steps <= solver.max_step
    A = np.flatnonzero(side)
    if A.size:  # a lower bound needs nu >= 0, an upper one nu <= 0
        ok &= (W[:, nz + A] * -side[A] >= -tolerances.MULTIPLIER_SIGN).all(axis=1)
    bad = np.flatnonzero(~ok)
    count = int(bad[0]) if bad.size else len(W)
    classes = None
    if solver.sense_min and count:
        mins, classes = solver.kkt.are_minima(run.H[:count], run.C[:count], side)
        bad = np.flatnonzero(~mins)
        count = int(bad[0]) if bad.size else count
        if classes is None and count:
            classes = solver.kkt.held_classes(W[:count], run.H[:count], run.C[:count], P[:count])
    return count, (classes[:count] if classes is not None else None)


def continuation(solver: SampleSolver, sweep: NewtonSweep, q_first: np.ndarray, *,
                 progress: Callable[[int], None] | None = None, sweeps: bool = True) -> ContinuationResult:
    """Solve every sample in order, warm-started from the previous ones: runs of samples by
    `sweep`, each rejected sample by `solver` (every sample with `sweeps=False`, the
    reference the sweeps are tested against)."""
    form = solver.form
    pr = form.problem
    P = pr.params
    N = len(P)
    res = ContinuationResult(np.zeros((N, form.n)), np.zeros((N, form.z_size)))

    def careful(k: int, until: int) -> int:
        """The per-sample path from sample k on, at least to `until`, then to the first sample
        Newton solves (to the end without sweeps); the sample after the last one done."""
        while k < N:
            regular = _one_sample(solver, pr, res, k, q_first)
            if progress is not None:
                progress(k)
            k += 1
            if regular and k >= until and sweeps:
                break
        return k

    # the start need not be stationary (nor regular), and sample 1's predictor is the start
    # itself: both go the careful way, as does every sample after one Newton could not solve
    k = careful(0, 2)
    size = CHUNKS[-1]
    while k < N:
        # the largest chunk that fits what is left (padding a chunk wastes its evaluations)
        size = min(size, max([c for c in CHUNKS if c <= N - k], default=CHUNKS[0]))
        good = _sweep_run(solver, sweep, pr, res, k, min(N, k + size))
        if progress is not None:
            for j in range(k, k + good):
                progress(j)
        stop = min(N, k + size)
        k += good
        if k < stop:  # a rejected sample: the careful path until Newton succeeds, then short sweeps
            k = careful(k, k + 1)
            size = CHUNKS[0]
        else:
            size = min(2 * size, CHUNKS[-1])
    return res


def _one_sample(solver: SampleSolver, pr: Problem, res: ContinuationResult, k: int, q_first: np.ndarray) -> bool:
    """Sample k by the careful path; whether Newton solved it."""
    Q, Z = res.Q, res.Z
    if k == 0:
        guess, q_prev, z_prev = q_first, q_first, None
    else:
        guess, q_prev, z_prev = (Q[0] if k == 1 else 2 * Q[k - 1] - Q[k - 2]), Q[k - 1], Z[k - 1]
    # sample 0 has no predecessor: the given start need not be stationary
    sol = solver.solve(guess, z_prev, pr.params[k], q_prev, check_step=k > 0)
    if sol.status is not SampleStatus.NEWTON:
        check_reachable(pr, sol.q, k)
    res.record(k, sol)
    return sol.status is SampleStatus.NEWTON


def check_reachable(pr: Problem, q: np.ndarray, k: int) -> None:
    """Where the per-sample optimum does not meet the task, the path is unreachable."""
    e_pos, e_rot = pr.task_errors(q[None], slice(k, k + 1))
    err = max(e_pos[0], e_rot[0])
    if err > tolerances.UNREACHABLE:
        raise UnreachablePathError(
            f"the path is not reachable: task error {err:.3g} (m or rad) at the closest configuration within the "
            "joint limits", sample=k, time=float(pr.samples.t[k]))


def _sweep_run(solver: SampleSolver, sweep: NewtonSweep, pr: Problem, res: ContinuationResult, k: int,
               stop: int) -> int:
    """Samples k..stop-1 by one Newton sweep, keeping the previous sample's active bounds (none,
    mostly); how many leading samples were accepted."""
    n = solver.n
    Q, Z, P = res.Q, res.Z, pr.params
    side = res.sides.get(k - 1, np.zeros(n, dtype=int))
    held = (side != 0).astype(float)
    b = solver.bounds.bound_of(side)
    HD = np.tile(pr.levels[0].h_target, (stop - k, 1))
    U = np.hstack([P[k:stop], HD, np.tile(np.concatenate([held, b]), (stop - k, 1))])
    w_prev = np.concatenate([Z[k - 1], np.zeros(n)])
    z_prev2 = Z[k - 2] if k >= 2 else Z[0]
    K_prev = solver.kkt.at(P[k - 1], z_prev2[:n])(Z[k - 1])[1]  # the chord's matrix at the run's first sample
    run = sweep.run(w_prev, z_prev2, K_prev, U)
    good, classes = _accepted_prefix(solver, run, Q[k - 1], side, P[k:stop])
    if classes is not None:
        res.classes.update(zip(range(k, k + good), classes, strict=True))
    Z[k : k + good] = run.W[:good, : solver.form.z_size]
    Q[k : k + good] = run.W[:good, :n]
    res.newton_samples += good
    if side.any():
        res.limited.extend(range(k, k + good))
        res.sides.update({j: side for j in range(k, k + good)})
    return good
