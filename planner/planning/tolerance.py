"""Step `tolerance`: the plan kept inside the path's tolerance region.

One level, stationarity: the continuation already holds the region's active bounds
(`planner.solve.active_set.region_continuation`); a solve stage that moved samples out
of the region (a window NLP spreading a jump) is followed again from the first such
sample. Priorities and direct minimisation: the whole-path NLP with the bounds at every
sample, the samples near those outside the region giving their top-level optimality rows
up. The samples where a bound holds the optimum are named in a `tolerance_held` note,
with the bounds. `region_starts` is `initial: optimal` inside the region.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import InputError, PlanningError
from planner.planning.obstacle_pass import GROW
from planner.planning.planner import Planner, planner_for
from planner.planning.solve import solve_levels
from planner.planning.state import Branch, Run, Solution, Stepped
from planner.solve.constraints import tolerance_of
from planner.solve.initial import Candidate, StartSearch, on_first_point
from planner.solve.transcription import NLPSolution
from planner.task.problem import build_problem

REGION_STARTS = 8  # random starts of the optimal start's search inside the region (at most initial.starts)
TWIN_STARTS = 3  # the exact twin's optima at s_0 that start the region's optimiser


def tolerance(sol: Solution, run: Run) -> Stepped:
    planner = sol.planner
    bounds = tolerance_of(planner.constraints)
    if bounds is None:
        return Stepped(sol)
    nlp = sol.need_nlp()
    outside = np.flatnonzero(bounds.values(nlp.Q).min(axis=1, initial=np.inf) < -tolerances.IN_REGION)
    if not outside.size:  # the held samples on the branch: the obstacle pass solves them again
        return Stepped(dataclasses.replace(sol, branch=_holding(sol.need_branch(), bounds.held(nlp.Q))))
    pr = planner.problem
    if outside[0] == 0 and pr.q_start is not None:
        raise PlanningError("the given start lies outside the path's tolerance region", sample=0,
                            time=float(pr.samples.t[0]))
    t0 = time.perf_counter()
    branch = sol.need_branch()
    if pr.options.method == "stationarity" and len(pr.levels) == 1:
        branch = _followed_again(planner, branch, nlp.Q, int(outside[0]))
        new = dataclasses.replace(planner.with_integrals(nlp, branch.cont.Q), success=True)
    else:
        new = planner.with_integrals(nlp, _whole_path(sol, run, outside))
    sol.times.solve += time.perf_counter() - t0
    return Stepped(dataclasses.replace(sol, nlp=new, branch=_holding(branch, bounds.held(new.Q))))


def held(sol: Solution, run: Run) -> Stepped:
    """The samples a bound of the tolerance region holds (after the obstacle pass), on the branch
    and in a note."""
    bounds = tolerance_of(sol.planner.constraints)
    if bounds is None:
        return Stepped(sol)
    names = bounds.held(sol.need_nlp().Q)
    return Stepped(dataclasses.replace(sol, branch=_holding(sol.need_branch(), names)), (held_note(names),))


def _holding(branch: Branch, names: list[str]) -> Branch:
    """The branch with the samples where a bound is active (`names` non-empty) held by the region:
    stationary with respect to it, solved again by the window and whole-path NLPs."""
    return dataclasses.replace(branch, held_by_tolerance=[k for k, active in enumerate(names) if active])


def _followed_again(planner: Planner, branch: Branch, Q: np.ndarray, first: int) -> Branch:
    """The branch with the plan Q followed again inside the region from sample `first` on (the
    region's continuation from sample first - 1); its samples from there on KKT points with the
    active bounds, none of them fallback."""
    pr = planner.problem
    start = max(first - 1, 0)
    sub = planner.related(pr.take(slice(start, pr.samples.N))).continuation(Q[start])
    cont = branch.cont
    out = Q.copy()
    out[start:] = sub.Q
    shift = {k + start: v for k, v in sub.sides.items()}
    new = dataclasses.replace(
        cont, Q=out, Z=np.vstack([cont.Z[:start], sub.Z]), unmet=[k for k in cont.unmet if k < start],
        limited=[k for k in cont.limited if k < start] + sorted(shift),
        sides={**{k: v for k, v in cont.sides.items() if k < start}, **shift},
        optimiser_samples=[k for k in cont.optimiser_samples if k < start] + [k + start for k in sub.optimiser_samples],
        classes={**{k: c for k, c in cont.classes.items() if k < start},
                 **{k + start: c for k, c in sub.classes.items()}})
    return dataclasses.replace(branch, cont=new, windows=[k for k in branch.windows if k < start])


def region_starts(planner: Planner, search: StartSearch, *, seed: int = 0) -> StartSearch:
    """`initial: optimal` inside the tolerance region: the search's optima that lie inside it,
    and the per-sample optimiser's optimum with the region's bounds (Ipopt) from each one that
    does not, from `initial.starts` random starts and from the exact twin's best optima
    (`_exact_twin`), best first."""
    pr = planner.problem
    bounds = tolerance_of(planner.constraints)
    assert bounds is not None
    opt, p0 = planner.solver.optimiser, pr.params[0]

    def inside(q: np.ndarray) -> bool:
        return bool(bounds.values(q[None], p0[None]).min(initial=np.inf) >= -tolerances.IN_REGION)

    found = [c for c in search.candidates if inside(c.q)]
    lo, hi = pr.robot.bounds.start_box()
    randoms = list(np.random.default_rng(seed).uniform(lo, hi, size=(min(pr.options.starts, REGION_STARTS), pr.n)))
    seeds = [c.q for c in search.candidates if not inside(c.q)] + randoms
    tried = len(seeds)
    seeds += _exact_twin(planner)
    for x in seeds:
        q, ok = opt.optimise(opt.onto_path(x, p0), p0, x, 0.0)
        if ok and on_first_point(pr, q) and inside(q):
            found.append(Candidate(q, opt.objective(q, p0)))
    if not found:
        raise PlanningError("no configuration at the path's first point inside its tolerance region was found "
                            f"({tried} starts); widen path.tolerance or give initial.angles", sample=0,
                            time=float(pr.samples.t[0]))
    kept: list[Candidate] = []
    for c in sorted(found, key=lambda c: c.value):
        if all(np.abs(c.q - o.q).max() > tolerances.POLISH_DISTANCE for o in kept):
            kept.append(c)
    return search._replace(candidates=tuple(kept), polished_by_ipopt=search.polished_by_ipopt + len(seeds))


def _exact_twin(planner: Planner) -> list[np.ndarray]:
    """The best optima at s_0 (`TWIN_STARTS` at most) of the exact twin: the task with every row
    exact and without its environment, by its own start search. They start the exact task's
    branches; the region's own optima at s_0 may all lie on branches that fold where an exact
    one runs on, and the region's optimiser from these finds optima on (or next to) them. None
    for a program's run, where the exact task has no redundancy, or where its first sample
    differs."""
    pr = planner.problem
    if pr.refined is not None:
        return []
    task = pr.task
    exact = task.model_copy(update={"path": task.path.model_copy(update={"tolerance": None}), "environment": None})
    try:
        twin = build_problem(exact, pr.text, pr.base_dir)
    except InputError:
        return []
    if twin.params.shape != pr.params.shape or not np.allclose(twin.params[0], pr.params[0]):
        return []
    return [c.q for c in planner_for(twin).initial_search().candidates[:TWIN_STARTS]]


def held_note(names: list[str]) -> Note:
    """The `tolerance_held` note from the bounds active at each sample (`ToleranceBounds.held`)."""
    by: dict[str, list[int]] = {}
    for k, active in enumerate(names):
        for name in filter(None, active.split("|")):
            by.setdefault(name, []).append(k)
    held = sorted({k for ks in by.values() for k in ks})
    parts = [f"{name} at samples {sample_ranges(ks)}" for name, ks in by.items()]
    text = ("the tolerance region's bounds hold the optimum: " + "; ".join(parts)) if parts else (
        "the plan solved again inside the tolerance region; no bound is active")
    return Note(NoteKind.TOLERANCE_HELD, text, tuple(held), {"by": by})


def _whole_path(sol: Solution, run: Run, outside: np.ndarray) -> np.ndarray:
    """Priorities or direct minimisation: the whole-path NLP with the region's bounds."""
    planner, branch, nlp = sol.planner, sol.need_branch(), sol.need_nlp()
    pr = planner.problem
    N = len(nlp.Q)
    around: set[int] = set()
    for k in outside.tolist():
        around.update(range(max(1 if pr.q_start is not None else 0, k - GROW), min(N, k + GROW + 1)))
    free = set(branch.free.tolist()) | (around if pr.options.method == "stationarity" else set())
    whole = planner.whole_path_nlp(N, pr.options.method, run.settings.verbose, region=True)
    out: NLPSolution = solve_levels(planner, whole, whole.pack(nlp.Q), branch, None,
                                    np.array(sorted(free), dtype=int))
    if not out.success or planner.task_error(out.Q).max() > tolerances.TASK:
        raise PlanningError(f"the whole-path NLP with the tolerance region's bounds failed ({out.status})")
    return out.Q
