"""What `redplan bench` measures with: a method's result, a case, the Pinocchio task model
the baselines use, the common score, and repeated timing."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from planner.planning import planner_for
from planner.task.problem import Problem


@dataclass
class MethodResult:
    method: str
    times: list[float]  # total wall time per repeat
    stages: dict[str, float]  # median per stage (redplan)
    integrated: float
    task_error: float
    residual: float
    max_step_deg: float
    iterations: int | None = None
    note: str = ""
    first_time: float | None = None  # redplan: first plan of a freshly built problem (builds its functions)
    # baselines: time of each run / time of the redplan plan run right after it (side by side)
    paired: list[float] = field(default_factory=list)

    @property
    def time(self) -> float:
        return statistics.median(self.times)

    @property
    def spread(self) -> tuple[float, float]:
        return min(self.times), max(self.times)


@dataclass
class Case:
    name: str
    N: int
    n: int
    m: int
    results: list[MethodResult] = field(default_factory=list)

    def get(self, method: str) -> MethodResult | None:
        return next((r for r in self.results if r.method == method), None)

    def need(self, method: str) -> MethodResult:
        r = self.get(method)
        if r is None:
            raise KeyError(f"{self.name}: no result of {method}")
        return r


# ---------------------------------------------------------------------------
# shared numerics (Pinocchio) for the baselines
# ---------------------------------------------------------------------------

class PinTask:
    """Task value, Jacobian and gravity criterion of a problem, from Pinocchio."""

    def __init__(self, problem: Problem) -> None:
        self.pr = problem
        r = problem.robot
        self.robot = r
        self.model, self.data = r.model, r.model.createData()
        self.fid = r.frame_id()
        self.S = r.S
        term = problem.levels[0].objectives[0]
        assert term.bound.name == "gravity", "bench problems use the gravity criterion"
        w = term.bound.criterion.values["weights"]
        self.W = np.diag(np.ones(r.n) if w is None else np.asarray(w, float))
        self.spec = problem.taskspace.spec
        self.rows = [{"x": 0, "y": 1, "z": 2}[c] for c in self.spec.positions]

    def criterion(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """L = G_u^T W G_u and dL/dq, G_u = S^T G(q)."""
        pq = self.robot.pin_q(q)
        G = pin.computeGeneralizedGravity(self.model, self.data, pq)
        dG = pin.computeGeneralizedGravityDerivatives(self.model, self.data, pq)
        Gu, dGu = self.S.T @ G, self.S.T @ dG
        return float(Gu @ self.W @ Gu), 2 * dGu.T @ self.W @ Gu

    def task(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Task error e = Y_d - f (world; rotation as log3(R_d R^T)) and its Jacobian de/dq = -J."""
        pq = self.robot.pin_q(q)
        pin.computeJointJacobians(self.model, self.data, pq)
        pin.updateFramePlacements(self.model, self.data)
        M = self.data.oMf[self.fid]
        Jf = pin.getFrameJacobian(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED)
        s = self.pr.samples
        e = [s.positions[k] - M.translation[self.rows]]
        J = [Jf[self.rows]]
        if self.spec.orientation == "full" and s.rotations is not None:
            e.append(pin.log3(s.rotations[k] @ M.rotation.T))
            J.append(Jf[3:])
        return np.concatenate(e), np.vstack(J)


def score(problem: Problem, Q: np.ndarray) -> tuple[float, float, float, float]:
    b = problem.levels[0].objectives[0].bound
    e_pos, e_rot = problem.task_errors(Q)
    sm = planner_for(problem).formulation.stationarity
    _, rel = sm.residuals(Q, problem.params)
    active = problem.robot.bounds.side(Q) != 0
    rel = rel[~active.any(axis=1)]
    step = np.degrees(np.abs(np.diff(Q, axis=0)).max(initial=0.0)) if len(Q) > 1 else 0.0
    return float(b.values(Q).sum()), float(np.maximum(e_pos, e_rot).max()), float(rel.max(initial=0.0)), step


# ---------------------------------------------------------------------------
# methods
# ---------------------------------------------------------------------------

# fast methods are repeated beyond `repeats` until they have run this long (at most MAX_RUNS
# times): with three runs one slow outlier of this noisy machine moved a median by 70 %
MIN_TOTAL_S = 1.0
MAX_RUNS = 25


def more_runs(times: list[float], repeats: int) -> bool:
    return len(times) < repeats or (sum(times) < MIN_TOTAL_S and len(times) < MAX_RUNS)


def timed(run: Callable[[], Any], times: list[float], paired: list[float],
           partner: Callable[[], float] | None) -> Any:
    """One timed run of a baseline, appended to `times`; with a `partner` (one timed redplan
    plan of the same problem) also the ratio of the two, run back to back, to `paired`: the
    machine changes speed over seconds, so only neighbouring runs compare like with like."""
    t0 = time.perf_counter()
    out = run()
    times.append(time.perf_counter() - t0)
    if partner is not None:
        paired.append(times[-1] / partner())
    return out
