"""`redplan bench`: redplan against the methods a user would otherwise use.

Every problem is solved in one process by
- redplan (default; `search: global` where r = 1; and, where SLSQP jumps further than the default
  max_step, with max_step = SLSQP's largest step: the same problem SLSQP solves),
- gradient projection (Liegeois): q_{k+1} = q_k + J^+ (Y_d(s_{k+1}) - f(q_k)) - k dt (I - J^+ J) dL/dq,
  numpy + Pinocchio, gain from a small sweep, best integrated criterion reported,
- per-sample optimisation: scipy SLSQP at every sample, min L(q) s.t. f(q) = Y_d, Pinocchio numerics
  with analytic gradients (dG/dq from computeGeneralizedGravityDerivatives), warm-started,
- a dynamic-programming reference (planar 3R, r = 1): the self-motion manifold sampled densely in
  closed form (th1 grid x two elbows), the cheapest continuous path with bounded joint steps.
All methods are scored by the same code: integrated criterion sum_k L(q_k), worst task error,
worst relative stationarity residual, peak joint step. The machine is noisy, so each measurement is
repeated and the median and spread reported; ratios of methods run side by side are what to quote.
All bench problems use the gravity criterion L = G_theta^T W G_theta.
"""

from __future__ import annotations

import json
import logging
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from planner.diagnostics import PlanResult
from planner.numerics.codegen import compiler
from planner.planning import plan, planner_for
from planner.studies.endtoend import markdown as end_to_end_markdown
from planner.task.problem import Problem, build_problem
from planner.task.schema import parse_task

log = logging.getLogger(__name__)

PLANAR_32 = {
    "name": "patent-3.2",
    "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
    "path": {"coordinates": ["x", "y"], "time": [0, 12.566370614359172], "samples": 200,
             "expression": {"x": "sqrt(2) + sin(0.5*t)", "y": "cos(0.5*t)"}},
    "initial": {"angles": [45, -45, 90]},
    "redundancy": {"tasks": [{"criterion": "gravity", "weights": [0, 0, 1]}]},
    "timing": {"method": "none"},
}
PLANAR_BRANCH = {
    "name": "planar-worse-branch",
    "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
    "path": {"coordinates": ["x", "y"], "time": [0, 4], "samples": 100,
             "line": {"start": [1.2, 0.6], "end": [1.8, -0.6]}},
    "initial": {"angles": [84.98, -73.41, 34.21], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}
PANDA_POSE = {
    "name": "panda-pose-line",
    "robot": {"model": "panda"},
    "path": {"coordinates": ["x", "y", "z"], "orientation": "full", "rpy": [180, 0, 0], "time": [0, 4],
             "samples": 100, "line": {"start": [0.45, -0.25, 0.45], "end": [0.45, 0.25, 0.35]}},
    "initial": {"angles": [-135.62, 22.4, 117.38, -109.64, -20.0, 98.37, 31.67], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}
PANDA_POS = {
    "name": "panda-position-r4",
    "robot": {"model": "panda"},
    "path": {"coordinates": ["x", "y", "z"], "time": [0, 4], "samples": 200,
             "line": {"start": [0.45, -0.25, 0.45], "end": [0.45, 0.25, 0.35]}},
    "initial": {"angles": [-135.62, 22.4, 117.38, -109.64, -20.0, 98.37, 31.67], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}


def with_samples(d: dict, N: int) -> dict:
    d = json.loads(json.dumps(d))
    d["path"]["samples"] = N
    return d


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


def _score(problem: Problem, Q: np.ndarray) -> tuple[float, float, float, float]:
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


def _more(times: list[float], repeats: int) -> bool:
    return len(times) < repeats or (sum(times) < MIN_TOTAL_S and len(times) < MAX_RUNS)


def _timed(run: Callable[[], Any], times: list[float], paired: list[float],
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


def run_redplan(problem: Problem, repeats: int, search: str = "local",
                max_step_deg: float | None = None) -> MethodResult:
    """redplan's plans of `problem`; with `search` "global", or with `max_step_deg` as the
    task's max_step (method "redplan-slsqp-step": the joint step SLSQP takes)."""
    method = "redplan" if search == "local" else "redplan-global"
    update: dict[str, Any] = {}
    if search == "global":
        update["search"] = "global"
    if max_step_deg is not None:
        update["max_step"] = float(np.radians(max_step_deg) / problem.angle_scale)  # the file's angle unit
        method = "redplan-slsqp-step"
    if update:
        task = problem.task.model_copy(update={"redundancy": problem.task.redundancy.model_copy(update=update)})
        problem = build_problem(task, problem.text, problem.base_dir)
    t0 = time.perf_counter()
    plan(problem)  # first plan: builds (or loads the compiled) CasADi functions, NLPs and solvers
    first = time.perf_counter() - t0
    times: list[float] = []
    stages: list[dict[str, float]] = []
    res: PlanResult | None = None
    while _more(times, repeats):
        t0 = time.perf_counter()
        res = plan(problem)
        times.append(time.perf_counter() - t0)
        stages.append(res.times.as_dict())
    med = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
    assert res is not None  # _more asks for at least one run
    L, err, rel, step = _score(problem, res.Q)
    note = res.status if max_step_deg is None else f"{res.status}; max_step {max_step_deg:g} deg"
    return MethodResult(method, times, med, L, err, rel, step, res.iterations, note, first)


def _start(problem: Problem) -> np.ndarray:
    """The baselines start where the bench problems say (every bench problem gives its start)."""
    if problem.q_start is None:
        raise ValueError(f"bench problem {problem.name} has no initial angles")
    return problem.q_start.copy()


def gradient_projection(problem: Problem, gain: float) -> np.ndarray:
    pt = PinTask(problem)
    q = _start(problem)
    t = problem.samples.t
    n = problem.n
    Q = [q.copy()]
    L0, _ = pt.criterion(q)
    scale = max(abs(L0), 1.0)
    for k in range(1, len(t)):
        e, J = pt.task(q, k)
        Jp = np.linalg.pinv(J)
        _, g = pt.criterion(q)
        null = (np.eye(n) - Jp @ J) @ (-g / scale)
        q = q + Jp @ e + gain * (t[k] - t[k - 1]) * null
        q = np.clip(q, problem.robot.lower, problem.robot.upper)
        Q.append(q.copy())
    # one last correction per sample keeps the comparison about the criterion, not the drift
    return np.array(Q)


def run_gradient_projection(problem: Problem, repeats: int, gains=(0.1, 0.3, 1.0, 3.0, 10.0, 30.0),
                            partner: Callable[[], float] | None = None) -> MethodResult:
    best = None
    for gain in gains:
        t0 = time.perf_counter()
        Q = gradient_projection(problem, gain)
        dt = time.perf_counter() - t0
        L, err, rel, step = _score(problem, Q)
        if err < 1e-3 and (best is None or best[1] > L):
            best = (gain, L, err, rel, step, dt)
    if best is None:
        return MethodResult("gradient-projection", [float("nan")], {}, float("nan"), float("nan"), float("nan"),
                            float("nan"), note="no gain tracked the path")
    gain = best[0]
    times: list[float] = []
    paired: list[float] = []
    while _more(times, repeats):
        Q = _timed(lambda: gradient_projection(problem, gain), times, paired, partner)
    L, err, rel, step = _score(problem, Q)
    return MethodResult("gradient-projection", times, {}, L, err, rel, step, note=f"gain {gain:g}", paired=paired)


def per_sample_slsqp(problem: Problem, step_bounded: bool = False) -> np.ndarray:
    """Per-sample SLSQP along the path. `step_bounded`: every joint also stays within
    max_step of the previous sample (the continuous path a user who needs one would ask for;
    greedy, sample by sample)."""
    pt = PinTask(problem)
    q = _start(problem)
    lo, hi = problem.robot.lower, problem.robot.upper
    s = problem.options.max_step
    Q = []
    for k in range(problem.samples.N):
        l, h = (np.maximum(lo, q - s), np.minimum(hi, q + s)) if step_bounded and k else (lo, hi)
        bounds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(l, h, strict=True)]
        cons = {"type": "eq", "fun": lambda x, k=k: pt.task(x, k)[0], "jac": lambda x, k=k: -pt.task(x, k)[1]}
        res = minimize(lambda x: pt.criterion(x), q, jac=True, constraints=[cons], bounds=bounds, method="SLSQP",
                       options={"ftol": 1e-12, "maxiter": 200})
        q = res.x
        Q.append(q.copy())
    return np.array(Q)


def run_slsqp(problem: Problem, repeats: int, step_bounded: bool = False,
              partner: Callable[[], float] | None = None) -> MethodResult:
    times: list[float] = []
    paired: list[float] = []
    Q = np.zeros((0, problem.n))
    while _more(times, repeats):
        Q = _timed(lambda: per_sample_slsqp(problem, step_bounded), times, paired, partner)
    L, err, rel, step = _score(problem, Q)
    return MethodResult("per-sample-slsqp-step-bounded" if step_bounded else "per-sample-slsqp", times, {}, L, err,
                        rel, step, paired=paired)


def planar_dp_reference(problem: Problem, grid: int = 3600) -> MethodResult:
    """The optimality yardstick for r = 1 on the planar 3R: the DP path (`planar_dp_path`), then
    the continuous optimum next to it (`refine_planar`). The DP picks the branch; the refinement
    removes the grid's bias. On case 3.2 a grid of 1800 or less misses the better branch.
    """
    t0 = time.perf_counter()
    Q_dp = planar_dp_path(problem, grid)
    L_dp = float(problem.levels[0].objectives[0].bound.values(Q_dp).sum())
    Q = refine_planar(problem, Q_dp)
    dt = time.perf_counter() - t0
    L, err, rel, stp = _score(problem, Q)
    return MethodResult("dp-reference", [dt], {}, L, err, rel, stp,
                        note=f"{grid} x 2 nodes per sample; DP path {L_dp:.8g} before refinement")


def planar_dp_path(problem: Problem, grid: int = 3600) -> np.ndarray:
    """Planar 3R with unit links, r = 1: the self-motion manifold in closed form on a th1 grid
    (two elbows per value), then the cheapest path whose joint steps stay below max_step (N x n).

    The DP is banded: from grid index i only indices within max_step in th1 can follow, so each
    sample costs (2 w + 1) x 4 vectorised comparisons instead of a dense node-to-node matrix.
    """
    rob = problem.robot
    b = problem.levels[0].objectives[0].bound
    th1 = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    step = problem.options.max_step
    w = int(np.floor(step / (2 * np.pi / grid)))
    Qs, costs = [], []
    for y in problem.samples.positions:
        wv = y[None, :] - np.stack([np.cos(th1), np.sin(th1)], axis=1)
        d = np.linalg.norm(wv, axis=1)
        a, c = np.arctan2(wv[:, 1], wv[:, 0]), np.arccos(np.clip(d / 2, -1, 1))
        th = np.stack([np.stack([th1, a - c, a + c], 1), np.stack([th1, a + c, a - c], 1)])  # 2 x G x 3
        q = np.angle(np.exp(1j * rob.q_from_theta(th.reshape(-1, 3)))).reshape(2, grid, 3)
        cost = b.values(q.reshape(-1, 3)).reshape(2, grid)
        cost[:, d > 2.0] = np.inf
        Qs.append(q)
        costs.append(cost)

    shifts = np.arange(-w, w + 1)
    prev_idx = (np.arange(grid)[None, :] + shifts[:, None]) % grid  # (2w+1) x G
    acc = costs[0].copy()
    backs = []
    for k in range(1, len(Qs)):
        best = np.full((2, grid), np.inf)
        arg = np.zeros((2, grid, 2), dtype=np.int64)  # (previous elbow, previous index)
        for e_new in (0, 1):
            for e_old in (0, 1):
                A, B = Qs[k][e_new], Qs[k - 1][e_old]
                D = np.zeros(prev_idx.shape)
                for jj in range(3):  # angles in [-pi, pi): distance on the circle, joint by joint
                    Dj = np.abs(A[None, :, jj] - B[prev_idx, jj])
                    np.maximum(D, np.minimum(Dj, 2 * np.pi - Dj), out=D)
                cand = np.where(step >= D, acc[e_old][prev_idx], np.inf)
                j = np.argmin(cand, axis=0)
                val = cand[j, np.arange(grid)]
                better = val < best[e_new]
                best[e_new, better] = val[better]
                arg[e_new, better, 0] = e_old
                arg[e_new, better, 1] = prev_idx[j[better], np.flatnonzero(better)]
        acc = best + costs[k]
        backs.append(arg)
    if not np.isfinite(acc).any():
        raise RuntimeError("dp-reference: no continuous path at this grid and step")
    e, i = np.unravel_index(int(np.argmin(acc)), acc.shape)
    path = [(e, i)]
    for arg in reversed(backs):
        e, i = arg[e, i]
        path.append((e, i))
    path.reverse()
    return np.unwrap(np.array([Qs[k][e, i] for k, (e, i) in enumerate(path)]), axis=0)


def refine_planar(problem: Problem, Q0: np.ndarray) -> np.ndarray:
    """The continuous optimum next to a DP path: min sum_k L(q_k) s.t. f(q_k) = Y_d(s_k) and
    |q_{k+1} - q_k| <= max_step, from Q0, on the closed-form model of the patent's arm (unit links,
    absolute angles th, gravity G_th = dV/dth = g [25 cos th1, 15 cos th2, 5 cos th3], whose partial
    sums from the tip are the joint torques listed there) and Ipopt.

    The DP's nodes lie on a th1 grid, so where the step bound is active they cannot follow the
    bound exactly (the other joints move up to several grid cells per th1 cell) and the raw DP
    value depends on the grid; the refinement removes that bias and keeps the DP's branch choice.
    This is the bench's own model, independent of redplan's symbolic model and transcription.
    """
    N, n = Q0.shape
    w = problem.levels[0].objectives[0].bound.criterion.values["weights"]
    W = np.ones(n) if w is None else np.asarray(w, float)
    X = ca.SX.sym("X", n, N)  # model joints q; the closed forms are in absolute angles th = S^-1 q
    TH = ca.DM(np.linalg.inv(problem.robot.S)) @ X
    c = ca.cos(TH)
    g = 9.81
    G = ca.vertcat(25 * c[0, :], 15 * c[1, :], 5 * c[2, :]) * g  # G_th = dV/dth
    f = ca.sum1(ca.sum2(ca.diag(W) @ G**2))
    Y = problem.samples.positions.T
    task = ca.vertcat(ca.sum1(c) - Y[0:1, :], ca.sum1(ca.sin(TH)) - Y[1:2, :])
    steps = X[:, 1:] - X[:, :-1]
    gcon = ca.vertcat(ca.vec(task), ca.vec(steps))
    s = problem.options.max_step
    nlp = ca.nlpsol("refine", "ipopt", {"x": ca.vec(X), "f": f, "g": gcon},
                    {"print_time": False, "ipopt": {"print_level": 0, "tol": 1e-10, "max_iter": 500,
                                                    "sb": "yes"}})
    nt, ns = 2 * N, n * (N - 1)
    sol = nlp(x0=ca.vec(ca.DM(Q0.T)),
              lbg=np.r_[np.zeros(nt), -s * np.ones(ns)], ubg=np.r_[np.zeros(nt), s * np.ones(ns)])
    if not nlp.stats()["success"]:
        raise RuntimeError(f"dp-reference: refinement ended {nlp.stats()['return_status']}")
    return np.array(sol["x"]).reshape(N, n)


# ---------------------------------------------------------------------------
# the suite
# ---------------------------------------------------------------------------

def suite(quick: bool) -> list[tuple[dict, int, list[str]]]:
    """(task, N, methods)."""
    if quick:
        return [
            (PLANAR_32, 200, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp", "dp-reference"]),
            (PANDA_POSE, 100, ["redplan", "gradient-projection", "per-sample-slsqp"]),
            (PLANAR_BRANCH, 100, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                                  "dp-reference"]),
        ]
    return [
        (PLANAR_32, 200, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                          "redplan-slsqp-step", "per-sample-slsqp-step-bounded", "dp-reference"]),
        (PLANAR_32, 1000, ["redplan", "gradient-projection", "per-sample-slsqp", "redplan-slsqp-step"]),
        (PLANAR_32, 5000, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POSE, 100, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POSE, 500, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POS, 200, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PLANAR_BRANCH, 100, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                              "dp-reference"]),
    ]


WARM_UP_S = 2.0


def _warm_up(first: tuple[dict, int, list[str]]) -> None:
    """Plan the first case, untimed, for WARM_UP_S: on this machine the first second or so of
    a process runs slower (the first case's timed plans went from 58 to 36 ms over 19 runs,
    while the next case's were flat)."""
    task, N, _ = first
    problem = build_problem(parse_task({k: v for k, v in with_samples(task, N).items() if k != "name"}))
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < WARM_UP_S:
        plan(problem)


def run_bench(*, quick: bool = False, repeats: int | None = None, dp_grid: int = 3600,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    repeats = repeats or (1 if quick else 3)
    cases: list[Case] = []
    t_start = time.perf_counter()
    _warm_up(suite(quick)[0])
    for task, N, methods in suite(quick):
        problem = build_problem(parse_task({k: v for k, v in with_samples(task, N).items() if k != "name"}))
        case = Case(task["name"], N, problem.n, problem.m)

        def partner(problem: Problem = problem) -> float:
            t0 = time.perf_counter()
            plan(problem)
            return time.perf_counter() - t0

        for m in methods:
            if progress:
                progress(f"{case.name} N={N}: {m}")
            side = partner if case.get("redplan") else None  # redplan is planned (built) already
            if m == "redplan":
                r = run_redplan(problem, repeats)
            elif m == "redplan-global":
                r = run_redplan(problem, repeats, "global")
            elif m == "redplan-slsqp-step":  # after per-sample-slsqp: its largest step, rounded up
                jump = float(np.ceil(case.need("per-sample-slsqp").max_step_deg))
                r = run_redplan(problem, repeats, max_step_deg=jump)
            elif m == "gradient-projection":
                r = run_gradient_projection(problem, repeats, partner=side)
            elif m == "per-sample-slsqp":
                r = run_slsqp(problem, repeats, partner=side)
            elif m == "per-sample-slsqp-step-bounded":
                r = run_slsqp(problem, repeats, step_bounded=True, partner=side)
            else:
                r = planar_dp_reference(problem, grid=dp_grid)
            case.results.append(r)
        cases.append(case)
    return report(cases, quick, repeats, time.perf_counter() - t_start)


def _ratio(a: float, b: float) -> float:
    return a / b if b else float("nan")


def report(cases: list[Case], quick: bool, repeats: int, wall: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "quick": quick, "repeats": repeats, "wall_time_s": wall, "machine": platform.platform(),
        "python": platform.python_version(), "cases": [], "ratios": [], "scaling": None,
        "compiled": compiler() is not None,
    }
    for c in cases:
        out["cases"].append({"name": c.name, "N": c.N, "n": c.n, "m": c.m, "results": [
            {**asdict(r), "time_median": r.time, "time_min": r.spread[0], "time_max": r.spread[1]}
            for r in c.results]})
        red = c.get("redplan")
        for base in ("gradient-projection", "per-sample-slsqp", "per-sample-slsqp-step-bounded", "dp-reference"):
            b = c.get(base)
            if red and b:
                out["ratios"].append({"case": c.name, "N": c.N, "baseline": base,
                                      "speedup": _ratio(b.time, red.time),
                                      # fastest runs: this machine switches between speed modes
                                      # (the same plan at 42 and at 64 ms within one run)
                                      "speedup_best": _ratio(b.spread[0], red.spread[0]),
                                      "speedup_paired": statistics.median(b.paired) if b.paired else float("nan"),
                                      "speedup_first_plan": _ratio(b.time, red.first_time or float("nan")),
                                      "objective_ratio": _ratio(red.integrated, b.integrated)})
        wide, slsqp = c.get("redplan-slsqp-step"), c.get("per-sample-slsqp")
        if wide and slsqp:  # the same problem as SLSQP's: redplan allowed SLSQP's largest step
            out["ratios"].append({"case": c.name, "N": c.N, "baseline": "per-sample-slsqp (redplan at its step)",
                                  "speedup": _ratio(slsqp.time, wide.time),
                                  "speedup_best": _ratio(slsqp.spread[0], wide.spread[0]),
                                  "objective_ratio": _ratio(wide.integrated, slsqp.integrated)})
        glob, dp = c.get("redplan-global"), c.get("dp-reference")
        if glob and dp:
            out["ratios"].append({"case": c.name, "N": c.N, "baseline": "dp-reference (global search)",
                                  "speedup": _ratio(dp.time, glob.time),
                                  "objective_ratio": _ratio(glob.integrated, dp.integrated)})
    pts = [(c.N, c.need("redplan").time) for c in cases if c.name == "patent-3.2" and c.get("redplan")]
    if len(pts) >= 2:
        N, T = np.array(pts, dtype=float).T
        slope = float(np.polyfit(np.log(N), np.log(T), 1)[0])
        out["scaling"] = {"case": "patent-3.2", "N": N.tolist(), "time_s": T.tolist(), "exponent": slope}
    return out


def markdown(rep: dict[str, Any]) -> str:
    lines = ["# redplan bench", "",
             f"{'Quick' if rep['quick'] else 'Full'} run, at least {rep['repeats']} repeat(s) (fast methods until "
             f"{MIN_TOTAL_S:g} s of runs, at most {MAX_RUNS}; the count is in the JSON), median wall time "
             f"(min-max); {rep['machine']}, Python {rep['python']}; total {rep['wall_time_s']:.0f} s. "
             "Produced by `redplan bench"
             + (" --quick" if rep["quick"] else "") + " --json ... --markdown ...`.", "",
             "redplan times are plans of a problem planned before (its CasADi functions, NLPs and solvers "
             "built); the first plan of a freshly built problem, which builds them, is listed as `first plan`. "
             + ("Per-sample functions compiled to C (`REDPLAN_COMPILE`, cached on disk)."
                if rep.get("compiled") else "Per-sample functions in CasADi's virtual machine (no C compiler)."),
             "",
             "Integrated criterion: sum_k L(q_k) of the gravity criterion; residual: worst relative "
             "stationarity residual (samples held by joint limits excluded); step: largest joint step "
             "between neighbouring samples.", ""]
    for c in rep["cases"]:
        lines += [f"## {c['name']}, N = {c['N']} (n = {c['n']}, m = {c['m']})", "",
                  "| method | time [s] | integrated criterion | task error | residual | max step [deg] | "
                  "iterations | note |", "|---|---|---|---|---|---|---|---|"]
        for r in c["results"]:
            lines.append(f"| {r['method']} | {r['time_median']:.4g} ({r['time_min']:.3g}-{r['time_max']:.3g}) | "
                         f"{r['integrated']:.8g} | {r['task_error']:.2g} | {r['residual']:.2g} | "
                         f"{r['max_step_deg']:.3g} | {r['iterations'] if r['iterations'] is not None else ''} | "
                         f"{r['note']} |")
        red = next((r for r in c["results"] if r["method"] == "redplan"), None)
        if red and red["stages"]:
            st = ", ".join(f"{k} {v:.3g} s" for k, v in red["stages"].items() if k != "total")
            lines += ["", f"redplan stages (median): {st}."]
        firsts = [f"{r['method']} {r['first_time']:.3g} s" for r in c["results"] if r.get("first_time") is not None]
        if firsts:
            lines += ["", f"First plan (building the problem's functions): {', '.join(firsts)}."]
        lines.append("")
    lines += ["## Ratios (redplan vs baseline, same process, same problem)", "",
              "Side by side: the median, over the baseline's runs, of its run time over that of the redplan "
              "plan run right after it (the figure to quote: the machine changes speed over seconds). "
              "Medians: the ratio of the two methods' median times, measured one after the other.", "",
              "| case | N | baseline | speed-up, side by side | speed-up (medians) | speed-up, fastest runs | "
              "speed-up, redplan's first plan | objective ratio (redplan / baseline) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rep["ratios"]:
        lines.append(f"| {r['case']} | {r['N']} | {r['baseline']} | {r.get('speedup_paired', float('nan')):.3g} | "
                     f"{r['speedup']:.3g} | {r.get('speedup_best', float('nan')):.3g} | "
                     f"{r.get('speedup_first_plan', float('nan')):.3g} | {r['objective_ratio']:.6f} |")
    if rep["scaling"]:
        s = rep["scaling"]
        lines += ["", f"## Scaling ({s['case']})", "",
                  "| N | redplan time [s] |", "|---|---|",
                  *[f"| {int(n)} | {t:.4g} |" for n, t in zip(s["N"], s["time_s"], strict=True)],
                  "", f"Fitted exponent (log time vs log N): **{s['exponent']:.3f}**."]
    if "end_to_end" in rep:
        lines += ["", end_to_end_markdown(rep["end_to_end"])]
    return "\n".join(lines) + "\n"


def write_outputs(rep: dict[str, Any], json_path: Path | None, md_path: Path | None) -> list[Path]:
    out = []
    if json_path:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(rep, indent=2, default=float))
        out.append(json_path)
    if md_path:
        md_path.parent.mkdir(parents=True, exist_ok=True)
        md_path.write_text(markdown(rep))
        out.append(md_path)
    return out
