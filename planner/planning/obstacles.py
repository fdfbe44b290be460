"""Step `obstacles`: clearance constraints for the samples a plan brings too close to an
obstacle or to the robot itself.

The first of these strategies that applies and succeeds repairs the plan:
- one level, stationarity, a free direction: the continuation follows the active
  constraint (`planner.planning.follow`);
- one level otherwise, or where a stretch cannot be followed: the window NLP with
  the clearance constraint (`planner.planning.obstacle_nlps.window`);
- priorities or direct minimisation: the whole-path NLP with it (`whole_path`).
Where a constraint is active the stationarity holds with respect to the obstacle.
The held samples are then solved on the exact distance (step `exact`), and the exact
clearance is checked at the end (step `verify`). With one free direction,
where keeping clear raises the top criterion summed over the samples by more than
`DETOUR_HINT` over the obstacle-free plan, a note says so (step `compare` then
weighs the plan against the global branch search's).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.planning.avoidance import clearance_function, relaxed
from planner.planning.follow import follow, follows_constraint
from planner.planning.obstacle_nlps import branch_start_applies, whole_path, window
from planner.planning.obstacle_pass import ObstaclePass
from planner.planning.state import Run, Solution, Stepped
from planner.solve.transcription import CLEARANCE_NLP_BUDGET, OVER_BUDGET

DETOUR_HINT = 0.05  # relative rise of the summed criterion keeping clear may cost before the global search is tried


def obstacles(sol: Solution, run: Run) -> Stepped:
    ob = _pass(sol, run)
    if ob is None:
        return Stepped(sol)
    pr = ob.planner.problem
    one_level = pr.options.method == "stationarity" and len(pr.levels) == 1
    avoided = follow(ob) if follows_constraint(ob.planner) else None
    if avoided is None:
        avoided = window(ob) if one_level else whole_path(ob)
    if avoided is None:
        return Stepped(sol, tuple(Note(NoteKind.NLP_FAILED, f"the {which} NLP that keeps the margin stopped at its "
                                       f"{CLEARANCE_NLP_BUDGET:g} s budget", (),
                                       {"status": OVER_BUDGET, "nlp": which, "budget": CLEARANCE_NLP_BUDGET})
                                  for which in ob.stopped[:1]))
    notes: tuple[Note, ...] = (avoided.note, *_detour_note(sol, avoided.nlp.Q, avoided.branch.held_by_obstacle))
    return Stepped(dataclasses.replace(sol, nlp=avoided.nlp, branch=avoided.branch, free_nlp=sol.nlp), notes)


def _pass(sol: Solution, run: Run) -> ObstaclePass | None:
    """The obstacle pass of the plan, None where it keeps the margin (or has no clearance rows)."""
    planner, nlp = sol.planner, sol.need_nlp()
    pr = planner.problem
    scene = pr.scene
    if scene is None or not nlp.success:
        return None
    close = np.flatnonzero(scene.clearance(nlp.Q).distance < pr.margin)
    if not close.size:
        return None
    rows = None
    B = sol.need_branch().cont.Q
    if pr.robot.source is not None and branch_start_applies(sol.need_branch(), nlp, pr, close):
        # the NLPs start on the collision-free branch (`obstacle_nlps._branch_start`), each sample's
        # rows as low as they are there: the pairs near either
        rows = scene.cover_rows(np.vstack([nlp.Q, B]), pr.margin)
    elif pr.robot.source is not None:
        # the start is held: cover rows negative there are relaxed to their value at it
        rows = relaxed(planner, scene.cover_rows(nlp.Q, pr.margin), nlp.Q[:1])
    function = clearance_function(planner, rows)
    if function is None:
        return None
    if rows is not None:  # the cover is larger than the links: its rows decide what to solve again
        cover = np.asarray(function.map(len(nlp.Q))(nlp.Q.T)).min(axis=0, initial=np.inf)
        close = np.union1d(close, np.flatnonzero(cover < 0))
    return ObstaclePass(planner, sol.need_branch(), nlp, rows, function, close, run.settings, sol.times)


def _detour_note(sol: Solution, Q: np.ndarray, held: list[int]) -> tuple[Note, ...]:
    """One free direction, local search: where keeping clear of the obstacles raises the top
    criterion summed over the samples by more than DETOUR_HINT over the obstacle-free plan, a
    note says so; under `search: local` step `compare` then compares the plan with the global
    branch search's (`search: branch` keeps to the start's branch)."""
    planner, free_nlp = sol.planner, sol.need_nlp()
    pr = planner.problem
    if pr.r != 1 or pr.options.search == "global" or not held:
        return ()
    free = planner.top_sum(free_nlp.Q)
    rise = (planner.top_sum(Q) - free) / max(abs(free), tolerances.DIVISION_GUARD)
    if rise <= DETOUR_HINT:
        return ()
    hint = ("; redundancy.search: local or global compares it with the global branch search's plan"
            if pr.options.search == "branch" else "")
    return (Note(NoteKind.OBSTACLE_DETOUR, "keeping clear of the obstacles raises the criterion summed over the "
                 f"samples by {100 * rise:.3g} % over the obstacle-free plan{hint}", tuple(held),
                 {"rise": rise, "free": free}),)
