"""Plan a problem: start, branch, NLP, diagnostics (design.md §6).

A `Planner` owns everything built for one problem: its formulation (the
per-sample symbolic functions and their numeric twins), the per-sample solver,
the Newton sweep and the NLPs, so planning the same problem again costs only
evaluations. `Planner.plan` chains the stages:

1. start: the given initial configuration, or the top criterion's global
   optimum at s_0 (`initial: optimal`; the problem's scales and targets are then
   rebound to it, which is a planner of its own, kept for the next plan);
2. branch: continuation along the path, or the global branch search;
3. solve: nothing when the continuation solved a square system; with one level
   only the windows around joint steps above max_step (`WindowNLP`, widened
   where it cannot spread a jump); otherwise the whole path, level by level;
4. diagnose (`planner.diagnostics`).

It raises a `PlanningError` subclass when no plan exists and never returns a plan
that silently violates a constraint.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.diagnostics import (
    Note,
    NoteKind,
    PlanResult,
    Solved,
    StageTimes,
    check_start_clearance,
    checked_clearance,
    cyclic_error,
    diagnose,
    repeated,
    sample_ranges,
)
from planner.errors import (
    ClearanceError,
    InputError,
    PlanningError,
    SolverError,
    StepBoundError,
    UnknownNameError,
    UnreachablePathError,
)
from planner.model.collision import CoverRows
from planner.model.spheres import CLEARANCE_SOFTNESS, smooth_min
from planner.numerics.codegen import NumpyFunction, compiled
from planner.solve.clearance import follow_clearance
from planner.solve.continuation import ContinuationResult, continuation
from planner.solve.formulation import Formulation
from planner.solve.globalsearch import dynamic_programming, global_continuation, node_costs, sweep_manifold
from planner.solve.initial import START_SEARCHES, Candidate, StartSearch
from planner.solve.newton import NewtonSweep
from planner.solve.sample import SampleSolver
from planner.solve.transcription import NLPSolution, WholePathNLP, WindowNLP, build_nlp, build_window_nlp
from planner.solve.windows import joint_steps, step_windows, wider_windows
from planner.task.problem import Problem

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]


class SweepKey(NamedTuple):
    pass


class WindowKey(NamedTuple):
    samples: int
    verbose: bool


class WholePathKey(NamedTuple):
    samples: int
    method: str
    verbose: bool


@dataclass(frozen=True)
class PlanSettings:
    """How `Planner.plan` runs (not what it plans: that is the problem)."""

    verbose: bool = False  # solver output
    widen_windows: bool = True  # a window NLP that cannot spread a jump is solved again over wider windows
    stages: tuple[str, ...] = ("square", "windows", "whole-path")  # solve stages tried in order

    def __post_init__(self) -> None:
        for name in self.stages:
            if name not in SOLVE_STAGES:
                raise UnknownNameError("solve stage", name, list(SOLVE_STAGES), field="stages")
        if "whole-path" not in self.stages:
            raise InputError("the whole-path stage must be among the stages (it always applies)", field="stages")


FOLDED_BRANCHES = 3  # branches followed, the global optimum's first, where it ends in a fold
DETOUR_HINT = 0.05  # relative rise of the summed criterion keeping clear may cost before the global search is tried


@dataclass
class _Branch:
    """The continuation and what the solve stage adds to it."""

    cont: ContinuationResult
    windows: list[int]
    notes: list[Note] = field(default_factory=list)
    window_note_at: int = 0
    held_by_obstacle: list[int] = field(default_factory=list)  # samples a clearance constraint holds

    @property
    def fallback(self) -> list[int]:
        return sorted(set(self.cont.unmet) | set(self.windows))

    def fold(self, max_step: float) -> int:
        """The first sample the branch does not reach regularly: its rows unmet, or a step above
        max_step (the per-sample optimum on another branch); -1 where there is none."""
        jumps = np.flatnonzero(joint_steps(self.cont.Q) > max_step) + 1
        return min(self.cont.unmet[:1] + jumps[:1].tolist(), default=-1)

    @property
    def free(self) -> np.ndarray:
        """The samples a window NLP re-solves: fallback ones and, where a joint limit holds the
        optimum (stationarity holds with respect to the bound), limit-held ones."""
        return np.array(sorted(set(self.fallback) | set(self.cont.limited)), dtype=int)


class Planner:
    """Plans one problem; owns every object built for it."""

    def __init__(self, problem: Problem, formulation: Formulation | None = None) -> None:
        """`formulation`: the functions of the same problem under other coefficients, to share."""
        self.problem = problem
        self.formulation = formulation.rebound(problem) if formulation is not None else Formulation(problem)
        self._rebound: dict[bytes, Planner] = {}
        self._cycle: Planner | None = None  # the first run of a repeated path

    @cached_property
    def solver(self) -> SampleSolver:
        return SampleSolver(self.formulation)

    @property
    def sweep(self) -> NewtonSweep:
        form = self.formulation
        return form.built(SweepKey(), lambda: NewtonSweep(form))

    def continuation(self, q_first: np.ndarray, *, progress: Callable[[int], None] | None = None,
                     sweeps: bool = True) -> ContinuationResult:
        return continuation(self.solver, self.sweep, q_first, progress=progress, sweeps=sweeps)

    def initial_search(self, *, starts: int | None = None, seed: int = 0) -> StartSearch:
        """`initial: optimal`'s multi-start search at s_0 (`planner.solve.initial`)."""
        search = START_SEARCHES[self.problem.options.start_search]
        return search(self.solver, starts=starts or self.problem.options.starts, seed=seed)

    def initial_optimum(self, *, starts: int | None = None, seed: int = 0) -> np.ndarray:
        """The top criterion's best optimum at s_0 (model coordinates)."""
        return self.initial_search(starts=starts, seed=seed).q

    def rebound(self, q0: np.ndarray) -> Planner:
        """The planner of this problem with scales and targets referred to q0 (kept for the next
        plan). It shares every function and solver built here: the coefficients are parameters;
        only a criterion whose expression follows the start (a posture without a reference)
        needs functions of its own."""
        key = np.asarray(q0, dtype=float).tobytes()
        if key not in self._rebound:
            problem = self.problem.rebound(q0)
            shared = None if self.problem.structure_follows_start else self.formulation
            self._rebound[key] = Planner(problem, shared)
        return self._rebound[key]

    def plan(self, settings: PlanSettings | None = None, *, progress: Progress | None = None) -> PlanResult:
        settings = settings or PlanSettings()
        check_start_clearance(self.problem)
        if self.problem.options.repeat > 1:
            return self._plan_repeated(settings, progress)
        times = StageTimes()
        if self.problem.q_start is not None:
            result = self._plan_from(self.problem.q_start, settings, times, [], progress)
        else:
            t0 = time.perf_counter()
            search = self.initial_search()
            if self.problem.scene is not None:
                search = ObstacleAvoider(self).clear_search(search)
            times.initial = time.perf_counter() - t0
            result = self._plan_from_optimum(search, settings, times, progress)
        return checked_clearance(self._against_global(result, settings, progress))

    def _against_global(self, local: PlanResult, settings: PlanSettings, progress: Progress | None) -> PlanResult:
        """A local plan that keeps clear at a cost (an OBSTACLE_DETOUR note: one free direction,
        the summed criterion more than DETOUR_HINT above the obstacle-free plan's) is compared
        with the global branch search's plan of the same task (from the same start where the task
        gives one; design.md §6): the local plan follows the obstacle along the branch it starts
        on, while a cheaper way around may leave that branch before the obstacle. The plan of
        least top-level criterion summed over the samples, in this problem's scales, is returned;
        the time spent on the other is `times.compared`."""
        detours = local.notes_of(NoteKind.OBSTACLE_DETOUR)
        if not detours or self.problem.options.search != "local":
            return local
        note = detours[0]
        t0 = time.perf_counter()
        try:
            other = self._global_planner.plan(settings, progress=progress)
        except PlanningError as exc:
            local.times.compared += time.perf_counter() - t0
            _replace_note(local, note, f"{note.text}; the global branch search found no plan: {exc}", {"global": None})
            return local
        spent = time.perf_counter() - t0
        cost_local, cost_global = (float(np.sum(self.formulation.top_costs(r.Q, self.problem.params)))
                                   for r in (local, other))
        data = {"local": cost_local, "global": cost_global}
        if cost_global >= cost_local * (1 - tolerances.SAME_OPTIMUM_RTOL):  # a tie keeps the local plan
            local.times.compared += spent
            _replace_note(local, note, (f"{note.text}; the global branch search's plan is not cheaper (criterion "
                                        f"summed over the samples {cost_global:.6g} against {cost_local:.6g})"), data)
            return local
        other.times.compared += local.times.total
        other.notes.append(Note(NoteKind.OBSTACLE_DETOUR, (
            f"the local plan: {note.text}; the global branch search's plan "
            f"(this one) sums {cost_global:.6g} against the local plan's {cost_local:.6g}, "
            f"{100 * (1 - cost_global / cost_local):.3g} % less"), (), {**note.data, **data}))
        return other

    @cached_property
    def _global_planner(self) -> Planner:
        """This problem under `redundancy.search: global`, sharing its functions."""
        options = dataclasses.replace(self.problem.options, search="global")
        return Planner(dataclasses.replace(self.problem, options=options), self.formulation)

    def _plan_from_optimum(self, search: StartSearch, settings: PlanSettings, times: StageTimes,
                           progress: Progress | None) -> PlanResult:
        """The plan from the best optimum at s_0 whose branch reaches the path's end. Where the
        global optimum's branch leaves the reachable set (within the limits), the next best is
        tried. Where it ends in a fold (a sample whose top-level rows the per-sample optimiser
        meets only on another branch, beyond max_step), the next optima's branches are followed
        up to the first that reaches the end regularly (FOLDED_BRANCHES in all at most), and the
        plan takes the branch of least criterion summed over the samples (a folded branch's sum
        with its jump made, which the NLP then spreads), in the unbound problem's scales: the
        optimum at s_0 no longer settles which start is best. A note says which."""
        best = search.candidates[0]
        first_error: UnreachablePathError | None = None
        reached: list[tuple[Candidate, Planner, _Branch, float]] = []
        ended = ""  # how the global optimum's branch ended
        one_branch = self.problem.options.search == "global"  # the branch does not follow the start
        max_step = self.problem.options.max_step
        for cand in search.candidates:
            planner = self.rebound(cand.q)  # scales and targets refer to the initial configuration
            t0 = time.perf_counter()
            try:
                branch = planner._branch(cand.q, [Note(NoteKind.INITIAL_OPTIMAL, "")], progress)
            except UnreachablePathError as exc:
                first_error = first_error or exc
                ended = ended or f"leaves the reachable set at sample {exc.sample} (t = {exc.time or 0:.6g} s)"
                times.initial += time.perf_counter() - t0  # choosing the start
                continue
            reached.append((cand, planner, branch, time.perf_counter() - t0))
            folded = bool(branch.fallback) and not one_branch
            if folded and len(reached) == 1:
                k = branch.fold(max_step)
                ended = ended or (f"ends in a fold at sample {k} (t = {self.problem.samples.t[k]:.6g} s): the "
                                  "per-sample optimum lies on another branch there, or the criterion has no "
                                  "strict minimum on the self-motion manifold")
            if not folded or len(reached) == FOLDED_BRANCHES:
                break  # the first branch that reaches the end regularly, or enough followed
        if not reached:
            assert first_error is not None
            raise first_error
        sums = [float(np.sum(self.formulation.top_costs(b.cont.Q, self.problem.params))) for _, _, b, _ in reached]
        i = int(np.argmin(sums)) if len(reached) > 1 else 0
        cand, planner, branch, spent = reached[i]
        times.initial += sum(r[3] for r in reached) - spent
        times.continuation = spent
        text = "initial configuration: global optimum at s_0 over the self-motion manifold"
        if cand is not best:
            text = (f"initial configuration: the optimum at s_0 of objective {cand.value:.6g}; the branch of the "
                    f"global optimum ({best.value:.6g}) {ended}")
        elif ended:
            text += f"; its branch {ended}"
        if len(reached) > 1:
            others = min(x for j, x in enumerate(sums) if j != i)
            text += (f"; of the {len(reached)} branches that reach the path's end, this one has the least criterion "
                     f"summed over the samples ({sums[i]:.6g}; next {others:.6g})")
        branch.notes[0] = Note(NoteKind.INITIAL_OPTIMAL, text, (), {"value": cand.value, "global_value": best.value})
        return planner._plan_branch(branch, settings, times)

    def _plan_repeated(self, settings: PlanSettings, progress: Progress | None) -> PlanResult:
        """`path.repeat: k`: the first run planned, then run k times; it must end where it starts."""
        if self._cycle is None:
            self._cycle = Planner(self.problem.first_cycle(), self.formulation)
        one = self._cycle.plan(settings, progress=progress)
        err = one.cyclic_error
        if err is None or err > tolerances.CYCLIC:
            raise PlanningError(f"path.repeat: the plan of one run ends {err:.3g} (|q_N - q_0|, rad) from where it "
                                "starts, so it cannot be run again; set redundancy.cyclic: true",
                                sample=len(one.Q) - 1, time=float(one.problem.samples.t[-1]))
        return checked_clearance(repeated(one, self.problem, self.problem.options.repeat))

    def _plan_from(self, q_first: np.ndarray, settings: PlanSettings, times: StageTimes, notes: list[Note],
                   progress: Progress | None) -> PlanResult:
        t0 = time.perf_counter()
        branch = self._branch(q_first, notes, progress)
        times.continuation = time.perf_counter() - t0
        return self._plan_branch(branch, settings, times)

    def _plan_branch(self, branch: _Branch, settings: PlanSettings, times: StageTimes) -> PlanResult:
        """Stages 3 and on: the NLP and the report."""
        solved = self._solve(branch, settings, times)
        t0 = time.perf_counter()
        form = self.formulation
        result = diagnose(self.problem, form.stationarity if form.has_L else None, form.form,
                          self.problem.options.method, solved, times, branch.notes)
        times.report = time.perf_counter() - t0
        return result

    # ---- stage 2: the branch --------------------------------------------------------------
    def _branch(self, q_first: np.ndarray, notes: list[Note], progress: Progress | None) -> _Branch:
        pr = self.problem
        N = pr.samples.N
        if pr.options.search == "global":
            cont = global_continuation(self.solver, progress=progress)
            notes.append(Note(NoteKind.GLOBAL_SEARCH,
                              "global branch search by dynamic programming over the self-motion manifold"))
        else:
            cb = (lambda k: progress("continuation", k + 1, N)) if progress else None
            cont = self.continuation(q_first, progress=cb)
        if cont.optimiser_samples:
            notes.append(Note(NoteKind.BRANCH_SWITCH,
                              f"{len(cont.optimiser_samples)} sample(s) left the Newton branch (fold or limit) and "
                              f"were solved by per-sample optimisation: {sample_ranges(cont.optimiser_samples)}",
                              tuple(cont.optimiser_samples)))
        branch = _Branch(cont, step_windows(cont.Q, pr.options.max_step), notes, len(notes))
        if cont.limited:
            notes.append(Note(NoteKind.LIMIT_HELD,
                              f"joint limits hold the optimum at samples {sample_ranges(cont.limited)}",
                              tuple(cont.limited)))
        return branch

    # ---- stage 3: the NLP ---------------------------------------------------------------------
    def _solve(self, branch: _Branch, settings: PlanSettings, times: StageTimes) -> Solved:
        pr, cont = self.problem, branch.cont
        e_cont = self._task_error(cont.Q)
        situation = Situation(self, branch, bool(e_cont.max() <= tolerances.TASK))
        stage = next(SOLVE_STAGES[name] for name in settings.stages if SOLVE_STAGES[name].applies(situation))
        sol = CycleCloser(self).close(branch, stage.run(situation, settings, times), settings, times)
        free_sol = sol
        sol = ObstacleAvoider(self).avoid(branch, sol, settings, times)
        if sol is not free_sol:
            self._note_detour(branch, free_sol.Q, sol.Q)
        self._note_windows(branch)
        Q, e = sol.Q, (e_cont if sol.Q is cont.Q else self._task_error(sol.Q))
        if not sol.success or e.max() > tolerances.TASK:
            if situation.meets_task and pr.options.method == "stationarity":
                Q, e = self._keep_continuation(branch, sol, stage.failure_name), e_cont
            elif e.max() > tolerances.UNREACHABLE:
                k = int(np.argmax(e))
                raise SolverError(f"the whole-path NLP failed ({sol.status}); task error {e[k]:.3g} (m or rad)",
                                  status=sol.status, sample=k, time=float(pr.samples.t[k]))
        return Solved(Q, e, sol, sol.integrals, cont, branch.fallback, list(branch.held_by_obstacle))

    def _note_detour(self, branch: _Branch, Q_free: np.ndarray, Q: np.ndarray) -> None:
        """One free direction, local search: where keeping clear of the obstacles raises the top
        criterion summed over the samples by more than DETOUR_HINT over the obstacle-free plan, a
        note says so, and under `search: local` `plan` compares the plan with the global branch
        search's (`_against_global`; `search: branch` keeps to the start's branch)."""
        pr = self.problem
        if pr.r != 1 or pr.options.search == "global" or not branch.held_by_obstacle:
            return
        free = float(np.sum(self.formulation.top_costs(Q_free, pr.params)))
        rise = (float(np.sum(self.formulation.top_costs(Q, pr.params))) - free) / max(abs(free), 1e-300)
        if rise > DETOUR_HINT:
            branch.notes.append(Note(NoteKind.OBSTACLE_DETOUR, (
                f"keeping clear of the obstacles raises the criterion summed over the samples by {100 * rise:.3g} % "
                "over the obstacle-free plan" + ("; redundancy.search: local or global compares it with the global "
                                                 "branch search's plan" if pr.options.search == "branch" else "")),
                tuple(branch.held_by_obstacle), {"rise": rise}))

    def _skip(self, branch: _Branch) -> NLPSolution:
        branch.notes.append(Note(NoteKind.NLP_SKIPPED, "whole-path NLP not solved: it is square and the "
                                 "continuation meets every constraint"))
        return self._continuation_solution(branch.cont)

    def _solve_windows(self, branch: _Branch, settings: PlanSettings, times: StageTimes) -> NLPSolution:
        """The free samples alone (every other one is an isolated solution of its hard rows),
        over ever wider windows while a window cannot spread its jump (Ipopt: infeasible)."""
        pr, cont = self.problem, branch.cont
        first = branch.windows
        wider = wider_windows(cont.Q, pr.options.max_step, first) if settings.widen_windows else iter(())
        while True:
            t0 = time.perf_counter()
            wnlp = self.window_nlp(len(branch.free), settings.verbose)
            times.build += time.perf_counter() - t0
            t0 = time.perf_counter()
            sol = wnlp.solve(cont.Q, branch.free, cont.sides)
            times.solve += time.perf_counter() - t0
            windows, how = next(wider, (None, ""))
            if sol.success or not branch.windows or windows is None:
                break
            branch.notes.append(Note(NoteKind.WINDOW_RETRY, f"window NLP ended with {sol.status} over samples "
                                     f"{sample_ranges(branch.windows)}; solved again over {how}",
                                     tuple(branch.windows), {"status": sol.status}))
            branch.windows = windows
        if not sol.success:
            branch.windows = first  # the continuation is kept: its fallback samples are the first windows
            log.warning("window NLP: %s", sol.status)
        t0 = time.perf_counter()
        sol = dataclasses.replace(sol, integrals=self._integrals(sol.Q))
        times.solve += time.perf_counter() - t0
        return sol

    def _solve_whole_path(self, branch: _Branch, settings: PlanSettings, times: StageTimes,
                          top_solved: bool) -> NLPSolution:
        form, cont, method = self.formulation, branch.cont, self.problem.options.method
        t0 = time.perf_counter()
        nlp = self.whole_path_nlp(len(cont.Q), method, settings.verbose)
        times.build = time.perf_counter() - t0
        x0 = nlp.pack(cont.Q, cont.Z[:, form.n : form.n + form.n_lam] if nlp.n_lam else None)
        t0 = time.perf_counter()
        # a solved top level is its own optimum: the lower levels start from it
        first = self._continuation_solution(cont) if top_solved else None
        sol = self._solve_levels(nlp, x0, branch, first)
        times.solve = time.perf_counter() - t0
        return sol

    def _solve_levels(self, nlp: WholePathNLP, x0: np.ndarray, branch: _Branch,
                      first: NLPSolution | None, free: np.ndarray | None = None) -> NLPSolution:
        """Lexicographic priorities: level j optimised with every earlier level bounded by its
        optimum. `first`: the top level's solution when already known (only lower levels left);
        `free`: the fallback samples (default the branch's)."""
        free = branch.free if free is None else free
        n_lv, slack, method = nlp.n_levels, self.problem.options.slack, self.problem.options.method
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

    def _keep_continuation(self, branch: _Branch, sol: NLPSolution, which: str) -> np.ndarray:
        """The NLP failed: keep the continuation, unless it jumps further than max_step."""
        pr, Q = self.problem, branch.cont.Q
        branch.notes.append(Note(NoteKind.NLP_FAILED, f"{which} NLP ended with {sol.status}; kept the "
                                 "continuation solution", (), {"status": sol.status}))
        steps = joint_steps(Q)
        over = np.flatnonzero(steps > pr.options.max_step * (1 + tolerances.STEP_RTOL))
        if over.size:
            raise StepBoundError(
                f"the joint path jumps by up to {np.degrees(steps.max()):.3g} deg between samples, above "
                f"redundancy.max_step ({np.degrees(pr.options.max_step):.3g} deg), after samples "
                f"{sample_ranges(over.tolist())}, and the {which} NLP could not spread the jump ({sol.status}); "
                "raise redundancy.max_step or change the path",
                samples=over.tolist(), max_step=pr.options.max_step, largest=float(steps.max()),
                sample=int(over[0]), time=float(pr.samples.t[over[0]]))
        return Q

    def _note_windows(self, branch: _Branch) -> None:
        if branch.windows:
            branch.notes.insert(branch.window_note_at, Note(
                NoteKind.STEP_WINDOWS, f"joint steps above max_step at samples {sample_ranges(branch.windows)} "
                "(square-root singularity or fold): the criterion is minimised there under the step bound",
                tuple(branch.windows)))

    # ---- built once per planner -------------------------------------------------------------
    def window_nlp(self, samples: int, verbose: bool = False) -> WindowNLP:
        form = self.formulation
        nlp = form.built(WindowKey(samples, verbose), lambda: build_window_nlp(form, samples, verbose=verbose))
        return nlp if nlp.form is form else dataclasses.replace(nlp, form=form)  # this planner's numbers

    def whole_path_nlp(self, samples: int, method: str, verbose: bool = False) -> WholePathNLP:
        form = self.formulation
        nlp = form.built(WholePathKey(samples, method, verbose),
                         lambda: build_nlp(form, samples, method=method, verbose=verbose))
        return nlp if nlp.form is form else dataclasses.replace(nlp, form=form)

    # ---- numbers along a path -----------------------------------------------------------------
    def _task_error(self, Q: np.ndarray) -> np.ndarray:
        e_pos, e_rot = self.problem.task_errors(Q)
        return np.maximum(e_pos, e_rot)

    def _integrals(self, Q: np.ndarray) -> np.ndarray:
        """The NLP's level integrals I_j at Q (lower levels include their tracking residuals)."""
        form = self.formulation
        ds = 1.0 / max(len(Q) - 1, 1)
        out = []
        P = self.problem.params
        for j, f in enumerate(form.level_functions):
            L, h = form.mapped(f, len(Q))(Q.T, P.T)
            out.append((L.sum() + (np.sum(h**2) if j else 0.0)) * ds)
        return np.array(out)

    def _continuation_solution(self, cont: ContinuationResult) -> NLPSolution:
        form, N = self.formulation, len(cont.Q)
        return NLPSolution(cont.Q, cont.Z[:, form.n : form.n + form.n_lam], np.zeros((N, 0)),
                           "Square_System_Solved_By_Continuation", True, 0, 0.0, float("nan"),
                           self._integrals(cont.Q))


class ClearanceKey(NamedTuple):
    samples: int
    verbose: bool
    rows: Any = None  # the cover rows of a URDF robot's clearance function (`CoverRows`)


class ClearanceFunctionKey(NamedTuple):
    rows: Any  # None for a planar arm's capsules, else the `CoverRows`


class WholePathClearKey(NamedTuple):
    samples: int
    method: str
    verbose: bool
    rows: Any  # as ClearanceFunctionKey


class ClearanceDerivativesKey(NamedTuple):
    rows: Any  # as ClearanceFunctionKey


def _replace_note(result: PlanResult, note: Note, text: str, data: dict[str, Any]) -> None:
    result.notes[result.notes.index(note)] = Note(note.kind, text, note.samples, {**note.data, **data})


def _with_derivatives(f: ca.Function) -> ca.Function:
    """q -> (g, dg/dq, d2g/dq2) of a one-row function g of q."""
    q = ca.SX.sym("q", f.size1_in(0))
    g = f(q)
    H, dg = ca.hessian(g, q)
    return ca.Function("clearance_d2", [q], [g, dg, H])


CALIBRATION_ROUNDS = 1  # window solves again with the cover rows relaxed towards the exact margin
CALIBRATION_GAIN = 0.7  # share of the cover's excess over the exact clearance given up per round
CALIBRATION_WORTH = 1e-3  # m: a round is solved where it relaxes some sample's cover row by this much


class ObstacleAvoider:
    """Clearance constraints for the samples a plan brings too close to an obstacle or to the
    robot itself (design.md §13), in the first of these that applies:
    - one level, stationarity: the continuation follows the active constraint
      (`planner.solve.clearance`), every held sample the per-sample constrained optimum;
    - where a stretch cannot be followed: its samples, with their neighbours, in the window NLP
      with every distance at least the margin at every sample and step midpoint;
    - priorities or direct minimisation: the whole-path NLP with the same constraints.
    Where a constraint is active the stationarity holds with respect to the obstacle. The rows:
    a planar arm's link capsules against sphere, capsule and cylinder obstacles (exact); a URDF
    robot's conservative sphere cover (`planner.model.spheres`) against every obstacle shape and
    between its own links, for the pairs that come near along the plan; one smooth minimum of
    them per configuration. The exact clearance is checked afterwards (`checked_clearance`)."""

    GROW = 10  # samples added on both sides of every run of too-close samples

    def __init__(self, planner: Planner) -> None:
        self.planner = planner

    def clear_search(self, search: StartSearch) -> StartSearch:
        """`initial: optimal` among obstacles: the optima at s_0 that keep the margin, and for
        those that do not, the constrained optimum from them (the clearance rows >= 0, Ipopt),
        best first. ClearanceError (sample 0) where none keeps it."""
        pr = self.planner.problem
        scene = pr.scene
        assert scene is not None
        out: list[Candidate] = []
        for cand in search.candidates:
            if scene.clearance(cand.q[None]).distance[0] >= pr.margin:
                out.append(cand)
                continue
            q = self._constrained_start(cand.q)
            if q is not None and scene.clearance(q[None]).distance[0] >= pr.margin - tolerances.TASK:
                out.append(Candidate(q, self.planner.solver.optimiser.objective(q, pr.params[0])))
        if not out:
            c = scene.clearance(search.q[None])
            link, other = c.pair[0].split("|")
            raise ClearanceError(f"no configuration at the path's first point keeps environment.margin "
                                 f"({pr.margin:g} m)"
                                 f" from {other}: the best optimum there brings {link} within {c.distance[0]:.3g} m",
                                 pair=c.pair[0], distance=float(c.distance[0]), sample=0, time=float(pr.samples.t[0]))
        return search._replace(candidates=tuple(sorted(out, key=lambda c: c.value)))

    def _calibrated(self, nlp: WindowNLP, function: ca.Function, held: NLPSolution, idx: np.ndarray,
                    sides: dict[int, np.ndarray]) -> tuple[NLPSolution, np.ndarray]:
        """A URDF robot's cover is larger than its links (by up to centimetres where a link is
        bulky), so a plan held by cover rows keeps more than the margin on the links themselves.
        The window is solved again with every free sample's cover row allowed below 0 by
        CALIBRATION_GAIN of that excess there, gamma_k = (d_exact(q_k) - margin) - s(q_k), s the
        cover rows' smooth minimum, measured at the last solution (CALIBRATION_ROUNDS times). A
        round is kept only where every free sample still keeps the exact margin, the task is met
        and the top level's summed objective over the window is lower. The solution and its
        free samples' floors."""
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        scene = pr.scene
        assert scene is not None
        floor = np.zeros(len(idx))
        cost = float(np.sum(form.top_costs(held.Q[idx], pr.params[idx])))
        for _ in range(CALIBRATION_ROUNDS):
            exact = scene.clearance(held.Q[idx]).distance - pr.margin
            cover = np.asarray(function.map(len(idx))(held.Q[idx].T)).ravel()
            trial_floor = -CALIBRATION_GAIN * np.maximum(exact - cover, 0.0)
            if trial_floor.min() > -CALIBRATION_WORTH:
                break
            trial = nlp.solve(held.Q, idx, sides, trial_floor)
            if not trial.success or planner._task_error(trial.Q).max() > tolerances.TASK:
                break
            trial_cost = float(np.sum(form.top_costs(trial.Q[idx], pr.params[idx])))
            if scene.clearance(trial.Q[idx]).distance.min() < pr.margin or trial_cost >= cost:
                break
            held, floor, cost = trial, trial_floor, trial_cost
        return held, floor

    @staticmethod
    def _held(function: ca.Function, Q: np.ndarray, idx: np.ndarray, floor: np.ndarray | None = None) -> np.ndarray:
        """The samples of idx a clearance row holds: active at the sample itself, or at the
        midpoint of a step to or from it (the rows the window NLP has, with the free samples'
        `floor`, default 0)."""
        N = len(Q)
        f = np.zeros(N)
        if floor is not None:
            f[idx] = floor
        at = np.asarray(function.map(N)(Q.T)).min(axis=0, initial=np.inf) - f < 1e-6
        mid = (np.asarray(function.map(N - 1)((0.5 * (Q[1:] + Q[:-1])).T)).min(axis=0, initial=np.inf)
               - np.maximum(f[1:], f[:-1]) < 1e-6)
        held = at.copy()
        held[:-1] |= mid
        held[1:] |= mid
        return idx[held[idx]]

    def _relaxed(self, rows: CoverRows, held: np.ndarray) -> CoverRows:
        """`rows` relaxed to their values at the held configurations (rows of `held`) where those
        are negative: a held sample keeps its cover values, so the NLP stays feasible there.
        Obstacle rows only where the task gives its start: an optimal start may move (it is
        solved again on the constraint), and a relaxed obstacle row would let the cover, larger
        than the link, sit at that value along the whole path, the link itself closer than the
        margin elsewhere."""
        if not len(rows) or not len(held):
            return rows
        f = self._row_function(rows)
        assert f is not None
        values = np.asarray(f.map(len(held))(held.T)).min(axis=1) + 1e-4
        if self.planner.problem.q_start is None:
            values[: len(rows.obstacle)] = np.inf
        return rows.relax(values)

    def _constrained_start(self, q0: np.ndarray) -> np.ndarray | None:
        """The top level's optimum at s_0 with the clearance rows >= 0, from q0 (None: Ipopt failed)."""
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        assert pr.scene is not None
        rows = None
        if pr.robot.source is not None:
            # rows of pairs that keep the margin at q0 relaxed to their cover values there: only the
            # colliding pairs must move
            rows = pr.scene.cover_rows(q0[None], pr.margin)
            if len(rows):
                exact = pr.scene.pair_distances(q0)
                values = np.asarray(self._row_function(rows)(q0)).ravel() + 1e-4  # type: ignore[misc]
                kept = np.array([exact[p] >= pr.margin for p in pr.scene.row_pairs(rows)])
                rows = rows.relax(np.where(kept, values, 0.0))
        function = form.built(ClearanceFunctionKey(rows), lambda: self._function(rows))
        if function is None:
            return None
        x = form.q
        p0 = ca.DM(pr.params[0])
        hd = ca.DM(pr.levels[0].h_target)
        c = ca.Function("c", [form.q, form.p, form.hd], [form.constraints])(x, p0, hd)
        clear = function(x)
        lo, hi = pr.robot.bounds.nlp_box()
        solver = ca.nlpsol("clear_start", "ipopt", {"x": x, "f": form.top_cost(x, p0), "g": ca.vertcat(c, clear)},
                           {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                            "ipopt.max_iter": 300})
        nc = int(c.shape[0])
        sol = solver(x0=q0, lbx=lo, ubx=hi, lbg=np.zeros(nc + clear.shape[0]),
                     ubg=np.concatenate([np.zeros(nc), np.full(clear.shape[0], np.inf)]))
        if not solver.stats()["success"]:
            return None
        out = np.array(sol["x"]).ravel()
        e_pos, e_rot = pr.task_errors(out[None], slice(0, 1))
        return out if max(e_pos[0], e_rot[0]) <= tolerances.START_ON_PATH else None

    def avoid(self, branch: _Branch, sol: NLPSolution, settings: PlanSettings, times: StageTimes) -> NLPSolution:
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        scene = pr.scene
        if scene is None or not sol.success:
            return sol
        close = np.flatnonzero(scene.clearance(sol.Q).distance < pr.margin)
        if not close.size:
            return sol
        N = len(sol.Q)
        rows = None
        if pr.robot.source is not None:
            # the start is held: cover rows negative there are relaxed to their value at it
            rows = self._relaxed(scene.cover_rows(sol.Q, pr.margin), sol.Q[:1])
        function = form.built(ClearanceFunctionKey(rows), lambda: self._function(rows))
        if function is None:
            return sol
        if rows is not None:  # the cover is larger than the links: its rows decide what to solve again
            cover = np.asarray(function.map(N)(sol.Q.T)).min(axis=0, initial=np.inf)
            close = np.union1d(close, np.flatnonzero(cover < 0))
        one_level = pr.options.method == "stationarity" and len(pr.levels) == 1
        if one_level and form.z_size > form.n:  # a free direction to move along the constraint
            followed = self._follow(branch, sol, rows, function, times)
            if followed is not None:
                return followed
        if not one_level:
            return self._whole_path(branch, sol, rows, function, close, settings, times)
        # an optimal start may move, a given one is held
        free = set(branch.free.tolist()) | self._around(close, N, 0 if pr.q_start is None else 1)
        idx = np.array(sorted(free), dtype=int)
        t0 = time.perf_counter()
        try:
            start = self._clear_start(sol.Q, idx, close) if pr.r == 1 and pr.robot.source is None else sol.Q
        except PlanningError as exc:
            log.debug("no collision-free start near the plan: %s", exc)
            return sol  # the verification that follows reports the obstacle
        nlp = form.built(ClearanceKey(len(idx), settings.verbose, rows),
                         lambda: build_window_nlp(form, len(idx), verbose=settings.verbose, clearance=function))
        nlp = nlp if nlp.form is form else dataclasses.replace(nlp, form=form)
        held = nlp.solve(start, idx, branch.cont.sides)
        if not held.success or planner._task_error(held.Q).max() > tolerances.TASK:
            times.solve += time.perf_counter() - t0
            return sol  # the verification that follows reports the obstacle
        floor = np.zeros(len(idx))
        if rows is not None:
            held, floor = self._calibrated(nlp, function, held, idx, branch.cont.sides)
        times.solve += time.perf_counter() - t0
        active = self._held(function, held.Q, idx, floor)
        branch.held_by_obstacle = sorted(set(branch.held_by_obstacle) | set(active.tolist()))
        again = sample_ranges(idx.tolist())
        names = self._holding(scene.clearance(held.Q).pair, active)
        text = (f"{', '.join(names)} holds the optimum at samples {sample_ranges(branch.held_by_obstacle)} (clearance "
                f"constraints active; samples {again} solved again)" if branch.held_by_obstacle else
                f"samples {again} solved again to clear the obstacles; no clearance constraint is active there")
        branch.notes.append(Note(NoteKind.OBSTACLE_HELD, text, tuple(branch.held_by_obstacle)))
        return dataclasses.replace(held, integrals=planner._integrals(held.Q))

    def _follow(self, branch: _Branch, sol: NLPSolution, rows: CoverRows | None, function: ca.Function,
                times: StageTimes) -> NLPSolution | None:
        """The plan with every stretch that breaks the clearance followed along the active
        constraint (`follow_clearance`); None where a stretch is lost, the exact clearance is not
        kept there or the task is not met (the window NLP takes the plan then)."""
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        scene = pr.scene
        assert scene is not None
        t0 = time.perf_counter()
        d2 = form.built(ClearanceDerivativesKey(rows), lambda: compiled(_with_derivatives(function)))
        at = NumpyFunction(d2)

        def clearance(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
            g, dg, d2g = at(q)
            return float(g[0, 0]), dg.ravel(), d2g

        def values(Q: np.ndarray) -> np.ndarray:
            return form.mapped(d2, len(Q))(Q.T)[0].ravel()

        N = len(sol.Q)

        def resume(j: int, q: np.ndarray) -> np.ndarray | None:
            """The continuation from q at sample j - 1 to the end (None: it jumps, meets a limit
            or misses the path: the window NLP takes the plan)."""
            sub = dataclasses.replace(pr, samples=pr.samples.take(slice(j - 1, N)))
            try:
                cont = Planner(sub, form).continuation(q)
            except UnreachablePathError:
                return None
            if cont.limited or cont.unmet or cont.optimiser_samples or len(step_windows(cont.Q, pr.options.max_step)):
                return None
            return cont.Q[1:]

        track = follow_clearance(planner.solver.kkt, clearance, values, sol.Q, pr.params, pr.robot.bounds,
                                 pr.options.max_step, resume, movable_start=pr.q_start is None)
        times.solve += time.perf_counter() - t0
        if track.lost is not None or not track.held:
            log.debug("clearance constraint followed to sample %s of %d", track.lost, len(sol.Q))
            return None
        exact = scene.clearance(track.Q)
        if exact.distance.min() < pr.margin or planner._task_error(track.Q).max() > tolerances.TASK:
            return None
        branch.held_by_obstacle = sorted(set(branch.held_by_obstacle) | set(track.held))
        names = self._holding(exact.pair, np.asarray(track.held))
        branch.notes.append(Note(NoteKind.OBSTACLE_HELD,
                                 f"{', '.join(names)} holds the optimum at samples {sample_ranges(track.held)} "
                                 "(clearance constraint active, followed by the continuation)", tuple(track.held)))
        return dataclasses.replace(sol, Q=track.Q, integrals=planner._integrals(track.Q))

    def _whole_path(self, branch: _Branch, sol: NLPSolution, rows: CoverRows | None, function: ca.Function,
                    close: np.ndarray, settings: PlanSettings, times: StageTimes) -> NLPSolution:
        """Priorities or direct minimisation: the whole-path NLP solved again, level by level, with
        the clearance >= 0 at every sample and step midpoint. With the stationarity method the
        samples near the too-close ones (GROW on both sides) give their top-level optimality rows
        up (fallback), the top criterion minimised there under the clearance constraint."""
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        scene = pr.scene
        assert scene is not None
        N = len(sol.Q)
        around = self._around(close, N, 1)
        free = set(branch.free.tolist()) | (around if pr.options.method == "stationarity" else set())
        start = sol.Q
        if pr.r == 1 and pr.robot.source is None:
            try:
                start = self._clear_start(sol.Q, np.array(sorted(around), dtype=int), close)
            except PlanningError as exc:
                log.debug("no collision-free start near the plan: %s", exc)
                return sol  # the verification that follows reports the obstacle
        t0 = time.perf_counter()
        nlp = form.built(WholePathClearKey(N, pr.options.method, settings.verbose, rows),
                         lambda: build_nlp(form, N, method=pr.options.method, verbose=settings.verbose,
                                           clearance=function))
        nlp = nlp if nlp.form is form else dataclasses.replace(nlp, form=form)
        times.build += time.perf_counter() - t0
        t0 = time.perf_counter()
        lam = sol.Lam if nlp.n_lam and sol.Lam.shape[1] and start is sol.Q else None
        out = planner._solve_levels(nlp, nlp.pack(start, lam), branch, None, np.array(sorted(free), dtype=int))
        times.solve += time.perf_counter() - t0
        if not out.success or planner._task_error(out.Q).max() > tolerances.TASK:
            log.debug("the whole-path NLP with clearance constraints: %s", out.status)
            return sol  # the verification that follows reports the obstacle
        active = self._held(function, out.Q, np.arange(N))
        branch.held_by_obstacle = sorted(set(branch.held_by_obstacle) | set(active.tolist()))
        exact = scene.clearance(out.Q)
        text = (f"{', '.join(self._holding(exact.pair, active))} holds the optimum at samples "
                f"{sample_ranges(branch.held_by_obstacle)} (clearance constraints active in the whole-path NLP)"
                if branch.held_by_obstacle else "the whole-path NLP solved again with clearance constraints; "
                "none is active")
        branch.notes.append(Note(NoteKind.OBSTACLE_HELD, text, tuple(branch.held_by_obstacle)))
        return out

    def _around(self, close: np.ndarray, N: int, first: int) -> set[int]:
        """The too-close samples and GROW neighbours on both sides, from sample `first` on."""
        out: set[int] = set()
        for k in close.tolist():
            out.update(range(max(first, k - self.GROW), min(N, k + self.GROW + 1)))
        return out

    def _holding(self, pairs: list[str], held: np.ndarray) -> list[str]:
        """The obstacles, or link pairs ("a against b"), nearest at the held samples."""
        scene = self.planner.problem.scene
        assert scene is not None
        obstacle_names = {o.name for o in scene.specs}
        return sorted({b if b in obstacle_names else f"{a} against {b}"
                       for a, b in (pairs[k].split("|") for k in held.tolist())})

    def _clear_start(self, Q: np.ndarray, idx: np.ndarray, close: np.ndarray) -> np.ndarray:
        """A collision-free start for the window NLP (one free direction): at every run of
        consecutive samples with a too-close one, the self-motion manifold swept and the
        cheapest continuous collision-free branch joining the held neighbours chosen by
        dynamic programming (design.md §6's global search, with clearance). `close`: the
        too-close samples. PlanningError where a run's held neighbours cannot be joined without
        collision."""
        out = Q.copy()
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if np.isin(run, close).any():
                out[run] = self._run_start(Q, run)
        return out

    def _run_start(self, Q: np.ndarray, run: np.ndarray) -> np.ndarray:
        planner = self.planner
        pr, form = planner.problem, planner.formulation
        scene = pr.scene
        assert scene is not None
        sub = Planner(dataclasses.replace(pr, samples=pr.samples.take(run)), form).formulation
        nodes = sweep_manifold(sub, grid=90, seeds=4)
        step = 2 * pr.options.max_step  # the sweep's nodes may lie farther apart than max_step
        costs = node_costs(sub, nodes, extra=1e-3)  # exact: self-collision too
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

    def _function(self, rows: CoverRows | None) -> ca.Function | None:
        """q -> the smooth minimum of the clearance rows (`_row_function`), CLEARANCE_SOFTNESS: at
        most their minimum, so it >= 0 keeps every row >= 0, and one constraint per configuration
        instead of one per row keeps the window NLP's linear algebra small."""
        f = self._row_function(rows)
        if f is None:
            return None
        q = ca.SX.sym("q", f.size1_in(0))
        return ca.Function("clearance", [q], [smooth_min(f(q), CLEARANCE_SOFTNESS)])

    def _row_function(self, rows: CoverRows | None) -> ca.Function | None:
        """q -> clearance rows (>= 0: the margin kept, plus 0.1 mm): a planar arm's link capsules
        (rows None), or a URDF robot's cover `rows`."""
        pr = self.planner.problem
        scene, sym = pr.scene, pr.sym
        assert scene is not None
        if rows is not None:
            return scene.cover_function(sym.joint_poses, sym.q, rows, pr.margin + 1e-4)
        return scene.symbolic(sym, pr.margin + 1e-4)


class CycleCloser:
    """`redundancy.cyclic` for one planner: a closed path's plan made to end where it starts."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner

    def close(self, branch: _Branch, sol: NLPSolution, settings: PlanSettings, times: StageTimes) -> NLPSolution:
        """`redundancy.cyclic`: a closed path's plan that does not end where it starts. The path
        is continued backwards from its start configuration at the end down to its last window
        (the middle without windows): the branch that ends where the plan starts. The window
        NLP then joins the two branches over that window, the last sample pinned at the first;
        the samples that give way are the fallback samples the diagnosis finds."""
        planner = self.planner
        pr = planner.problem
        err = cyclic_error(pr, sol.Q)
        if not pr.options.cyclic or err is None or err <= tolerances.CYCLIC or not sol.success:
            return sol
        if pr.options.method != "stationarity" or len(pr.levels) != 1:
            raise InputError("a cyclic plan needs the stationarity method and one priority level",
                             field="redundancy.cyclic")
        N = len(sol.Q)
        runs = np.split(np.asarray(branch.windows), np.flatnonzero(np.diff(branch.windows) > 1) + 1)
        a, b = (int(runs[-1][0]), int(runs[-1][-1])) if branch.windows else (N // 2 - 2, N // 2 + 2)
        t0 = time.perf_counter()
        Q = sol.Q.copy()
        Q[a:] = self._backward(sol.Q[0], a)
        Q[-1] = sol.Q[0]
        free = np.array(sorted((set(branch.free.tolist()) - set(range(b + 1, N))) | set(range(a, b + 1))), dtype=int)
        closed = planner.window_nlp(len(free), settings.verbose).solve(Q, free, branch.cont.sides)
        times.solve += time.perf_counter() - t0
        again = cyclic_error(pr, closed.Q)
        ok = (closed.success and bool(planner._task_error(closed.Q).max() <= tolerances.TASK)
              and float(joint_steps(closed.Q).max(initial=0.0)) <= pr.options.max_step * (1 + tolerances.STEP_RTOL))
        text = (f"redundancy.cyclic: samples {a}-{N - 1} follow the branch that ends where the plan starts, joined "
                f"over samples {a}-{b}: cyclic error {err:.3g} -> {again if ok else err:.3g}")
        branch.notes.append(Note(NoteKind.CYCLIC, text + ("" if ok else f" (failed: {closed.status})"),
                                 tuple(range(a, N)), {"before": err, "after": again if ok else err}))
        if not ok:
            return sol
        return dataclasses.replace(closed, integrals=planner._integrals(closed.Q))

    def _backward(self, q_end: np.ndarray, start: int) -> np.ndarray:
        """Samples start..N-1 by continuation from the last one, at q_end, backwards."""
        s = self.planner.problem.samples
        sub = dataclasses.replace(self.planner.problem, samples=s.take(np.arange(start, s.N)[::-1]))
        return Planner(sub, self.planner.formulation).continuation(q_end).Q[::-1]


@dataclass(frozen=True)
class Situation:
    """What the solve stages choose by: the planner, the branch, whether it meets the task."""

    planner: Planner
    branch: _Branch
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
class SolveStage:
    """One way of solving the path after the continuation; the first that applies runs."""

    name: str
    failure_name: str  # how a failure report names the NLP
    applies: Callable[[Situation], bool]
    run: Callable[[Situation, PlanSettings, StageTimes], NLPSolution]


SOLVE_STAGES: dict[str, SolveStage] = {}


def register_solve_stage(stage: SolveStage) -> None:
    SOLVE_STAGES[stage.name] = stage


register_solve_stage(SolveStage(
    "square", "whole-path", lambda s: s.top_solved and s.one_level,
    lambda s, settings, times: s.planner._skip(s.branch)))
register_solve_stage(SolveStage(
    "windows", "window", lambda s: s.stationarity and s.one_level and bool(len(s.branch.free)) and s.meets_task,
    lambda s, settings, times: s.planner._solve_windows(s.branch, settings, times)))
register_solve_stage(SolveStage(
    "whole-path", "whole-path", lambda s: True,
    lambda s, settings, times: s.planner._solve_whole_path(s.branch, settings, times, s.top_solved)))


def _level_bound(best: float, slack: float) -> float:
    """How far a lower level may push an optimised level's integral up (relative slack)."""
    return best + slack * max(abs(best), 1e-12)


_PLANNERS: weakref.WeakKeyDictionary[Problem, Planner] = weakref.WeakKeyDictionary()


def planner_for(problem: Problem) -> Planner:
    """The planner of `problem`, built on first use and kept while the problem lives."""
    if problem not in _PLANNERS:
        _PLANNERS[problem] = Planner(problem)
    return _PLANNERS[problem]


def plan(problem: Problem, *, progress: Progress | None = None, verbose: bool = False,
         widen_windows: bool = True) -> PlanResult:
    """Plan `problem` (see `Planner.plan`). `progress(stage, done, total)` is called as work
    proceeds. Raises `StepBoundError` when the plan would keep a joint step above max_step."""
    return planner_for(problem).plan(PlanSettings(verbose, widen_windows), progress=progress)
