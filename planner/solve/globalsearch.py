"""Global branch search for r = 1 (design.md §6, `search: global`).

1. Sample the self-motion manifold at every path sample: fix one joint at `grid`
   values and solve the square system [e(q; p_k); q_j - v] = 0 by Newton,
   continuing each (v, branch) along the path and reseeding from random
   configurations every 25 samples; once per joint, and take the union.
2. Dynamic programming over neighbouring samples: the path of least summed
   top-level criterion whose joint steps stay below 2 max_step (the grid is
   coarse; the polish restores max_step).
3. Polish: every sample is moved to the stationary point next to its DP node
   (the same per-sample solver as the continuation), then the caller solves
   the whole-path NLP.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.solve.continuation import ContinuationResult
from planner.solve.formulation import Formulation
from planner.solve.sample import SampleSolver

log = logging.getLogger(__name__)


def _dist(A: np.ndarray, B: np.ndarray, wrap: np.ndarray) -> np.ndarray:
    """max-norm joint distance between rows of A (K x n) and B (L x n), 2 pi-periodic where `wrap`.

    Periodic entries are expected in [-pi, pi); one joint at a time keeps the work 2-D.
    """
    D = np.zeros((len(A), len(B)))
    for j in range(A.shape[1]):
        Dj = np.abs(A[:, j, None] - B[None, :, j])
        if wrap[j]:
            np.minimum(Dj, 2 * np.pi - Dj, out=Dj)
        np.maximum(D, Dj, out=D)
    return D


def sweep_manifold(form: Formulation, *, grid: int = 120, seeds: int = 6, rng_seed: int = 0,
                   progress: Callable[[str, int, int], None] | None = None) -> list[np.ndarray]:
    """Configurations on the self-motion manifold at every sample (list of K_k x n).

    One sweep per joint: where the curve turns with respect to one joint its nodes thin
    out (the other joints move like a square root there), but not with respect to the
    others, so the union samples the whole curve densely enough for the DP to pass.
    """
    per_joint = [_sweep_joint(form, j, grid=grid, seeds=seeds, rng_seed=rng_seed + j,
                              progress=progress) for j in range(form.problem.robot.n)]
    nodes = []
    for k, parts in enumerate(zip(*per_joint, strict=True)):
        X = np.vstack(parts)
        # the task rows vanish at a reversed orientation too (a half turn about the frame's axis)
        e_pos, e_rot = form.problem.task_errors(X, np.full(len(X), k))
        X = X[np.maximum(e_pos, e_rot) <= tolerances.START_ON_PATH]
        if not len(X):
            raise PlanningError("global search: no configuration reaches the path here",
                                sample=k, time=float(form.problem.samples.t[k]))
        Xr = form.problem.robot.wrap(X)
        _, keep = np.unique(np.round(Xr * 1e6).astype(np.int64), axis=0, return_index=True)
        nodes.append(X[np.sort(keep)])
    return nodes


class _BatchedNewton:
    """Newton's method on [e(q; p); q_j - v] = 0 over many starts at once (rows of X)."""

    def __init__(self, f: ca.Function, n: int) -> None:
        self.f, self.n = f, n
        self._maps: dict[int, ca.Function] = {}  # by batch size

    def __call__(self, X: np.ndarray, pk: np.ndarray, V: np.ndarray) -> np.ndarray:
        """The converged rows; rows that fail come back as NaN."""
        K, n = len(X), self.n
        fm = self._maps.get(K)
        if fm is None:
            fm = self._maps[K] = self.f.map(K)
        X = X.copy()
        done = np.zeros(K, dtype=bool)
        Pk = np.repeat(pk[:, None], K, axis=1)
        for _ in range(30):
            Fv, Jv = fm(X.T, Pk, V[None, :])
            Fv = np.array(Fv).T  # K x n
            Jv = np.array(Jv).reshape(n, K, n).transpose(1, 0, 2)  # K x n x n
            done |= np.abs(Fv).max(axis=1) < 1e-11
            if done.all():
                break
            ok = ~done & (np.abs(np.linalg.det(Jv)) > 1e-14)
            dx = np.zeros_like(X)
            if ok.any():
                dx[ok] = np.linalg.solve(Jv[ok], -Fv[ok][..., None])[..., 0]
            X = X + np.clip(np.nan_to_num(dx), -0.5, 0.5)
        X[~done] = np.nan
        return X


def _sweep_joint(form: Formulation, jsw: int, *, grid: int, seeds: int, rng_seed: int,
                 progress: Callable[[str, int, int], None] | None) -> list[np.ndarray]:
    """Manifold samples with joint `jsw` fixed at `grid` values, continued along the path."""
    pr = form.problem
    robot = pr.robot
    n = robot.n
    q, p = form.q, form.p
    P = pr.params
    N = len(P)
    lo, hi = robot.bounds.start_box()
    v_sym = ca.SX.sym("v")
    F = ca.vertcat(form.e, q[jsw] - v_sym)
    values = np.linspace(lo[jsw], hi[jsw], grid, endpoint=not (hi[jsw] - lo[jsw] >= 2 * np.pi - 1e-9))
    rng = np.random.default_rng(rng_seed)

    newton = _BatchedNewton(ca.Function("sweep", [q, p, v_sym], [F, ca.jacobian(F, q)]), n)

    nodes: list[np.ndarray] = []
    branch_q = np.zeros((0, n))
    branch_v = np.zeros(0)
    for k in range(N):
        starts_q, starts_v = [branch_q], [branch_v]
        if k == 0 or k % 25 == 0:
            # (re)seed: random starts at every grid value find branches that appear later
            reps = seeds if k == 0 else 2
            X0 = rng.uniform(lo, hi, size=(grid * reps, n))
            V0 = np.tile(values, reps)
            X0[:, jsw] = V0
            starts_q.append(X0)
            starts_v.append(V0)
        X0, V0 = np.vstack(starts_q), np.concatenate(starts_v)
        X = robot.wrap(newton(X0, P[k], V0)) if len(X0) else X0
        good = np.isfinite(X).all(axis=1)
        good &= robot.bounds.contains(X)
        X, V = X[good], V0[good]
        # distinct configurations only (rounded to 1e-6 rad)
        _, keep = np.unique(np.round(X * 1e6).astype(np.int64), axis=0, return_index=True)
        keep = np.sort(keep)
        branch_q, branch_v = X[keep], V[keep]
        nodes.append(branch_q.copy())  # may be empty: a joint held at none of its values reaches the path
        if progress:
            progress(f"global search (joint {jsw + 1})", k + 1, N)
    return nodes


def dynamic_programming(nodes: list[np.ndarray], costs: list[np.ndarray], max_step: float,
                        wrap: np.ndarray) -> list[int]:
    """Index of the chosen node at every sample: least summed cost, steps <= max_step."""
    acc = costs[0].copy()
    back: list[np.ndarray] = []
    for k in range(1, len(nodes)):
        D = _dist(nodes[k], nodes[k - 1], wrap)  # K_k x K_{k-1}
        tot = np.where(max_step >= D, acc[None, :], np.inf)
        j = np.argmin(tot, axis=1)
        best = tot[np.arange(len(j)), j]
        back.append(j)
        acc = best + costs[k]
    if not np.isfinite(acc).any():
        raise PlanningError("global search: no continuous branch connects the path's samples; "
                            "raise redundancy.max_step or the number of samples")
    path = [int(np.argmin(acc))]
    for j in reversed(back):
        path.append(int(j[path[-1]]))
    return path[::-1]


def global_continuation(solver: SampleSolver, *, grid: int = 120,
                        progress: Callable[[str, int, int], None] | None = None) -> ContinuationResult:
    """The DP's cheapest continuous branch, every sample polished by `solver`. Among obstacles
    only nodes that keep the margin (exact clearance) are on it: the avoidance that follows
    starts on the best collision-free branch, not on the obstacle-free one. Where the task gives
    its start, the branch starts there (sample 0 solved from it as the continuation does): the
    robot is there."""
    form = solver.form
    pr = form.problem
    robot = pr.robot
    nodes = sweep_manifold(form, grid=grid, progress=progress)
    first = None
    if pr.q_start is not None:
        first = solver.solve(pr.q_start, None, pr.params[0], pr.q_start, check_step=False)
        nodes[0] = first.q[None]
    allq = np.vstack(nodes)
    allp = np.repeat(pr.params, [len(K) for K in nodes], axis=0)
    cost_all = form.top_costs(allq, allp)
    if pr.scene is not None:
        cost_all[pr.scene.clearance(allq).distance < pr.margin] = np.inf
    costs = np.split(cost_all, np.cumsum([len(K) for K in nodes])[:-1])
    wrap = robot.periodic
    choice = dynamic_programming(nodes, costs, 2 * pr.options.max_step, wrap)
    Qdp = np.array([nodes[k][i] for k, i in enumerate(choice)])
    # unwrap so the path has no 2 pi jumps
    Qdp[:, wrap] = np.unwrap(Qdp[:, wrap], axis=0)
    N = len(Qdp)
    res = ContinuationResult(np.zeros_like(Qdp), np.zeros((N, form.z_size)))
    for k in range(N):
        q_prev = res.Q[k - 1] if k else Qdp[0]
        res.record(k, first if k == 0 and first is not None else
                   solver.solve(Qdp[k], None, pr.params[k], q_prev, check_step=False))
    log.info("global search: DP cost %.6g over %d samples", sum(c[i] for c, i in zip(costs, choice, strict=True)), N)
    return res
