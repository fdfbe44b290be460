"""`initial: optimal`: the top criterion's global optimum at s_0 (design.md §6).

A multi-start search over the self-motion manifold at the path's first point:
random starts within the joint limits (one turn where a joint has none), each
taken to a local optimum by the per-sample optimiser; the lowest objective wins.
"""

from __future__ import annotations

import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.solve.sample import SampleSolver


def initial_optimum(solver: SampleSolver, *, starts: int, seed: int = 0) -> np.ndarray:
    """The best of `starts` local optima of the top level at sample 0 (model coordinates)."""
    problem = solver.form.problem
    robot = problem.robot
    lo, hi = robot.bounds.start_box()
    rng = np.random.default_rng(seed)
    p0 = problem.params[0]
    best, best_val = None, np.inf
    for x0 in rng.uniform(lo, hi, size=(starts, robot.n)):
        q, ok = solver.optimiser.optimise(x0, p0, x0, 0.0)
        if not ok:
            continue
        q = robot.wrap(q)  # the same configuration, a sane number
        e_pos, e_rot = problem.task_errors(q[None], slice(0, 1))
        if max(e_pos[0], e_rot[0]) > tolerances.START_ON_PATH:
            continue
        val = solver.optimiser.objective(q, p0)
        if val < best_val - 1e-12:
            best, best_val = q, val
    if best is None:
        raise PlanningError("no configuration reaches the path's first point within the joint limits",
                            sample=0, time=float(problem.samples.t[0]))
    return best
