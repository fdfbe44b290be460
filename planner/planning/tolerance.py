"""Step `tolerance`: the plan kept inside the path's tolerance region.

The continuation optimises the top criterion over the exact rows alone; where its
optimum stays inside the region no bound is active and the plan stands. From the first
sample it leaves the region on, every sample is solved again with the region's bounds
(`planner.solve.active_set`): warm-started from the previous sample, Newton on the KKT
system with the active bounds held, the active set settled by the multipliers' signs
(a bound pushing the wrong way is released) and by feasibility; where that fails (a
joint limit, a fold, the step bound) the per-sample optimiser with the bounds, its
point then polished the same way. Priorities and direct minimisation: the whole-path
NLP with the bounds at every sample, the samples near those outside the region giving
their top-level optimality rows up. The samples where a bound holds the optimum are
named in a `tolerance_held` note, with the bounds.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import PlanningError
from planner.planning.obstacle_pass import GROW
from planner.planning.planner import Planner
from planner.planning.solve import solve_levels
from planner.planning.state import Run, Solution, Stepped
from planner.solve.active_set import ActiveSetSolver, BoundedPoint
from planner.solve.constraints import ToleranceBounds, tolerance_of
from planner.solve.initial import Candidate, StartSearch
from planner.solve.transcription import NLPSolution

log = logging.getLogger(__name__)


def tolerance(sol: Solution, run: Run) -> Stepped:
    planner = sol.planner
    bounds = tolerance_of(planner.constraints)
    if bounds is None:
        return Stepped(sol)
    nlp = sol.need_nlp()
    outside = np.flatnonzero(bounds.values(nlp.Q).min(axis=1, initial=np.inf) < -tolerances.IN_REGION)
    if not outside.size:
        return Stepped(sol)
    pr = planner.problem
    if outside[0] == 0 and pr.q_start is not None:
        raise PlanningError("the given start lies outside the path's tolerance region", sample=0,
                            time=float(pr.samples.t[0]))
    t0 = time.perf_counter()
    one_level = pr.options.method == "stationarity" and len(pr.levels) == 1
    Q = follow_bounds(planner, bounds, nlp.Q, int(outside[0])) if one_level else _whole_path(sol, run, outside)
    sol.times.solve += time.perf_counter() - t0
    held = bounds.active(Q, np.arange(len(Q)))
    new = dataclasses.replace(planner.with_integrals(nlp, Q), success=True) if one_level else planner.with_integrals(
        nlp, Q)
    branch = dataclasses.replace(sol.need_branch(), held_by_tolerance=held.tolist())
    return Stepped(dataclasses.replace(sol, nlp=new, branch=branch), (held_note(bounds, Q, held),))


def region_starts(planner: Planner, search: StartSearch, *, seed: int = 0) -> StartSearch:
    """`initial: optimal` inside the tolerance region: the search's optima that lie inside it,
    and the per-sample optimiser's optimum with the region's bounds (Ipopt) from each one that
    does not and from `initial.starts` random starts, best first."""
    pr = planner.problem
    bounds = tolerance_of(planner.constraints)
    assert bounds is not None
    opt, p0 = planner.solver.optimiser, pr.params[0]

    def inside(q: np.ndarray) -> bool:
        return bool(bounds.values(q[None], p0[None]).min(initial=np.inf) >= -tolerances.IN_REGION)

    found = [c for c in search.candidates if inside(c.q)]
    lo, hi = pr.robot.bounds.start_box()
    seeds = [c.q for c in search.candidates if not inside(c.q)]
    seeds += list(np.random.default_rng(seed).uniform(lo, hi, size=(pr.options.starts, pr.n)))
    for x in seeds:
        q, ok = opt.optimise(opt.onto_path(x, p0), p0, x, 0.0)
        e_pos, e_rot = pr.task_errors(q[None], slice(0, 1))
        if ok and max(e_pos[0], e_rot[0]) <= tolerances.START_ON_PATH and inside(q):
            found.append(Candidate(q, opt.objective(q, p0)))
    if not found:
        raise PlanningError("no configuration at the path's first point inside its tolerance region was found "
                            f"({len(seeds)} starts); widen path.tolerance or give initial.angles", sample=0,
                            time=float(pr.samples.t[0]))
    kept: list[Candidate] = []
    for c in sorted(found, key=lambda c: c.value):
        if all(np.abs(c.q - o.q).max() > tolerances.POLISH_DISTANCE for o in kept):
            kept.append(c)
    return search._replace(candidates=tuple(kept), polished_by_ipopt=search.polished_by_ipopt + len(seeds))


def held_note(bounds: ToleranceBounds, Q: np.ndarray, held: np.ndarray) -> Note:
    """The `tolerance_held` note: the samples each bound holds."""
    names = bounds.held(Q)
    by: dict[str, list[int]] = {}
    for k in held.tolist():
        for name in names[k].split("|"):
            by.setdefault(name, []).append(k)
    parts = [f"{name} at samples {sample_ranges(ks)}" for name, ks in by.items()]
    text = ("the tolerance region's bounds hold the optimum: " + "; ".join(parts)) if parts else (
        "the plan solved again inside the tolerance region; no bound is active")
    return Note(NoteKind.TOLERANCE_HELD, text, tuple(held.tolist()), {"by": {k: v for k, v in by.items()}})


def follow_bounds(planner: Planner, bounds: ToleranceBounds, Q: np.ndarray, first: int) -> np.ndarray:
    """The plan Q from sample `first` on, every sample the top level's optimum inside the
    region, warm-started from the previous one (module docstring)."""
    pr, solver = planner.problem, planner.solver
    P = pr.params
    aset = ActiveSetSolver(solver.kkt, bounds.sample_rows())
    out = Q.copy()
    start = max(first - 1, 0)
    q = out[start] if first > 0 else _into_region(planner, out[0], 0, out[0])
    out[start] = q
    active = aset.values(q, P[start]) < tolerances.TOLERANCE_ACTIVE
    z, nu = aset.multipliers(q, P[start], active)
    z_before = z
    for j in range(start + 1 if first > 0 else 1, len(Q)):
        guess = 2 * z - z_before if j > start + 1 else z
        point = aset.solve(guess, nu, P[j], out[j - 1], active)
        if not _accepted(planner, point, out[j - 1]):
            point = _by_optimiser(planner, aset, guess[: pr.n], j, out[j - 1])
        z_before, z, nu, active = z, point.z, point.nu, point.active
        out[j] = z[: pr.n]
    return out


def _accepted(planner: Planner, point: BoundedPoint, q_prev: np.ndarray) -> bool:
    pr = planner.problem
    q = point.z[: pr.n]
    step = np.abs(q - q_prev).max()
    return (point.ok and bool(planner.joint_limits.bounds.contains(q))
            and step <= pr.options.max_step * (1 + tolerances.STEP_RTOL))


def _by_optimiser(planner: Planner, aset: ActiveSetSolver, q0: np.ndarray, j: int,
                  q_prev: np.ndarray) -> BoundedPoint:
    """Sample j's per-sample optimum inside the region, polished by the active-set Newton
    where no joint limit holds it (its multipliers then least squares)."""
    p = planner.problem.params[j]
    q = _into_region(planner, q0, j, q_prev)
    active = aset.values(q, p) < tolerances.TOLERANCE_ACTIVE * 1e2
    z, nu = aset.multipliers(q, p, active)
    if planner.joint_limits.bounds.side(q[None]).any():
        return BoundedPoint(z, nu, active, True)
    point = aset.solve(z, nu, p, q_prev, active)
    polished = point.ok and np.abs(point.z[: len(q)] - q).max() < tolerances.POLISH_DISTANCE
    return point if polished and bool(planner.joint_limits.bounds.contains(point.z[: len(q)])) else \
        BoundedPoint(z, nu, active, True)


def _into_region(planner: Planner, q0: np.ndarray, j: int, q_prev: np.ndarray) -> np.ndarray:
    """Sample j's per-sample optimum with the region's bounds, from q0."""
    pr = planner.problem
    opt = planner.solver.optimiser
    p = pr.params[j]
    q, ok = opt.optimise(opt.onto_path(q0, p), p, q_prev, 0.0)
    if not ok:
        raise PlanningError("no configuration inside the tolerance region meets the path here (the per-sample "
                            "optimiser failed)", sample=j, time=float(pr.samples.t[j]))
    return q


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
