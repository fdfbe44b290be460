"""`initial: optimal` among obstacles: the best configuration at s_0 that keeps the margin.

The optima of the top criterion at s_0 (`planner.solve.initial`) that keep the margin are
candidates as they are. Where the global optimum does not keep it, the self-motion manifold
at s_0 is sampled for configurations that do (one free direction: the dense sweep of the
global search, every joint at `SWEEP_GRID` values; more: `MANIFOLD_STARTS` random starts
projected onto the path's first point); they are candidates, and so is the criterion's
constrained optimum (the clearance rows >= 0, Ipopt) polished from the best of them and
from each colliding optimum.
The candidates are the clear ones, best first; the `ClearStart` says what the obstacles cost.
Where none keeps the margin, a ClearanceError gives the evidence: how many configurations on
the manifold were tried, the largest clearance found and its pair.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.errors import ClearanceError, PlanningError
from planner.planning.avoidance import constrained_start
from planner.planning.planner import Planner
from planner.solve.globalsearch import sweep_manifold
from planner.solve.initial import Candidate, StartBatch, StartSearch

SWEEP_GRID = 90  # values per joint of the sweep at s_0 (one free direction)
SWEEP_SEEDS = 4
MANIFOLD_STARTS = 512  # random starts projected onto the path's first point (several free directions)
POLISHED = 4  # clear manifold configurations the constrained optimum is polished from


class ClearStart(NamedTuple):
    """What keeping the margin did to the start: the global optimum's objective, the obstacle
    (or link pair) it penetrates or comes closest to and its clearance [m], and how many
    configurations of the manifold were sampled (0: the optima sufficed)."""

    global_value: float
    pair: str
    clearance: float
    sampled: int


def clear_candidates(planner: Planner, search: StartSearch) -> tuple[list[Candidate], ClearStart | None]:
    """The candidates at s_0 that keep the margin, best first, and what the obstacles cost
    (None where the global optimum keeps the margin)."""
    pr = planner.problem
    scene = pr.scene
    assert scene is not None
    out: list[Candidate] = []
    for cand in search.candidates:  # the optima that keep the margin, and the others' constrained optima
        q = cand.q if scene.clearance(cand.q[None]).distance[0] >= pr.margin else constrained_start(planner, cand.q)
        if q is cand.q:
            out.append(cand)
        elif q is not None and scene.clearance(q[None]).distance[0] >= pr.margin - tolerances.TASK:
            out.append(Candidate(q, planner.solver.optimiser.objective(q, pr.params[0])))
    best = scene.clearance(search.q[None])
    if best.distance[0] >= pr.margin:
        return sorted(out, key=lambda c: c.value), None
    nodes = _manifold(planner)  # the global optimum does not keep the margin: what else does?
    free = nodes[scene.keeps(nodes, pr.margin)] if len(nodes) else nodes
    values = np.array([planner.solver.optimiser.objective(q, pr.params[0]) for q in free])
    for q0 in free[np.argsort(values)[:POLISHED]]:
        q = constrained_start(planner, q0)
        if q is not None and scene.clearance(q[None]).distance[0] >= pr.margin - tolerances.TASK:
            out.append(Candidate(q, planner.solver.optimiser.objective(q, pr.params[0])))
    # the clear configurations themselves: the cover the constrained optimum keeps is larger than
    # the links, so one may be better than any polished from
    out += [Candidate(q, float(v)) for q, v in zip(free, values, strict=True)]
    info = ClearStart(search.value, best.pair[0], float(best.distance[0]), len(nodes))
    if not out:
        raise _no_clear_start(planner, nodes, info)
    return _distinct(out), info


def _manifold(planner: Planner) -> np.ndarray:
    """Configurations on the self-motion manifold at s_0 within the joint limits."""
    pr = planner.problem
    if pr.r == 1:
        try:
            nodes = sweep_manifold(planner.related(pr.take(np.arange(1))).formulation, grid=SWEEP_GRID,
                                   seeds=SWEEP_SEEDS)[0]
        except PlanningError:
            return np.zeros((0, pr.n))
    else:
        lo, hi = pr.robot.bounds.start_box()
        X0 = np.random.default_rng(1).uniform(lo, hi, size=(MANIFOLD_STARTS, pr.n))
        nodes, res = StartBatch(planner.solver, pr.params[0]).onto_path(X0)
        nodes = nodes[res < tolerances.PROJECTION]
        e_pos, e_rot = pr.task_errors(nodes, np.zeros(len(nodes), dtype=int))
        nodes = nodes[np.maximum(e_pos, e_rot) <= tolerances.START_ON_PATH]
    return nodes[pr.robot.bounds.contains(nodes)]


def _distinct(cands: list[Candidate]) -> list[Candidate]:
    """Best first, configurations within `tolerances.POLISH_DISTANCE` of a better one dropped (the
    same constrained optimum polished from several seeds)."""
    out: list[Candidate] = []
    for c in sorted(cands, key=lambda c: c.value):
        if all(np.abs(c.q - o.q).max() > tolerances.POLISH_DISTANCE for o in out):
            out.append(c)
    return out


def _no_clear_start(planner: Planner, nodes: np.ndarray, info: ClearStart) -> ClearanceError:
    pr = planner.problem
    scene = pr.scene
    assert scene is not None
    where = scene.clearance(nodes, remembered=False) if len(nodes) else None
    k = int(np.argmax(where.distance)) if where is not None else -1
    pair, best = (where.pair[k], float(where.distance[k])) if where is not None else (info.pair, info.clearance)
    link, other = pair.split("|")
    return ClearanceError(
        f"no configuration at the path's first point keeps environment.margin ({pr.margin:g} m): of "
        f"{len(nodes)} configurations sampled on the self-motion manifold and the criterion's optima, the "
        f"clearest comes to {best:.3g} m ({link} against {other}); move the path's start away from {other}, "
        "lower environment.margin, or give initial.angles", pair=pair, distance=best, sample=0,
        time=float(pr.samples.t[0]))
