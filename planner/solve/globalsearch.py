"""Global branch search for r = 1 (`search: global`).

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
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.numerics.codegen import NumpyFunction, compiled_lazily
from planner.solve.continuation import ContinuationResult
from planner.solve.formulation import Formulation
from planner.solve.sample import SampleSolver
from planner.task.problem import Problem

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


class NewtonKey(NamedTuple):
    iterations: int


NEWTON_ROUND = 6  # Newton iterations per compiled call of the sweep
NEWTON_ROUNDS = 5  # calls for random starts (30 iterations); continued nodes converge in the first
CONVERGED = tolerances.SWEEP_CONVERGED  # max |[e; q_j - v]| of a converged node


def _newton_round(form: Formulation) -> ca.Function:
    """(x, p, v, s) -> (x after NEWTON_ROUND steps of Newton's method on [e(x; p); s^T x - v] = 0,
    |residual|_inf there); s: the unit vector of the swept joint. A step is clipped to 0.5 rad per
    joint (a start far from the manifold does not jump across it), and is zero where the linear
    solve gives no finite step below 1e6 (a singular Jacobian: the node stays, unconverged).
    Compiled once per problem for every joint."""

    def build() -> ca.Function:
        q, p = form.q, form.p
        v, sel = ca.SX.sym("v"), ca.SX.sym("s", form.n)
        F = ca.vertcat(form.e, ca.dot(sel, q) - v)
        J = ca.jacobian(F, q)
        dx = ca.solve(J, -F)
        finite = ca.sum1(ca.fabs(dx)) < 1e6  # false for NaN too
        step = ca.Function("newton_step", [q, p, v, sel],
                           [q + ca.if_else(finite, ca.fmin(ca.fmax(dx, -0.5), 0.5), ca.DM.zeros(form.n))])
        x = q
        for _ in range(NEWTON_ROUND):
            x = step(x, p, v, sel)
        residual = ca.Function("residual", [q, p, v, sel], [ca.norm_inf(F)])
        return ca.Function("newton_round", [q, p, v, sel], [x, residual(x, p, v, sel)])

    recipe = f"sweep newton round={NEWTON_ROUND}"
    return form.built(NewtonKey(NEWTON_ROUND), lambda: compiled_lazily(
        "newton_round", form.derived_key(recipe, __name__), build))


class _BatchedNewton:
    """Newton's method on [e(q; p); q_j - v] = 0 over many starts at once (rows of X)."""

    def __init__(self, form: Formulation, joint: int) -> None:
        self.f, self.n = _newton_round(form), form.n
        self.sel = np.eye(self.n)[joint]
        self._maps: dict[int, NumpyFunction] = {}  # by batch size

    def __call__(self, X: np.ndarray, pk: np.ndarray, V: np.ndarray, *, rounds: int = NEWTON_ROUNDS) -> np.ndarray:
        """The converged rows; rows that fail come back as NaN. After the first round, a round
        that converges no further row ends the search (starts next to a solution converge
        quadratically, within a round, or not at all), `rounds` at most."""
        K = len(X)
        fm = self._maps.get(K)
        if fm is None:
            fm = self._maps[K] = NumpyFunction(self.f.map(K))
        X = X.T.copy()
        P, S = np.repeat(pk[:, None], K, axis=1), np.repeat(self.sel[:, None], K, axis=1)  # every input mapped
        done = np.zeros(K, dtype=bool)
        for i in range(rounds):
            X, res = fm(X, P, V[None, :], S)
            res = res.ravel()
            converged = res < CONVERGED
            if converged.all() or (i and converged.sum() == done.sum()):
                done = converged
                break
            done = converged
        X = X.T
        X[~done] = np.nan
        return X


def _sweep_joint(form: Formulation, jsw: int, *, grid: int, seeds: int, rng_seed: int,
                 progress: Callable[[str, int, int], None] | None) -> list[np.ndarray]:
    """Manifold samples with joint `jsw` fixed at `grid` values, continued along the path."""
    pr = form.problem
    robot = pr.robot
    n = robot.n
    P = pr.params
    N = len(P)
    lo, hi = robot.bounds.start_box()
    values = np.linspace(lo[jsw], hi[jsw], grid, endpoint=not (hi[jsw] - lo[jsw] >= 2 * np.pi - tolerances.IN_LIMITS))
    rng = np.random.default_rng(rng_seed)

    newton = _BatchedNewton(form, jsw)

    nodes: list[np.ndarray] = []
    branch_q = np.zeros((0, n))
    branch_v = np.zeros(0)
    for k in range(N):
        starts_q, starts_v = [branch_q], [branch_v]
        reseed = k == 0 or k % 25 == 0
        if reseed:
            # (re)seed: random starts at every grid value find branches that appear later
            reps = seeds if k == 0 else 2
            X0 = rng.uniform(lo, hi, size=(grid * reps, n))
            V0 = np.tile(values, reps)
            X0[:, jsw] = V0
            starts_q.append(X0)
            starts_v.append(V0)
        X0, V0 = np.vstack(starts_q), np.concatenate(starts_v)
        # continued nodes start next to a solution; random ones may need every round
        X = robot.wrap(newton(X0, P[k], V0, rounds=NEWTON_ROUNDS if reseed else 2)) if len(X0) else X0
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


def node_costs(form: Formulation, nodes: list[np.ndarray], *, extra: float | None = 0.0) -> list[np.ndarray]:
    """The top-level objective at every node of every sample (`sweep_manifold`'s list), +inf
    where a node comes closer than the margin (+ `extra`, m) to an obstacle (exact clearance;
    `extra` None: at every node, obstacles or not)."""
    pr = form.problem
    allq = np.vstack(nodes)
    cost = form.top_costs(allq, np.repeat(pr.params, [len(K) for K in nodes], axis=0))
    if pr.scene is not None and extra is not None:
        cost[~pr.scene.keeps(allq, pr.margin + extra)] = np.inf
    return np.split(cost, np.cumsum([len(K) for K in nodes])[:-1])


Admissible = Callable[[int, np.ndarray], np.ndarray]  # (sample, its nodes K x n) -> keeps the margin (K,)


def dynamic_programming(nodes: list[np.ndarray], costs: list[np.ndarray], max_step: float,
                        wrap: np.ndarray, admissible: Admissible | None = None,
                        times: np.ndarray | None = None) -> list[int]:
    """Index of the chosen node at every sample: least summed cost, steps <= max_step.

    `admissible` (where given) is asked only about the nodes a continuous branch reaches (a
    finite cost, within max_step of a node reached at the sample before): the others are off
    every branch whatever it answers. The pass stops at the first sample no admissible node
    reaches (PlanningError naming it, and its time where `times` are given): the collision
    checks of a blocked path end there."""
    acc, reached = _admitted(costs[0], nodes[0], 0, admissible)
    back: list[np.ndarray] = []
    for k in range(1, len(nodes)):
        if not np.isfinite(acc).any():
            break
        D = _dist(nodes[k], nodes[k - 1], wrap)  # K_k x K_{k-1}
        tot = np.where(max_step >= D, acc[None, :], np.inf)
        j = np.argmin(tot, axis=1)
        best = tot[np.arange(len(j)), j]
        back.append(j)
        acc, reached = _admitted(best + costs[k], nodes[k], k, admissible)
    if not np.isfinite(acc).any():
        k = len(back)  # the last sample reached, by no admissible node
        why = ("raise redundancy.max_step or the number of samples" if admissible is None or not reached else
               f"each of the {reached} configuration(s) on the self-motion manifold that a branch reaches there "
               "comes closer than environment.margin")
        raise PlanningError(f"the global branch search found no continuous branch to this sample: {why}",
                            sample=k, time=None if times is None else float(times[k]))
    path = [int(np.argmin(acc))]
    for j in reversed(back):
        path.append(int(j[path[-1]]))
    return path[::-1]


def _admitted(acc: np.ndarray, X: np.ndarray, k: int, admissible: Admissible | None) -> tuple[np.ndarray, int]:
    """acc with +inf at the reached nodes (finite acc) that `admissible` refuses; the number reached."""
    reached = np.flatnonzero(np.isfinite(acc))
    if admissible is None or not reached.size:
        return acc, len(reached)
    out = acc.copy()
    out[reached[~admissible(k, X[reached])]] = np.inf
    return out, len(reached)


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
        if pr.scene is not None and not pr.scene.keeps(first.q[None], pr.margin)[0] \
                and pr.scene.keeps(pr.q_start[None], pr.margin)[0]:
            first = None  # the stationary point next to a clear start is not: the branch starts at the start
        nodes[0] = (first.q if first is not None else pr.q_start)[None]
    costs = node_costs(form, nodes, extra=None)
    wrap = robot.periodic
    scene = pr.scene
    clear = None if scene is None else (lambda _k, X: scene.keeps(X, pr.margin))
    choice = dynamic_programming(nodes, costs, 2 * pr.options.max_step, wrap, clear, pr.samples.t)
    Qdp = np.array([nodes[k][i] for k, i in enumerate(choice)])
    # unwrap so the path has no 2 pi jumps
    Qdp[:, wrap] = np.unwrap(Qdp[:, wrap], axis=0)
    N = len(Qdp)
    res = ContinuationResult(np.zeros_like(Qdp), np.zeros((N, form.z_size)))
    for k in range(N):
        q_prev = res.Q[k - 1] if k else Qdp[0]
        res.record(k, first if k == 0 and first is not None else
                   solver.solve(Qdp[k], None, pr.params[k], q_prev, check_step=False))
    _keep_clear(res, Qdp, pr)
    log.info("global search: DP cost %.6g over %d samples", sum(c[i] for c, i in zip(costs, choice, strict=True)), N)
    return res


def _keep_clear(res: ContinuationResult, Qdp: np.ndarray, pr: Problem) -> None:
    """Where a sample's polish (the criterion's stationary point near the DP's node) comes closer
    than the margin, the branch keeps the DP's node there (collision-free: the DP takes only nodes
    of finite cost, `node_costs`), as a sample whose top level is not met (the solve stages
    re-solve it under the clearance constraints)."""
    if pr.scene is None:
        return
    n = pr.n
    for k in np.flatnonzero(~pr.scene.keeps(res.Q, pr.margin)).tolist():
        res.Q[k], res.Z[k, :n] = Qdp[k], Qdp[k]
        if k not in res.unmet and (k or pr.q_start is None):  # a given start is held where it is
            res.unmet.append(k)
        if k in res.optimiser_samples:
            res.optimiser_samples.remove(k)
    res.unmet.sort()
