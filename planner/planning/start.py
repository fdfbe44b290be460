"""Step `start`: the configurations the plan may start from, best first.

A given start (`initial.angles`) is the only candidate; it must not penetrate an
obstacle or the robot itself. `initial: optimal` searches the top criterion's
optima at s_0 over the self-motion manifold (`planner.solve.initial`; a task run
again reuses the earlier answer, and one command planning it again with more samples its
own, `planner.planning.start_cache`); among obstacles
the best configurations that keep the margin
(`planner.planning.clear_starts.clear_candidates`); with a tolerance region, the optima
inside it (`planner.planning.tolerance.region_starts`).
"""

from __future__ import annotations

import dataclasses
import logging
import time

from planner.diagnostics import check_start_clearance
from planner.planning.clear_starts import clear_candidates
from planner.planning.fixed_links import check_fixed_links
from planner.planning.start_cache import handed_search, reused_search
from planner.planning.state import Run, Solution, Stepped
from planner.planning.tolerance import region_starts
from planner.solve.constraints import tolerance_of
from planner.solve.initial import Candidate, StartSearch

log = logging.getLogger(__name__)


def start(sol: Solution, run: Run) -> Stepped:
    pr = sol.problem
    check_start_clearance(pr)
    check_fixed_links(pr)
    if pr.q_start is not None:
        return Stepped(dataclasses.replace(sol, candidates=(Candidate(pr.q_start, float("nan")),)))
    t0 = time.perf_counter()
    if pr.task.initial.reuse:
        search, reused = reused_search(sol.planner, lambda: _search(sol, run))
        if reused:
            log.info("the optimal start's search: the answer of an earlier run of the same task")
    else:
        search = handed_search(sol.planner, lambda: _search(sol, run))
    candidates, cleared = tuple(search.candidates), None
    if pr.scene is not None:
        found, cleared = clear_candidates(sol.planner, search)
        candidates = tuple(found)
    sol.times.initial = time.perf_counter() - t0
    return Stepped(dataclasses.replace(sol, candidates=candidates, cleared=cleared))


def _search(sol: Solution, run: Run) -> StartSearch:
    """The optimal start's search (inside the tolerance region where the path has one)."""
    search = sol.planner.initial_search(progress=run.progress)
    return region_starts(sol.planner, search) if tolerance_of(sol.planner.constraints) is not None else search
