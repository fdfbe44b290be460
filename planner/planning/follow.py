"""The obstacle pass's first strategy: the continuation follows the active clearance constraint.

One level, stationarity, a free direction to move along the constraint: every
stretch that breaks the clearance is followed along g(q) = 0 (`follow_clearance`),
every held sample the per-sample constrained optimum (KKT with the clearance
multiplier). Where the multiplier turns negative the constraint lets go and the
continuation resumes from the constrained configuration.
"""

from __future__ import annotations

import logging
import time
from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import UnreachablePathError
from planner.numerics.codegen import NumpyFunction
from planner.planning.avoidance import holding
from planner.planning.obstacle_pass import Avoided, ObstaclePass, with_derivatives
from planner.planning.planner import Planner
from planner.solve.clearance import follow_clearance
from planner.solve.windows import step_windows

log = logging.getLogger(__name__)


class ClearanceDerivativesKey(NamedTuple):
    rows: object  # as `ClearanceFunctionKey`


def follows_constraint(planner: Planner) -> bool:
    """Whether the continuation can follow a clearance constraint: one level solved by
    stationarity, a free direction to move along the constraint (z has more than the joints)
    and no tolerance region (its bounds are the continuation's active set already)."""
    pr, form = planner.problem, planner.formulation
    return (pr.options.method == "stationarity" and len(pr.levels) == 1 and form.z_size > form.n
            and pr.taskspace.region is None)


def follow(ob: ObstaclePass) -> Avoided | None:
    """The plan with every stretch that breaks the clearance followed along the active
    constraint; None where a stretch is lost, the exact clearance is not kept there or the task
    is not met (the window NLP takes the plan then)."""
    planner = ob.planner
    pr, form = planner.problem, planner.formulation
    scene = pr.scene
    assert scene is not None
    t0 = time.perf_counter()
    d2 = planner.compiled(ClearanceDerivativesKey(ob.rows), lambda: with_derivatives(ob.function))
    at = NumpyFunction(d2)

    def clearance(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        g, dg, d2g = at(q)
        return float(g[0, 0]), dg.ravel(), d2g

    def values(Q: np.ndarray) -> np.ndarray:
        return form.mapped(d2, len(Q))(Q.T)[0].ravel()

    track = follow_clearance(planner.solver.kkt, clearance, values, ob.nlp.Q, pr.params, planner.joint_limits.bounds,
                             pr.options.max_step, lambda j, q: _resume(ob, j, q), movable_start=pr.q_start is None)
    ob.times.solve += time.perf_counter() - t0
    if track.lost is not None or not track.held:
        log.debug("clearance constraint followed to sample %s of %d", track.lost, len(ob.nlp.Q))
        return None
    exact = scene.clearance(track.Q)
    if exact.distance.min() < pr.margin or planner.task_error(track.Q).max() > tolerances.TASK:
        return None
    held = np.asarray(track.held)
    names = holding(planner, exact.pair, held)
    note = Note(NoteKind.OBSTACLE_HELD, f"{', '.join(names)} holds the optimum at samples "
                f"{sample_ranges(track.held)} (clearance constraint active, followed by the continuation)",
                tuple(track.held), {"by": names, "how": "continuation"})
    return Avoided(planner.with_integrals(ob.nlp, track.Q), ob.branch.holding(held), note)


def _resume(ob: ObstaclePass, j: int, q: np.ndarray) -> np.ndarray | None:
    """The continuation from q at sample j - 1 to the end (None: it jumps, meets a limit or
    misses the path: the window NLP takes the plan)."""
    pr = ob.planner.problem
    sub = pr.take(slice(j - 1, len(ob.nlp.Q)))
    try:
        cont = ob.planner.related(sub).continuation(q)
    except UnreachablePathError:
        return None
    if cont.limited or cont.unmet or cont.optimiser_samples or len(step_windows(cont.Q, pr.options.max_step)):
        return None
    return cont.Q[1:]
