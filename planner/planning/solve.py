"""Step `solve`: the path after the continuation, by the first solve stage that applies.

- `square`: one level, and the continuation solved a square system at every sample
  (no fallback, no step above max_step): nothing to solve;
- `windows`: one level, stationarity: only the windows around joint steps above
  max_step and the limit-held samples (`WindowNLP`), over wider windows where a
  window cannot spread its jump;
- `whole-path`: the whole path, level by level (lexicographic priorities: level j
  optimised with every earlier level bounded by its optimum).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, StageTimes, sample_ranges
from planner.planning.planner import Planner, PlanSettings
from planner.planning.state import Branch, Run, Solution, Stepped
from planner.solve.transcription import NLPSolution, WholePathNLP
from planner.solve.windows import wider_windows

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Situation:
    """What the solve stages choose by: the planner, the branch, whether it meets the task."""

    planner: Planner
    branch: Branch
    meets_task: bool

    @property
    def stationarity(self) -> bool:
        return self.planner.problem.options.method == "stationarity"

    @property
    def one_level(self) -> bool:
        return len(self.planner.problem.levels) == 1

    @property
    def top_solved(self) -> bool:
        """The top level has no freedom left in the whole-path NLP and the continuation solved it:
        the system is square and every sample is a KKT point (no fallback, no step above max_step)."""
        form = self.planner.formulation
        return (self.meets_task and self.stationarity and not self.branch.fallback
                and form.m + form.n_hard_rows == form.n + form.n_lam)


@dataclass(frozen=True)
class StageOutcome:
    """A solve stage's solution, the branch as it leaves it (wider windows) and its notes."""

    nlp: NLPSolution
    branch: Branch
    notes: tuple[Note, ...] = ()


@dataclass(frozen=True)
class SolveStage:
    """One way of solving the path after the continuation; the first that applies runs."""

    name: str
    failure_name: str  # how a failure report names the NLP
    applies: Callable[[Situation], bool]
    run: Callable[[Situation, PlanSettings, StageTimes], StageOutcome]


SOLVE_STAGES: dict[str, SolveStage] = {}


def register_solve_stage(stage: SolveStage) -> None:
    SOLVE_STAGES[stage.name] = stage


def solve(sol: Solution, run: Run) -> Stepped:
    """The first applicable stage of `run.settings.stages`; its notes follow the windows' and the
    joint limits' notes."""
    planner, branch = sol.planner, sol.need_branch()
    e_cont = planner.task_error(branch.cont.Q)
    situation = Situation(planner, branch, bool(e_cont.max() <= tolerances.TASK))
    stage = next(SOLVE_STAGES[name] for name in run.settings.stages if SOLVE_STAGES[name].applies(situation))
    out = stage.run(situation, run.settings, sol.times)
    notes = [*_windows_note(out.branch), *_limits_note(out.branch), *out.notes]
    new = dataclasses.replace(sol, branch=out.branch, nlp=out.nlp, continuation_error=e_cont,
                              failure_name=stage.failure_name)
    return Stepped(new, tuple(notes))


def _windows_note(branch: Branch) -> tuple[Note, ...]:
    if not branch.windows:
        return ()
    return (Note(NoteKind.STEP_WINDOWS, f"joint steps above max_step at samples {sample_ranges(branch.windows)} "
                 "(square-root singularity or fold): the criterion is minimised there under the step bound",
                 tuple(branch.windows)),)


def _limits_note(branch: Branch) -> tuple[Note, ...]:
    limited = branch.cont.limited
    if not limited:
        return ()
    return (Note(NoteKind.LIMIT_HELD, f"joint limits hold the optimum at samples {sample_ranges(limited)}",
                 tuple(limited)),)


def _skip(s: Situation, settings: PlanSettings, times: StageTimes) -> StageOutcome:
    note = Note(NoteKind.NLP_SKIPPED, "whole-path NLP not solved: it is square and the continuation meets every "
                "constraint")
    return StageOutcome(s.planner.continuation_solution(s.branch.cont), s.branch, (note,))


def _solve_windows(s: Situation, settings: PlanSettings, times: StageTimes) -> StageOutcome:
    """The free samples alone (every other one is an isolated solution of its hard rows),
    over ever wider windows while a window cannot spread its jump (Ipopt: infeasible)."""
    planner, branch = s.planner, s.branch
    cont, first = branch.cont, branch.windows
    wider = wider_windows(cont.Q, planner.problem.options.max_step, first) if settings.widen_windows else iter(())
    notes: list[Note] = []
    while True:
        t0 = time.perf_counter()
        wnlp = planner.window_nlp(len(branch.free), settings.verbose)
        times.build += time.perf_counter() - t0
        t0 = time.perf_counter()
        nlp = wnlp.solve(cont.Q, branch.free, cont.sides)
        times.solve += time.perf_counter() - t0
        windows, how = next(wider, (None, ""))
        if nlp.success or not branch.windows or windows is None:
            break
        notes.append(Note(NoteKind.WINDOW_RETRY, f"window NLP ended with {nlp.status} over samples "
                          f"{sample_ranges(branch.windows)}; solved again over {how}",
                          tuple(branch.windows), {"status": nlp.status}))
        branch = dataclasses.replace(branch, windows=windows)
    if not nlp.success:
        branch = dataclasses.replace(branch, windows=first)  # the continuation is kept: its fallback is there
        log.warning("window NLP: %s", nlp.status)
    t0 = time.perf_counter()
    nlp = planner.with_integrals(nlp)
    times.solve += time.perf_counter() - t0
    return StageOutcome(nlp, branch, tuple(notes))


def _solve_whole_path(s: Situation, settings: PlanSettings, times: StageTimes) -> StageOutcome:
    planner, cont = s.planner, s.branch.cont
    form, method = planner.formulation, planner.problem.options.method
    t0 = time.perf_counter()
    nlp = planner.whole_path_nlp(len(cont.Q), method, settings.verbose)
    times.build = time.perf_counter() - t0
    x0 = nlp.pack(cont.Q, cont.Z[:, form.n : form.n + form.n_lam] if nlp.n_lam else None)
    t0 = time.perf_counter()
    # a solved top level is its own optimum: the lower levels start from it
    first = planner.continuation_solution(cont) if s.top_solved else None
    out = solve_levels(planner, nlp, x0, s.branch, first)
    times.solve = time.perf_counter() - t0
    return StageOutcome(out, s.branch)


def solve_levels(planner: Planner, nlp: WholePathNLP, x0: np.ndarray, branch: Branch,
                 first: NLPSolution | None, free: np.ndarray | None = None) -> NLPSolution:
    """Lexicographic priorities: level j optimised with every earlier level bounded by its
    optimum. `first`: the top level's solution when already known (only lower levels left);
    `free`: the fallback samples (default the branch's)."""
    free = branch.free if free is None else free
    options = planner.problem.options
    n_lv, slack, method = nlp.n_levels, options.slack, options.method
    bounds = np.full(n_lv, np.inf)
    # stationarity: the top level is a constraint (plus its criterion on fallback samples),
    # solved first with no level in the cost; minimize: level 1 is the first cost
    order: list[int | None] = [None, *range(1, n_lv)] if method == "stationarity" else list(range(n_lv))
    sol = first
    if first is not None:
        order = order[1:]
        bounds[0] = _level_bound(first.integrals[0], slack)
        x0 = nlp.pack(first.Q, first.Lam if nlp.n_lam else None)
    for j in order:
        c = np.zeros(n_lv)
        if j is not None:
            c[j] = 1.0
        sol = nlp.solve(x0, free, c, bounds, branch.cont.sides)
        if not sol.success:
            log.warning("level %s: %s", 1 if j is None else j + 1, sol.status)
        jj = 0 if j is None else j
        bounds[jj] = _level_bound(sol.integrals[jj], slack)
        x0 = nlp.pack(sol.Q, sol.Lam if nlp.n_lam else None, sol.Slack)
    assert sol is not None
    return sol


def _level_bound(best: float, slack: float) -> float:
    """How far a lower level may push an optimised level's integral up (relative slack)."""
    return best + slack * max(abs(best), tolerances.LEVEL_BOUND_FLOOR)


register_solve_stage(SolveStage("square", "whole-path", lambda s: s.top_solved and s.one_level, _skip))
register_solve_stage(SolveStage(
    "windows", "window", lambda s: s.stationarity and s.one_level and bool(len(s.branch.free)) and s.meets_task,
    _solve_windows))
register_solve_stage(SolveStage("whole-path", "whole-path", lambda s: True, _solve_whole_path))
