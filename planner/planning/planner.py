"""The objects built for one problem, kept while the problem lives.

A `Planner` owns the problem's formulation (the per-sample symbolic functions and
their numeric twins), the per-sample solver, the Newton sweep and the NLPs, so
planning the same problem again costs only evaluations. It plans nothing itself:
`plan` runs the pipeline (`planner.planning.pipeline`) on it. Sub-problems (the
problem rebound to a start, a stretch of the path, the global search of the same
task) are made by `Problem`'s constructors and get planners that share these
functions (`related`).
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner.errors import InputError, UnknownNameError
from planner.numerics.codegen import compiled
from planner.solve.active_set import region_continuation
from planner.solve.constraints import (
    Clearance,
    Inequality,
    JointLimits,
    constraints_of,
    joint_limits_of,
    stacked_sample_rows,
)
from planner.solve.continuation import ContinuationResult, continuation
from planner.solve.formulation import Formulation
from planner.solve.initial import START_SEARCHES, StartSearch
from planner.solve.newton import NewtonSweep
from planner.solve.sample import SampleSolver
from planner.solve.transcription import NLPSolution, WholePathNLP, WindowNLP, build_nlp, build_window_nlp
from planner.task.problem import Problem

Progress = Callable[[str, int, int], None]
SOLVE_STAGE_NAMES = ("square", "windows", "whole-path")  # `planner.planning.solve`'s stages


class SweepKey(NamedTuple):
    pass


class WindowKey(NamedTuple):
    samples: int
    verbose: bool
    clearance: bool = False  # with the clearance constraint
    rows: object = None  # its cover rows (`planner.planning.avoidance`), None for a planar arm's capsules
    region: bool = False  # with the tolerance region's bounds


class WholePathKey(NamedTuple):
    samples: int
    method: str
    verbose: bool
    clearance: bool = False  # as WindowKey
    rows: object = None
    region: bool = False


@dataclass(frozen=True)
class PlanSettings:
    """How a plan runs (not what it plans: that is the problem)."""

    verbose: bool = False  # solver output
    widen_windows: bool = True  # a window NLP that cannot spread a jump is solved again over wider windows
    stages: tuple[str, ...] = SOLVE_STAGE_NAMES  # solve stages tried in order

    def __post_init__(self) -> None:
        for name in self.stages:
            if name not in SOLVE_STAGE_NAMES:
                raise UnknownNameError("solve stage", name, list(SOLVE_STAGE_NAMES), field="stages")
        if "whole-path" not in self.stages:
            raise InputError("the whole-path stage must be among the stages (it always applies)", field="stages")


class Planner:
    """Every object built for one problem."""

    def __init__(self, problem: Problem, formulation: Formulation | None = None) -> None:
        """`formulation`: the functions of the same problem under other coefficients, to share."""
        self.problem = problem
        self.formulation = formulation.rebound(problem) if formulation is not None else Formulation(problem)
        self._rebound: dict[bytes, Planner] = {}

    # ---- planners of related problems, sharing these functions -----------------------------
    def related(self, problem: Problem) -> Planner:
        """A planner of `problem`, a problem of the same structure (a stretch of this path, other
        options), sharing this planner's functions."""
        return Planner(problem, self.formulation)

    def rebound(self, q0: np.ndarray) -> Planner:
        """The planner of this problem with scales and targets referred to q0 (kept for the next
        plan). It shares every function built here: the coefficients are parameters; only a
        criterion whose expression follows the start (a posture without a reference) needs
        functions of its own."""
        key = np.asarray(q0, dtype=float).tobytes()
        if key not in self._rebound:
            shared = None if self.problem.structure_follows_start else self.formulation
            self._rebound[key] = Planner(self.problem.rebound(q0), shared)
        return self._rebound[key]

    @cached_property
    def global_planner(self) -> Planner:
        """This problem under `redundancy.search: global`."""
        return self.related(self.problem.with_search("global"))

    @cached_property
    def first_cycle(self) -> Planner:
        """The planner of a repeated path's first run."""
        return self.related(self.problem.first_cycle())

    # ---- built once per planner -------------------------------------------------------------
    @cached_property
    def solver(self) -> SampleSolver:
        return SampleSolver(self.formulation)

    @property
    def sweep(self) -> NewtonSweep:
        form = self.formulation
        return form.built(SweepKey(), lambda: NewtonSweep(form))

    @cached_property
    def constraints(self) -> tuple[Inequality, ...]:
        """The problem's inequality constraints (`planner.solve.constraints.constraints_of`)."""
        return constraints_of(self.problem)

    @property
    def joint_limits(self) -> JointLimits:
        return joint_limits_of(self.constraints)

    def window_nlp(self, samples: int, verbose: bool = False, clearance: Clearance | None = None,
                   rows: object = None) -> WindowNLP:
        """The window NLP over `samples` free samples, with the clearance constraint where given
        (`rows`: its key) and the tolerance region's bounds (where the path has one)."""
        form = self.formulation
        inequalities = self._inequalities(clearance, True)  # a window has no optimality rows
        region = any(c.sample_rows() is not None for c in inequalities)
        nlp = form.built(WindowKey(samples, verbose, clearance is not None, rows, region), lambda: build_window_nlp(
            form, samples, verbose=verbose, inequalities=inequalities))
        return nlp if nlp.form is form else dataclasses.replace(nlp, form=form)  # this planner's numbers

    def whole_path_nlp(self, samples: int, method: str, verbose: bool = False, clearance: Clearance | None = None,
                       rows: object = None, region: bool = False) -> WholePathNLP:
        form = self.formulation
        inequalities = self._inequalities(clearance, region)
        region = any(c.sample_rows() is not None for c in inequalities)
        nlp = form.built(WholePathKey(samples, method, verbose, clearance is not None, rows, region), lambda: build_nlp(
            form, samples, method=method, verbose=verbose, inequalities=inequalities))
        return nlp if nlp.form is form else dataclasses.replace(nlp, form=form)

    def _inequalities(self, clearance: Clearance | None, region: bool = False) -> tuple[Inequality, ...]:
        """The NLPs' constraints: the problem's boxes (joint limits); the obstacle pass's clearance
        rows where given, with the tolerance region's bounds (and those alone where `region`).
        The solve stage's NLPs have neither: the tolerance step follows (its stationarity rows
        are the exact rows' own)."""
        boxes = tuple(c for c in self.constraints if c.box() is not None)
        sampled = tuple(c for c in self.constraints if c.sample_rows() is not None) if (
            region or clearance is not None) else ()
        return (*boxes, *sampled) if clearance is None else (*boxes, clearance, *sampled)

    def compiled(self, key: object, build: Callable[[], ca.Function]) -> ca.Function:
        """A function compiled once per structure (`Formulation.built`)."""
        return self.formulation.built(key, lambda: compiled(build()))

    # ---- work along a path --------------------------------------------------------------------
    def continuation(self, q_first: np.ndarray, *, progress: Callable[[int], None] | None = None,
                     sweeps: bool = True) -> ContinuationResult:
        """The continuation along the path from q_first; with a tolerance region (one level,
        stationarity), the one that holds its active bounds (`region_continuation`)."""
        region = stacked_sample_rows(self.constraints)
        pr = self.problem
        if region is not None and pr.options.method == "stationarity" and len(pr.levels) == 1:
            return region_continuation(self.solver, region, q_first, progress=progress)
        return continuation(self.solver, self.sweep, q_first, progress=progress, sweeps=sweeps)

    def initial_search(self, *, starts: int | None = None, seed: int = 0,
                       progress: Progress | None = None) -> StartSearch:
        """`initial: optimal`'s multi-start search at s_0 (`planner.solve.initial`)."""
        search = START_SEARCHES[self.problem.options.start_search]
        return search(self.solver, starts=starts or self.problem.options.starts, seed=seed, progress=progress)

    def initial_optimum(self, *, starts: int | None = None, seed: int = 0) -> np.ndarray:
        """The top criterion's best optimum at s_0 (model coordinates)."""
        return self.initial_search(starts=starts, seed=seed).q

    def task_error(self, Q: np.ndarray) -> np.ndarray:
        e_pos, e_rot = self.problem.task_errors(Q)
        return np.maximum(e_pos, e_rot)

    def top_sum(self, Q: np.ndarray) -> float:
        """The top level's criterion summed over the samples of Q, in this problem's scales."""
        return float(np.sum(self.formulation.top_costs(Q, self.problem.params)))

    def integrals(self, Q: np.ndarray) -> np.ndarray:
        """The NLP's level integrals I_j at Q (lower levels include their tracking residuals)."""
        form = self.formulation
        ds = 1.0 / max(len(Q) - 1, 1)
        out = []
        P = self.problem.params
        for j, f in enumerate(form.level_functions):
            L, h = form.mapped(f, len(Q))(Q.T, P.T)
            out.append((L.sum() + (np.sum(h**2) if j else 0.0)) * ds)
        return np.array(out)

    def continuation_solution(self, cont: ContinuationResult) -> NLPSolution:
        """The continuation as a solution of the NLP (a square system it solved)."""
        form, N = self.formulation, len(cont.Q)
        return NLPSolution(cont.Q, cont.Z[:, form.n : form.n + form.n_lam], np.zeros((N, 0)),
                           "Square_System_Solved_By_Continuation", True, 0, 0.0, float("nan"),
                           self.integrals(cont.Q))

    def with_integrals(self, sol: NLPSolution, Q: np.ndarray | None = None) -> NLPSolution:
        """`sol` (at Q where given) with its level integrals evaluated there."""
        Q = sol.Q if Q is None else Q
        return dataclasses.replace(sol, Q=Q, integrals=self.integrals(Q))


_PLANNERS: weakref.WeakKeyDictionary[Problem, Planner] = weakref.WeakKeyDictionary()


def planner_for(problem: Problem) -> Planner:
    """The planner of `problem`, built on first use and kept while the problem lives."""
    if problem not in _PLANNERS:
        _PLANNERS[problem] = Planner(problem)
    return _PLANNERS[problem]

