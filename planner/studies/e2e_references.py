"""The references the end-to-end bench holds plans against (one free direction): the
per-sample constrained optimum from a dense sweep of the self-motion manifold, the best motion
through such a sweep (the continuous reference), the per-sample optimum on the plan's own branch
polished on the exact geometry, and the optimal start's sweep reference."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.planning import planner_for
from planner.solve.globalsearch import dynamic_programming, node_costs, sweep_manifold
from planner.solve.initial import StartBatch
from planner.solve.manifold import representative, trace

REFERENCE_GRID = 180  # values per joint of the collision cases' sweep references
FINE_NODES_PER_STEP = 10  # sweep nodes to a joint step of max_step, for the continuous reference
POLISH_SPARE = 1e-6  # m


def criterion_sum(result: Any) -> float:
    """The top criterion summed over the plan's samples (a tracked one too: its values)."""
    return float(result.problem.levels[0].first.values(result.Q).sum())


def summed_cost(result: Any, Q: np.ndarray | None = None) -> float:
    """sum_k of the top level's objective at the plan's samples, or at Q (another plan of the same
    samples: the objective's scales are this plan's); the units of `constrained_reference`."""
    pr = result.problem
    form = planner_for(pr).formulation
    return float(np.sum(form.top_costs(result.Q if Q is None else Q, pr.params)))


def constrained_reference(result: Any) -> tuple[float, float, float, int]:
    """The references of issue 16 (r = 1), from a dense sweep of the self-motion manifold at every
    sample: the smallest top-level objective among the configurations that keep the margin (exact
    clearance; the best such node polished, `polished`) and among all the nodes, summed; no
    continuity between samples, so no plan can be below them (up to the sweep's resolution), and a
    plan that must switch branches is well above them.
    Third, the continuous one: the least sum over sweep nodes that keep the margin, joined by steps
    of at most max_step (dynamic programming; from the task's start where it gives one): what a
    plan that switches branches can reach, up to the sweep's resolution. Fourth, how often the
    per-sample reference's minimisers of neighbouring samples are more than max_step apart: a
    motion cannot follow it there (it jumps between branches of the self-motion manifold)."""
    pr = result.problem
    planner = planner_for(pr)
    form = planner.formulation
    nodes = sweep_manifold(form, grid=REFERENCE_GRID, seeds=4)
    costs = node_costs(form, nodes)  # inf where a node does not keep the margin
    everywhere = node_costs(form, nodes, extra=None)
    clear_total, total, minimisers = 0.0, 0.0, []
    for k, (K, cost) in enumerate(zip(nodes, costs, strict=True)):
        if not np.isfinite(cost).any():
            return float("nan"), float("nan"), float("nan"), 0
        best = int(np.argmin(cost))
        clear_total += min(float(cost[best]), polished(planner, K[best], k))
        total += float(everywhere[k].min())
        minimisers.append(K[best])
    steps = np.abs(np.diff(pr.robot.wrap(np.array(minimisers)), axis=0))
    steps = np.where(pr.robot.periodic, np.minimum(steps, 2 * np.pi - steps), steps)
    jumps = int((steps.max(axis=1) > pr.options.max_step).sum())
    return clear_total, total, continuous(result, form, nodes, costs), jumps


def continuous(result: Any, form: Any, nodes: list[np.ndarray], costs: list[np.ndarray]) -> float:
    """The least summed top-level objective over sweep nodes that keep the margin (`costs`: inf
    where not), neighbouring samples' nodes at most max_step apart, from the task's start where
    it gives one: a motion, so an upper bound on the best one, to within the sweep's resolution
    (the steps between nodes are restricted to the nodes: a coarse sweep lags a branch that moves
    at max_step). NaN where no such motion joins the samples."""
    pr = result.problem
    if pr.q_start is not None:  # the task gives its start: the reference starts there too
        nodes, costs = [result.Q[:1], *nodes[1:]], [form.top_costs(result.Q[:1], pr.params[0]), *costs[1:]]
    try:
        choice = dynamic_programming(nodes, costs, pr.options.max_step, pr.robot.periodic)
    except PlanningError:
        return float("nan")
    return float(sum(costs[k][i] for k, i in enumerate(choice)))


def fine_grid(problem: Any) -> int:
    """Values per joint of a sweep whose nodes are FINE_NODES_PER_STEP to a step of max_step."""
    return max(REFERENCE_GRID, math.ceil(2 * np.pi * FINE_NODES_PER_STEP / problem.options.max_step))


def fine_continuous_reference(result: Any) -> float:
    """`continuous` over a sweep at `fine_grid` values per joint: where the per-sample
    reference cannot be followed, the continuous one is the measure, and a coarse sweep would
    make it easy to meet."""
    form = planner_for(result.problem).formulation
    nodes = sweep_manifold(form, grid=fine_grid(result.problem), seeds=4)
    return continuous(result, form, nodes, node_costs(form, nodes))


def polished(planner: Any, q0: np.ndarray, k: int) -> float:
    """The top-level objective at sample k at a constrained optimum from the sweep node q0, where
    it converges on the path, within the limits and keeps the margin (exact clearance); else inf.
    A sweep node next to an active clearance constraint lies up to a grid step inside it. A planar
    arm: min top_cost s.t. the task, the joint limits and every clearance row of its capsules
    (`CollisionScene.symbolic`: exact against spheres) >= 0, by Ipopt; a URDF robot: the
    per-sample optimiser (`planner.solve.optimiser`, its cover's smooth minimum >= 0)."""
    pr, form = planner.problem, planner.formulation
    if pr.robot.source is None and pr.scene is not None:
        polisher = form.built(PolishKey(pr.margin), lambda: ExactPolisher.of(form))
        lbx, ubx = pr.robot.bounds.nlp_box()
        sol = polisher.solver(x0=q0, p=pr.params[k], lbx=lbx, ubx=ubx, lbg=polisher.lbg, ubg=polisher.ubg)
        q, ok = pr.robot.wrap(np.array(sol["x"]).ravel(), ref=q0), bool(polisher.solver.stats()["success"])
    else:
        q, ok = planner.solver.optimiser.optimise(q0, pr.params[k], q0, 0.0)
    e_pos, e_rot = pr.task_errors(q[None], np.array([k]))
    if (not ok or max(e_pos[0], e_rot[0]) > tolerances.TASK or not pr.robot.bounds.contains(q[None])[0]
            or (pr.scene is not None and not pr.scene.keeps(q[None], pr.margin)[0])):
        return float("inf")
    return float(form.top_costs(q[None], pr.params[k])[0])


class PolishKey(NamedTuple):
    margin: float


class ExactPolisher(NamedTuple):
    """Ipopt on min top_cost(q; p) s.t. e(q; p) = 0, rows(q) >= 0 (a planar arm's clearance rows
    at the margin + POLISH_SPARE: Ipopt's optimum on the margin may lie a rounding error inside
    it), and the bounds of its g."""

    solver: Any
    lbg: np.ndarray
    ubg: np.ndarray

    @classmethod
    def of(cls, form: Any) -> ExactPolisher:
        pr = form.problem
        g = ca.vertcat(form.e, pr.scene.symbolic(pr.sym, pr.margin + POLISH_SPARE)(form.q))
        m = form.e.shape[0]
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                "ipopt.max_iter": 200}
        nlp = {"x": form.q, "p": form.p, "f": form.top_cost(form.q, form.p), "g": g}
        return cls(ca.nlpsol("polish", "ipopt", nlp, opts), np.zeros(g.shape[0]),
                   np.concatenate([np.zeros(m), np.full(g.shape[0] - m, np.inf)]))


def branch_reference(result: Any) -> float:
    """The reference of issue 16 on the plan's own branch (r = 1): at every sample the
    self-motion curve through the plan's configuration is traced (`planner.solve.manifold`),
    and the least top-level objective is taken over its arc that holds the plan's configuration
    and keeps the margin (exact clearance) within the joint limits, the arc ending at the first
    node either way that does not; summed. What the plan could have at each sample without
    passing an obstacle or a limit on the way; no continuity between samples."""
    pr = result.problem
    planner = planner_for(pr)
    form = planner.formulation
    rows = StartBatch(planner.solver, pr.params[0]).constraint_rows
    hd = planner.solver.optimiser.hd
    total = 0.0
    for k0 in range(0, len(result.Q), 50):  # a few calls of 50 seeds: the trace's nodes fit in memory
        ks = np.arange(k0, min(k0 + 50, len(result.Q)))
        for k, tr in zip(ks, trace(form, rows, result.Q[ks], pr.params[ks], hd), strict=True):
            X = representative(form, tr.nodes)
            keep = pr.robot.bounds.contains(X) & pr.scene.keeps(X, pr.margin)
            arc = tr.arc(keep)
            total += float(form.top_costs(X[arc], pr.params[k]).min())
    return total



def sweep_reference(solver: Any, region: Any = None) -> float:
    """The least objective at s_0 over the global search's sweep of the self-motion manifold
    (`sweep_manifold`, every joint fixed at 120 values), its best nodes within the limits (and
    inside the tolerance region's bounds `region`, where given) polished by the per-sample
    optimiser: a reference for one free direction that no start search draws."""
    pr = solver.form.problem
    p0 = pr.params[0]
    nodes = sweep_manifold(solver.form, grid=120)[0]
    nodes = nodes[pr.robot.bounds.contains(nodes)]
    if region is not None and len(nodes):
        inside = region.values(nodes, np.repeat(p0[None], len(nodes), axis=0)).min(axis=1, initial=np.inf)
        nodes = nodes[inside >= -tolerances.IN_REGION]
    values = np.array([solver.optimiser.objective(q, p0) for q in nodes])
    best = float(values.min()) if len(values) else float("nan")
    for i in np.argsort(values)[:4]:
        q, ok = solver.optimiser.optimise(nodes[i], p0, nodes[i], 0.0)
        if ok:
            best = min(best, float(solver.optimiser.objective(q, p0)))
    return best
