"""Plan a problem: initial configuration, continuation, NLP, diagnostics.

The NLP is skipped when the continuation found a KKT point at every sample and
the system is square; with one level only the free samples are re-solved
(`WindowNLP`); otherwise the whole path is solved, level by level.

`plan(problem)` returns a `PlanResult`; it raises a `PlanningError` subclass
when no plan exists (unreachable path, solver failure) and never returns a plan
that silently violates a constraint: samples where the top level's hard rows
are not met are listed in `fallback`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from planner.errors import PlanningError, SolverError, StepBoundError
from planner.solve.continuation import ContinuationResult, continuation
from planner.solve.formulation import Formulation
from planner.solve.transcription import NLPSolution, build_nlp, build_window_nlp
from planner.task.problem import Problem

log = logging.getLogger(__name__)

TASK_TOL = 1e-9  # m / rad, what a plan must meet at every sample
RESIDUAL_TOL = 1e-8  # relative stationarity residual on non-fallback samples
MAX_WINDOW_WIDENING = 4  # a failed window NLP is solved again over windows 2 and 4 times as wide


@dataclass
class StageTimes:
    initial: float = 0.0
    continuation: float = 0.0
    build: float = 0.0
    solve: float = 0.0
    report: float = 0.0

    @property
    def total(self) -> float:
        return self.initial + self.continuation + self.build + self.solve + self.report

    def as_dict(self) -> dict[str, float]:
        return {"initial": self.initial, "continuation": self.continuation, "build": self.build,
                "solve": self.solve, "report": self.report, "total": self.total}


@dataclass
class PlanResult:
    """A planned joint path with its diagnostics (design.md §6)."""

    problem: Problem
    Q: np.ndarray  # N x n model coordinates
    status: str  # "optimal" | "fallback"
    solver_status: str
    iterations: int
    times: StageTimes
    task_error: np.ndarray  # N, max of position [m] and orientation [rad] error
    residual: np.ndarray  # N x r_left reporting residual Z^T dL/dtheta (top level)
    residual_rel: np.ndarray  # N, relative to |dL/dtheta|
    tracking_error: np.ndarray  # N x k, top-level h - h_d
    sample_class: list[str]
    fallback: list[int]
    switched: list[int]  # samples solved by the per-sample optimiser (branch switches)
    active_limits: np.ndarray  # N x n bool
    level_integrals: np.ndarray
    form: str
    method: str
    messages: list[str] = field(default_factory=list)

    @property
    def theta(self) -> np.ndarray:
        return self.problem.robot.theta(self.Q)

    @property
    def worst_task_error(self) -> float:
        return float(self.task_error.max(initial=0.0))

    @property
    def worst_residual(self) -> float:
        """Largest relative stationarity residual where it must vanish: not on fallback
        samples, and not where a joint limit holds the optimum (stationarity is then with
        respect to the bound)."""
        ok = ~self.active_limits.any(axis=1)
        ok[self.fallback] = False
        return float(self.residual_rel[ok].max(initial=0.0))

    @property
    def max_joint_step(self) -> float:
        return float(np.abs(np.diff(self.Q, axis=0)).max(initial=0.0))

    def integrated(self, name: str | None = None) -> float:
        """sum_k L(q_k) of the top level's first objective (or of criterion `name`)."""
        term = next((t for lv in self.problem.levels for t in lv.objectives + lv.directs
                     if name is None or t.bound.name == name), None)
        if term is None:
            raise KeyError(name)
        return float(term.bound.values(self.Q).sum())


def _stationary_ok(result: PlanResult) -> None:
    miss = (result.residual_rel > RESIDUAL_TOL) & ~result.active_limits.any(axis=1)
    miss[result.fallback] = False
    bad = np.flatnonzero(miss).tolist()
    if bad:
        result.fallback = sorted(set(result.fallback) | set(bad))
        result.messages.append(f"{len(bad)} sample(s) missed the optimality condition; listed as fallback")


def initial_optimal(problem: Problem, *, starts: int | None = None, seed: int = 0) -> np.ndarray:
    """Global optimum of the top level over the self-motion manifold at s_0 (multi-start)."""
    form = problem.formulation
    solver = form.sample_solver
    robot = problem.robot
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    rng = np.random.default_rng(seed)
    p0 = problem.params[0]
    best, best_val = None, np.inf
    n_starts = starts or problem.options.starts
    f_top = form.level_functions[0]
    for x0 in rng.uniform(lo, hi, size=(n_starts, robot.n)):
        q, ok = solver.optimise(x0, p0, x0, 0.0)
        if not ok:
            continue
        q = robot.wrap(q)  # the same configuration, a sane number
        e_pos, e_rot = problem.task_errors(q[None], slice(0, 1))
        if max(e_pos[0], e_rot[0]) > 1e-8:
            continue
        L, h = f_top(q)
        val = float(L) + float(np.sum(np.array(h) ** 2))
        if val < best_val - 1e-12:
            best, best_val = q, val
    if best is None:
        raise PlanningError("no configuration reaches the path's first point within the joint limits",
                            sample=0, time=float(problem.samples.t[0]))
    return best


def plan(problem: Problem, *, progress: Callable[[str, int, int], None] | None = None,
         verbose: bool = False, widen_windows: bool = True) -> PlanResult:
    """Plan `problem`. `progress(stage, done, total)` is called as work proceeds. A window NLP
    that cannot spread a jump is solved again over wider windows unless `widen_windows` is off.
    Raises `StepBoundError` when the plan would keep a joint step above max_step."""
    times = StageTimes()
    messages: list[str] = []
    t0 = time.perf_counter()
    if problem.q_start is None:
        q_first = initial_optimal(problem)
        problem = problem.with_q0(q_first)  # scales and targets refer to the initial configuration
        messages.append("initial configuration: global optimum at s_0 over the self-motion manifold")
    else:
        q_first = problem.q_start
    times.initial = time.perf_counter() - t0
    form = problem.formulation
    N = problem.samples.N

    t0 = time.perf_counter()
    if problem.options.search == "global":
        from planner.solve.globalsearch import global_continuation

        cont = global_continuation(form, progress=progress)
        messages.append("global branch search by dynamic programming over the self-motion manifold")
    else:
        cb = (lambda k: progress("continuation", k + 1, N)) if progress else None
        cont = continuation(form, q_first, progress=cb)
    times.continuation = time.perf_counter() - t0
    if cont.optimiser_samples:
        messages.append(f"{len(cont.optimiser_samples)} sample(s) left the Newton branch (fold or limit) and "
                        f"were solved by per-sample optimisation: {_ranges(cont.optimiser_samples)}")

    method = problem.options.method
    own_fallback = set(cont.fallback)
    windows = _step_windows(cont.Q, problem.options.max_step)
    window_note = len(messages)
    if windows:
        messages.append(_window_message(windows))
    cont.fallback = sorted(own_fallback | set(windows))
    free = _free_samples(cont)
    if cont.limited:
        messages.append(f"joint limits hold the optimum at samples {_ranges(cont.limited)}")
    e_cont = _task_error(problem, cont.Q)
    cont_meets_task = bool(e_cont.max() <= TASK_TOL)
    top_solved = cont_meets_task and _top_level_solved(form, cont, method)
    windowed = bool(method == "stationarity" and len(problem.levels) == 1 and len(free) and cont_meets_task)
    if top_solved and len(problem.levels) == 1:
        # zero degrees of freedom and every constraint met: the NLP's solution is this point
        sol = _continuation_solution(form, cont)
        integrals = sol.integrals
        messages.append("whole-path NLP not solved: it is square and the continuation meets every constraint")
    elif windowed:
        # the free samples alone: every other one is an isolated solution of its hard rows
        first_windows = windows
        wider_windows = _wider_windows(cont.Q, problem.options.max_step, windows) if widen_windows else iter(())
        while True:
            t0 = time.perf_counter()
            M = len(free)
            wnlp = form.memo(("window_nlp", M, verbose), lambda M=M: build_window_nlp(form, M, verbose=verbose))
            times.build += time.perf_counter() - t0
            t0 = time.perf_counter()
            sol = wnlp.solve(cont.Q, free, cont.sides)
            times.solve += time.perf_counter() - t0
            # a jump the window cannot spread (Ipopt: infeasible) may fit a wider one
            wider, how = next(wider_windows, (None, ""))
            if sol.success or not windows or wider is None:
                break
            messages.append(f"window NLP ended with {sol.status} over samples {_ranges(windows)}; solved again "
                            f"over {how}")
            windows = wider
            messages[window_note] = _window_message(windows)
            cont.fallback = sorted(own_fallback | set(windows))
            free = _free_samples(cont)
        if not sol.success and windows is not first_windows:
            # the continuation is kept: its fallback samples are the first windows, as without widening
            messages[window_note] = _window_message(first_windows)
            cont.fallback = sorted(own_fallback | set(first_windows))
        t0 = time.perf_counter()
        sol = dataclasses.replace(sol, integrals=_integrals(form, sol.Q))
        integrals = sol.integrals
        if not sol.success:
            log.warning("window NLP: %s", sol.status)
        times.solve += time.perf_counter() - t0
    else:
        t0 = time.perf_counter()
        nlp = form.memo(("nlp", N, method, verbose), lambda: build_nlp(form, N, method=method, verbose=verbose))
        times.build = time.perf_counter() - t0
        x0 = nlp.pack(cont.Q, _lam_from(cont, form) if nlp.n_lam else None)
        t0 = time.perf_counter()
        # a solved top level is its own optimum: the lower levels start from it
        first = _continuation_solution(form, cont) if top_solved else None
        sol, integrals = _solve_levels(nlp, x0, free, problem, method, cont.sides, first)
        times.solve = time.perf_counter() - t0

    Q = sol.Q
    e_nlp = e_cont if Q is cont.Q else _task_error(problem, Q)
    if not sol.success or e_nlp.max() > TASK_TOL:
        if cont_meets_task and method == "stationarity":
            which = "window" if windowed else "whole-path"
            messages.append(f"{which} NLP ended with {sol.status}; kept the continuation solution")
            Q, e_nlp = cont.Q, e_cont
            steps = _joint_steps(Q)
            over = np.flatnonzero(steps > problem.options.max_step * (1 + 1e-9))
            if over.size:
                raise StepBoundError(
                    f"the joint path jumps by up to {np.degrees(steps.max()):.3g} deg between samples, above "
                    f"redundancy.max_step ({np.degrees(problem.options.max_step):.3g} deg), after samples "
                    f"{_ranges(list(over))}, and the {which} NLP could not spread the jump ({sol.status}); "
                    "raise redundancy.max_step or change the path",
                    samples=over.tolist(), max_step=problem.options.max_step, largest=float(steps.max()),
                    sample=int(over[0]), time=float(problem.samples.t[over[0]]))
        elif e_nlp.max() > 1e-6:
            k = int(np.argmax(e_nlp))
            raise SolverError(f"the whole-path NLP failed ({sol.status}); task error {e_nlp[k]:.3g} (m or rad)",
                              status=sol.status, sample=k, time=float(problem.samples.t[k]))

    t0 = time.perf_counter()
    result = _diagnose(problem, form, Q, e_nlp, sol, integrals, cont, times, messages, method)
    times.report = time.perf_counter() - t0
    return result


def _ranges(idx: list[int]) -> str:
    if not idx:
        return "none"
    out, start, prev = [], idx[0], idx[0]
    for i in [*idx[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(f"{start}-{prev}" if prev > start else f"{start}")
        if i is not None:
            start = prev = i
    return ", ".join(out)


def _top_level_solved(form: Formulation, cont: ContinuationResult, method: str) -> bool:
    """True when the top level has no freedom left in the whole-path NLP and the continuation
    already solved it (its task rows met, checked by the caller): the system is square and
    the continuation found a KKT point at every sample (by Newton, by active-set Newton where
    a joint limit holds the optimum, or by the per-sample optimiser at a limit), with no
    fallback sample and no joint step above max_step."""
    if method != "stationarity" or cont.fallback:
        return False
    return form.m + form.n_hard_rows == form.n + form.n_lam


def _continuation_solution(form: Formulation, cont: ContinuationResult) -> NLPSolution:
    N = len(cont.Q)
    return NLPSolution(cont.Q, cont.Z[:, form.n : form.n + form.n_lam], np.zeros((N, 0)),
                       "Square_System_Solved_By_Continuation", True, 0, 0.0, float("nan"), _integrals(form, cont.Q))


def _integrals(form: Formulation, Q: np.ndarray) -> np.ndarray:
    """The NLP's level integrals I_j at Q (lower levels include their tracking residuals)."""
    ds = 1.0 / max(len(Q) - 1, 1)
    out = []
    for j, f in enumerate(form.level_functions):
        L, h = form.mapped(f, len(Q))(Q.T)
        out.append((L.sum() + (np.sum(h**2) if j else 0.0)) * ds)
    return np.array(out)


def _joint_steps(Q: np.ndarray) -> np.ndarray:
    """Largest joint step between each pair of neighbouring samples (N - 1)."""
    return np.abs(np.diff(Q, axis=0)).max(axis=1, initial=0.0)


def _step_windows(Q: np.ndarray, max_step: float, widen: int = 1) -> list[int]:
    """Samples around every joint step above max_step, wide enough to spread the jump
    (`widen` times as many steps as the jump needs at max_step, and two more)."""
    steps = _joint_steps(Q)
    out: set[int] = set()
    for k in np.flatnonzero(steps > max_step):
        w = int(np.ceil(widen * steps[k] / max_step)) + 2
        out.update(range(max(0, k - w), min(len(Q), k + w + 2)))
    return sorted(out)


def _wider_windows(Q: np.ndarray, max_step: float, windows: list[int]) -> Iterator[tuple[list[int], str]]:
    """Ever wider windows for a window NLP that cannot spread its jumps: room for 2 and 4
    times the steps each jump needs (`_step_windows`), then every window itself grown to 2
    and 4 times its length (a fold approached along a square-root singularity needs room
    on both sides of the whole fast stretch, not only of its largest steps)."""
    last = windows
    for widen in (2, MAX_WINDOW_WIDENING):
        wider = _step_windows(Q, max_step, widen)
        if len(wider) > len(last):
            yield wider, f"windows {widen} times as wide"
            last = wider
    for grow in (2, 4):
        wider = _grown(windows, grow, len(Q))
        if len(wider) > len(last):
            yield wider, f"windows grown to {grow} times their length"
            last = wider


def _grown(windows: list[int], factor: int, N: int) -> list[int]:
    """Every contiguous run of `windows` extended on both sides to `factor` times its length."""
    out: set[int] = set()
    runs = np.split(np.asarray(windows), np.flatnonzero(np.diff(windows) > 1) + 1) if windows else []
    for run in runs:
        pad = (factor - 1) * len(run) // 2 + 1
        out.update(range(max(0, int(run[0]) - pad), min(N, int(run[-1]) + pad + 1)))
    return sorted(out)


def _free_samples(cont: ContinuationResult) -> np.ndarray:
    """The samples a window NLP re-solves: fallback ones and, where a joint limit holds the
    optimum (stationarity holds with respect to the bound), limit-held ones, which minimise
    the criterion directly too but are not fallback samples."""
    return np.array(sorted(set(cont.fallback) | set(cont.limited)), dtype=int)


def _window_message(windows: list[int]) -> str:
    return (f"joint steps above max_step at samples {_ranges(windows)} (square-root singularity or fold): the "
            "criterion is minimised there under the step bound")


def _lam_from(cont: ContinuationResult, form: Formulation) -> np.ndarray:
    # the KKT multipliers of the continuation are the multiplier form's lambda
    return cont.Z[:, form.n : form.n + form.n_lam]


def _task_error(problem: Problem, Q: np.ndarray) -> np.ndarray:
    e_pos, e_rot = problem.task_errors(Q)
    return np.maximum(e_pos, e_rot)


def _solve_levels(nlp, x0, fallback, problem: Problem, method: str, sides: dict[int, np.ndarray] | None = None,
                  first: NLPSolution | None = None) -> tuple[NLPSolution, np.ndarray]:
    """Lexicographic priorities: optimise level j with every earlier level bounded by its optimum.
    `first` is the top level's solution when it is already known (then only lower levels are solved)."""
    n_lv = nlp.n_levels
    bounds = np.full(n_lv, np.inf)
    # stationarity: the top level is a constraint (plus its criterion on fallback samples),
    # solved first with no level in the cost; minimize: level 1 is the first cost
    order = [None, *range(1, n_lv)] if method == "stationarity" else list(range(n_lv))
    sol = None
    if first is not None:
        order = order[1:]
        sol = first
        bounds[0] = _level_bound(first.integrals[0], problem.options.slack)
        x0 = nlp.pack(first.Q, first.Lam if nlp.n_lam else None)
    for j in order:
        c = np.zeros(n_lv)
        if j is not None:
            c[j] = 1.0
        sol = nlp.solve(x0, fallback, c, bounds, sides)
        if not sol.success:
            log.warning("level %s: %s", 1 if j is None else j + 1, sol.status)
        jj = 0 if j is None else j
        bounds[jj] = _level_bound(sol.integrals[jj], problem.options.slack)
        x0 = nlp.pack(sol.Q, sol.Lam if nlp.n_lam else None, sol.Slack)
    return sol, sol.integrals


def _classes(sm, Q: np.ndarray, P: np.ndarray, cont: ContinuationResult) -> list[str]:
    """Sample classes: those the continuation's sweeps found at samples the NLP left
    unchanged, the others classified here."""
    same = np.all(Q == cont.Q, axis=1)
    classes = [cont.classes.get(k) if same[k] else None for k in range(len(Q))]
    todo = [k for k, c in enumerate(classes) if c is None]
    if todo:
        for k, c in zip(todo, sm.classify(Q[todo], P[todo]), strict=True):
            classes[k] = c
    return classes


def _level_bound(best: float, slack: float) -> float:
    """How far a lower level may push an optimised level's integral up (relative slack)."""
    return best + slack * max(abs(best), 1e-12)


def _diagnose(problem, form, Q, task_error, sol, integrals, cont, times, messages, method) -> PlanResult:
    sm = form.stationarity
    P = problem.params
    if form.has_L:
        residual, rel = sm.residuals(Q)
        classes = _classes(sm, Q, P, cont)
    else:
        residual, rel = np.zeros((len(Q), 0)), np.zeros(len(Q))
        classes = ["none"] * len(Q)
    top = problem.levels[0]
    track = np.zeros((len(Q), len(top.directs)))
    if top.directs:
        for i, t in enumerate(top.directs):
            track[:, i] = t.bound.values(Q) - t.bound.target
    r = problem.robot
    active = (np.abs(Q - r.lower) < 1e-6) | (np.abs(Q - r.upper) < 1e-6)
    fallback = list(cont.fallback)
    if top.directs:
        tol = 1e-8 * np.maximum(1.0, np.abs(top.h_target))
        bad = np.flatnonzero((np.abs(track) > tol).any(axis=1))
        fallback = sorted(set(fallback) | set(bad.tolist()))
    result = PlanResult(
        problem=problem, Q=Q, status="optimal", solver_status=sol.status, iterations=sol.iterations,
        times=times, task_error=task_error, residual=residual, residual_rel=rel,
        tracking_error=track, sample_class=classes, fallback=fallback, switched=list(cont.optimiser_samples),
        active_limits=active, level_integrals=np.asarray(integrals), form=form.form, method=method,
        messages=messages,
    )
    if method == "stationarity":
        _stationary_ok(result)
    if result.fallback:
        result.status = "fallback"
        result.messages.append(
            f"the top-priority kinematic function could not be met exactly on {len(result.fallback)} sample(s) "
            f"({_ranges(result.fallback)}); met in the least-squares sense there")
    if result.worst_task_error > TASK_TOL:
        result.messages.append(f"worst task error {result.worst_task_error:.3g} exceeds {TASK_TOL:g}")
    return result
