"""Step `branch`: the joint path's branch, by continuation along the path or by the global
branch search (`redundancy.search: global`).

From a given start its branch is followed. From the optima at s_0 (best first) the
plan takes the best optimum whose branch reaches the path's end. Where the global
optimum's branch leaves the reachable set (within the limits), the next best is
tried. Where it ends in a fold (a sample whose top-level rows the per-sample
optimiser meets only on another branch, beyond max_step), the next optima's
branches are followed up to the first that reaches the end regularly
(`FOLDED_BRANCHES` in all at most), and the plan takes the branch of least
criterion summed over the samples (a folded branch's sum with its jump made, which
the NLP then spreads), in the unbound problem's scales. Inside a tolerance region the
best optima at s_0 lie close together, and the branches of the first `FOLDED_BRANCHES` are
all followed and weighed so. A note says which. The
problem is then rebound to the chosen start: scales and targets refer to it.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import UnreachablePathError
from planner.planning.clear_starts import ClearStart
from planner.planning.planner import Planner, Progress
from planner.planning.state import Branch, Run, Solution, Stepped
from planner.solve.constraints import tolerance_of
from planner.solve.globalsearch import global_continuation
from planner.solve.initial import Candidate
from planner.solve.windows import step_windows

FOLDED_BRANCHES = 3  # branches followed, the global optimum's first, where it ends in a fold


class Followed(NamedTuple):
    """One candidate's branch: its planner (rebound to it), the branch, its notes, its time."""

    candidate: Candidate
    planner: Planner
    branch: Branch
    notes: tuple[Note, ...]
    seconds: float


def follow(planner: Planner, q_first: np.ndarray, progress: Progress | None) -> tuple[Branch, tuple[Note, ...]]:
    """The branch from q_first (the global search's under `search: global`) and its notes."""
    pr = planner.problem
    N = pr.samples.N
    notes: list[Note] = []
    if pr.options.search == "global":
        cont = global_continuation(planner.solver, progress=progress)
        notes.append(Note(NoteKind.GLOBAL_SEARCH,
                          "global branch search by dynamic programming over the self-motion manifold"))
    else:
        cb = (lambda k: progress("continuation", k + 1, N)) if progress else None
        cont = planner.continuation(q_first, progress=cb)
    if cont.optimiser_samples:
        notes.append(Note(NoteKind.BRANCH_SWITCH,
                          f"{len(cont.optimiser_samples)} sample(s) left the Newton branch (fold or limit) and "
                          f"were solved by per-sample optimisation: {sample_ranges(cont.optimiser_samples)}",
                          tuple(cont.optimiser_samples), {"count": len(cont.optimiser_samples)}))
    return Branch(cont, step_windows(cont.Q, pr.options.max_step)), tuple(notes)


def branch(sol: Solution, run: Run) -> Stepped:
    pr = sol.problem
    if pr.q_start is not None:
        t0 = time.perf_counter()
        followed, notes = follow(sol.planner, pr.q_start, run.progress)
        sol.times.continuation = time.perf_counter() - t0
        return Stepped(dataclasses.replace(sol, branch=followed), notes)
    reached, ended = _reached(sol, run.progress)
    sums = [sol.origin.top_sum(f.branch.cont.Q) for f in reached]
    i = int(np.argmin(sums)) if len(reached) > 1 else 0
    chosen = reached[i]
    sol.times.initial += sum(f.seconds for f in reached) - chosen.seconds
    sol.times.continuation = chosen.seconds
    note = _start_note(sol.candidates[0], chosen.candidate, ended, sums, i)
    if sol.cleared is not None:
        note = _cleared(note, sol.cleared, chosen.candidate)
    return Stepped(dataclasses.replace(sol, planner=chosen.planner, branch=chosen.branch), (note, *chosen.notes))


class Ended(NamedTuple):
    """How the global optimum's branch ended: "fold" or "unreachable", at a sample and time."""

    how: str
    sample: int
    time: float
    text: str


def _reached(sol: Solution, progress: Progress | None) -> tuple[list[Followed], Ended | None]:
    """The candidates' branches that reach the path's end, as the fold rule follows them, and
    how the global optimum's branch ended (None where it reached the end regularly)."""
    pr = sol.problem
    first_error: UnreachablePathError | None = None
    reached: list[Followed] = []
    ended: Ended | None = None
    one_branch = pr.options.search == "global"  # the branch does not follow the start
    weigh = tolerance_of(sol.planner.constraints) is not None and not one_branch  # the region's optima: by their sums
    for cand in sol.candidates:
        planner = sol.origin.rebound(cand.q)  # scales and targets refer to the initial configuration
        t0 = time.perf_counter()
        try:
            followed, notes = follow(planner, cand.q, progress)
        except UnreachablePathError as exc:
            first_error = first_error or exc
            k, t = int(exc.sample or 0), float(exc.time or 0.0)
            ended = ended or Ended("unreachable", k, t, f"leaves the reachable set at sample {exc.sample} "
                                   f"(t = {exc.time or 0:.6g} s)")
            sol.times.initial += time.perf_counter() - t0  # choosing the start
            continue
        reached.append(Followed(cand, planner, followed, notes, time.perf_counter() - t0))
        folded = bool(followed.fallback) and not one_branch
        if folded and len(reached) == 1:
            k = followed.fold(pr.options.max_step)
            ended = ended or Ended("fold", k, float(pr.samples.t[k]), (
                f"ends in a fold at sample {k} (t = {pr.samples.t[k]:.6g} s): the per-sample optimum lies on "
                "another branch there, or the criterion has no strict minimum on the self-motion manifold"))
        if (not folded and not weigh) or len(reached) == FOLDED_BRANCHES:
            break  # the first branch that reaches the end regularly, or enough followed
    if not reached:
        assert first_error is not None
        raise first_error
    return reached, ended


def _start_note(best: Candidate, cand: Candidate, ended: Ended | None, sums: list[float], i: int) -> Note:
    text = "initial configuration: global optimum at s_0 over the self-motion manifold"
    if cand is not best:
        text = (f"initial configuration: the optimum at s_0 of objective {cand.value:.6g}; the branch of the "
                f"global optimum ({best.value:.6g}) "
                f"{ended.text if ended else 'has the larger criterion summed over the samples'}")
    elif ended:
        text += f"; its branch {ended.text}"
    data: dict[str, object] = {"value": cand.value, "global_value": best.value, "branches": len(sums),
                               "sums": sums}
    if ended is not None:
        data.update({"ended": ended.how, "ended_sample": ended.sample, "ended_time": ended.time})
    if len(sums) > 1:
        others = min(x for j, x in enumerate(sums) if j != i)
        text += (f"; of the {len(sums)} branches that reach the path's end, this one has the least criterion "
                 f"summed over the samples ({sums[i]:.6g}; next {others:.6g})")
    return Note(NoteKind.INITIAL_OPTIMAL, text, (), data)


def _cleared(note: Note, cleared: ClearStart, cand: Candidate) -> Note:
    """The start note where the global optimum at s_0 does not keep the margin."""
    link, other = cleared.pair.split("|")
    how = (f"penetrates {other} with {link} by {-cleared.clearance:.3g} m" if cleared.clearance < 0
           else f"comes within {cleared.clearance:.3g} m of {other} with {link}")
    rise = cand.value - cleared.global_value
    text = (f"initial configuration: the global optimum at s_0 {how}; the start is the best configuration "
            f"keeping environment.margin (objective {cand.value:.6g} against {cleared.global_value:.6g})")
    if cleared.sampled:
        text += f", found among {cleared.sampled} configurations sampled on the self-motion manifold"
    head = "over the self-motion manifold"
    rest = note.text.split(head, 1)[1] if head in note.text else ""
    data = {**note.data, "penetrated": cleared.pair, "global_clearance": cleared.clearance, "cost": rise,
            "sampled": cleared.sampled}
    return Note(NoteKind.INITIAL_OPTIMAL, text + rest, note.samples, data)
