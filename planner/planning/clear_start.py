"""A collision-free start for the NLPs with clearance constraints (one free direction).

At every run of consecutive samples with a too-close one, the self-motion manifold
is swept and the cheapest continuous collision-free branch joining the held
neighbours is chosen by dynamic programming (the global branch search's method,
with clearance in its node costs).
"""

from __future__ import annotations

import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.planning.planner import Planner
from planner.solve.globalsearch import dynamic_programming, node_costs, sweep_manifold

SWEEP_GRID = 90  # manifold sweep resolution of a run's samples
SWEEP_SEEDS = 4
NODE_EXTRA_MARGIN = tolerances.NODE_EXTRA_MARGIN  # m: a node keeps the margin plus this


def clear_start(planner: Planner, Q: np.ndarray, idx: np.ndarray, close: np.ndarray) -> np.ndarray:
    """Q with every run of `idx` that holds a too-close sample (of `close`) replaced by the
    cheapest collision-free branch joining its held neighbours. PlanningError where a run's
    held neighbours cannot be joined without collision."""
    out = Q.copy()
    for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
        if np.isin(run, close).any():
            out[run] = _run_start(planner, Q, run)
    return out


def _run_start(planner: Planner, Q: np.ndarray, run: np.ndarray) -> np.ndarray:
    pr = planner.problem
    sub = planner.related(pr.take(run)).formulation
    nodes = sweep_manifold(sub, grid=SWEEP_GRID, seeds=SWEEP_SEEDS)
    step = 2 * pr.options.max_step  # the sweep's nodes may lie farther apart than max_step
    costs = node_costs(sub, nodes, extra=NODE_EXTRA_MARGIN)
    # the held neighbours as fixed first and last nodes
    if run[0] > 0:
        nodes.insert(0, Q[run[0] - 1][None, :])
        costs.insert(0, np.zeros(1))
    if run[-1] + 1 < len(Q):
        nodes.append(Q[run[-1] + 1][None, :])
        costs.append(np.zeros(1))
    try:  # within the step bound where the sweep's nodes allow it (an NLP start that keeps it)
        choice = dynamic_programming(nodes, costs, pr.options.max_step, pr.robot.periodic)
    except PlanningError:
        choice = dynamic_programming(nodes, costs, step, pr.robot.periodic)
    chosen = np.array([nodes[k][i] for k, i in enumerate(choice)])
    return chosen[int(run[0] > 0): len(chosen) - int(run[-1] + 1 < len(Q))]
