"""Step `compare`: a costly detour, or a blocked branch, weighed against the global branch search.

A local plan (one free direction) whose branch the obstacle pass could not keep clear is
planned by the global branch search, whose nodes keep the margin (`_blocked`).

A local plan that keeps clear at a cost (an `obstacle_detour` note: one free
direction, the summed criterion more than `DETOUR_HINT` above the obstacle-free
plan's) under `redundancy.search: local` is compared with the global branch
search's plan of the same task (from the same start where the task gives one): the
local plan follows the obstacle along the branch it starts on, while a cheaper way
around may leave that branch before the obstacle. The plan of least top-level
criterion summed over the samples, in the problem's scales, is the plan (a tie,
within `tolerances.SAME_OPTIMUM_RTOL`, keeps the local one); the time spent on the
other is `times.compared`. The decision is the note's data, not its existence.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.errors import ClearanceError, PlanningError
from planner.planning.obstacles import DETOUR_HINT
from planner.planning.state import Run, Solution, Stepped


def compare(sol: Solution, run: Run) -> Stepped:
    blocked = _blocked(sol, run)
    if blocked is not None:
        return blocked
    detours = [n for n in sol.notes if n.kind is NoteKind.OBSTACLE_DETOUR and n.data["rise"] > DETOUR_HINT]
    if not detours or sol.origin.problem.options.search != "local":
        return Stepped(sol)
    note, local = detours[0], sol.need_result()
    t0 = time.perf_counter()
    try:
        other = run.plan(sol.origin.global_planner, run.settings, run.progress)
    except PlanningError as exc:
        local.times.compared += time.perf_counter() - t0
        return Stepped(_revised(sol, note, f"{note.text}; the global branch search found no plan: {exc}",
                                {"global": None, "taken": "local", "reason": str(exc)}))
    spent = time.perf_counter() - t0
    cost_local, cost_global = (sol.origin.top_sum(r.Q) for r in (local, other))
    data = {"local": cost_local, "global": cost_global}
    if cost_global >= cost_local * (1 - tolerances.SAME_OPTIMUM_RTOL):  # a tie keeps the local plan
        local.times.compared += spent
        return Stepped(_revised(sol, note, (f"{note.text}; the global branch search's plan is not cheaper (criterion "
                                            f"summed over the samples {cost_global:.6g} against {cost_local:.6g})"),
                                {**data, "taken": "local"}))
    other.times.compared += local.times.total
    taken = Note(NoteKind.OBSTACLE_DETOUR, (
        f"the local plan: {note.text}; the global branch search's plan "
        f"(this one) sums {cost_global:.6g} against the local plan's {cost_local:.6g}, "
        f"{100 * (1 - cost_global / cost_local):.3g} % less"), (), {**note.data, **data, "taken": "global"})
    return Stepped(dataclasses.replace(sol, result=other, notes=tuple(other.notes)), (taken,))


def _revised(sol: Solution, note: Note, text: str, data: dict[str, object]) -> Solution:
    """`sol` with `note` replaced, in place, by one of the given text and more data."""
    notes = tuple(Note(n.kind, text, n.samples, {**n.data, **data}) if n is note else n for n in sol.notes)
    return dataclasses.replace(sol, notes=notes)


def _blocked(sol: Solution, run: Run) -> Stepped | None:
    """One free direction, `search: local`: a local plan that the obstacle pass could not keep
    clear (its branch blocked) is planned by the global branch search, whose nodes keep the
    margin; its plan is taken where it keeps the margin (else step `verify` reports the local
    plan's obstacle). None where the local plan keeps the margin or this does not apply."""
    pr, local = sol.origin.problem, sol.need_result()
    if pr.scene is None or pr.r != 1 or pr.options.search != "local":
        return None
    c = pr.scene.clearance(local.Q)
    k = int(np.argmin(c.distance))
    if c.distance[k] >= pr.margin - tolerances.TASK:
        return None
    data = {"clearance": float(c.distance[k]), "pair": c.pair[k], "sample": k}
    t0 = time.perf_counter()
    try:
        other = run.plan(sol.origin.global_planner, run.settings, run.progress)
    except PlanningError as exc:
        local.times.compared += time.perf_counter() - t0
        searched = {} if isinstance(exc, ClearanceError) else {"evidence": str(exc)}  # the search's own finding
        note = Note(NoteKind.BRANCH_BLOCKED, f"the start's branch comes to {c.distance[k]:.3g} m ({c.pair[k]}) at "
                    f"sample {k}, and the global branch search found no plan either: {exc}", (k,),
                    {**data, "taken": "local", "reason": str(exc), **searched})
        return Stepped(sol, (note,))
    other.times.compared += local.times.total
    note = Note(NoteKind.BRANCH_BLOCKED, f"the start's branch comes to {c.distance[k]:.3g} m ({c.pair[k]}) at sample "
                f"{k}, closer than environment.margin; this plan is the global branch search's, whose nodes keep it",
                (k,), {**data, "taken": "global"})
    return Stepped(dataclasses.replace(sol, result=other, notes=tuple(other.notes)), (note,))
