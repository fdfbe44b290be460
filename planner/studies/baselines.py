"""The baseline methods `redplan bench` holds redplan against: gradient projection
(Liegeois), per-sample SLSQP with Pinocchio's analytic gradients, and the planar arm's
dynamic-programming reference (closed form, polished by Ipopt)."""

from __future__ import annotations

import time
from collections.abc import Callable

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from planner.studies.bench_harness import MethodResult, PinTask, more_runs, score, timed
from planner.task.problem import Problem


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
        L, err, rel, step = score(problem, Q)
        if err < 1e-3 and (best is None or best[1] > L):
            best = (gain, L, err, rel, step, dt)
    if best is None:
        return MethodResult("gradient-projection", [float("nan")], {}, float("nan"), float("nan"), float("nan"),
                            float("nan"), note="no gain tracked the path")
    gain = best[0]
    times: list[float] = []
    paired: list[float] = []
    while more_runs(times, repeats):
        Q = timed(lambda: gradient_projection(problem, gain), times, paired, partner)
    L, err, rel, step = score(problem, Q)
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
    while more_runs(times, repeats):
        Q = timed(lambda: per_sample_slsqp(problem, step_bounded), times, paired, partner)
    L, err, rel, step = score(problem, Q)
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
    L, err, rel, stp = score(problem, Q)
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
