"""What the pipeline's steps hand on: the branch being planned and the solution so far.

A step takes the current `Solution` and returns a new one with the notes it adds
(`Stepped`); it never changes the solution it was given. `Run` is what every step
may use besides: the settings, the progress callback, and `plan`, the pipeline
itself, for a step that plans a sub-problem (the global comparison, a repeated
path's first run).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from planner.diagnostics import Note, PlanResult, StageTimes
from planner.planning.clear_starts import ClearStart
from planner.planning.planner import Planner, PlanSettings, Progress
from planner.solve.continuation import ContinuationResult
from planner.solve.initial import Candidate
from planner.solve.transcription import NLPSolution
from planner.solve.windows import joint_steps
from planner.task.problem import Problem


@dataclass(frozen=True)
class Branch:
    """A continuation along the path, the windows of its steps above max_step and the samples
    an obstacle holds."""

    cont: ContinuationResult
    windows: list[int]
    held_by_obstacle: list[int] = field(default_factory=list)
    held_by_tolerance: list[int] = field(default_factory=list)  # a bound of the tolerance region holds the optimum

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

    def holding(self, samples: np.ndarray | list[int]) -> Branch:
        """This branch with `samples` added to those an obstacle holds."""
        held = sorted(set(self.held_by_obstacle) | {int(k) for k in samples})
        return dataclasses.replace(self, held_by_obstacle=held)


@dataclass(frozen=True)
class Solution:
    """The plan as far as the pipeline has come. `origin`: the planner `plan` was asked for;
    `planner`: the one of the problem being planned (origin rebound to the chosen start)."""

    origin: Planner
    planner: Planner
    times: StageTimes = field(default_factory=StageTimes)
    notes: tuple[Note, ...] = ()
    candidates: tuple[Candidate, ...] = ()  # the starts, best first (a given start alone)
    cleared: ClearStart | None = None  # what keeping the margin did to the optimal start
    branch: Branch | None = None
    nlp: NLPSolution | None = None  # the current joint path with its solver's report
    free_nlp: NLPSolution | None = None  # the path before the obstacle pass
    continuation_error: np.ndarray | None = None  # N: the continuation's task error
    task_error: np.ndarray | None = None  # N: the accepted path's task error
    failure_name: str = "whole-path"  # how a failure report names the NLP of the solve stage
    result: PlanResult | None = None

    @property
    def problem(self) -> Problem:
        return self.planner.problem

    def need_branch(self) -> Branch:
        assert self.branch is not None, "the branch step runs before this one"
        return self.branch

    def need_nlp(self) -> NLPSolution:
        assert self.nlp is not None, "the solve step runs before this one"
        return self.nlp

    def need_result(self) -> PlanResult:
        assert self.result is not None, "the report step runs before this one"
        return self.result


class Stepped(NamedTuple):
    """A step's outcome: the new solution and the notes the step adds."""

    solution: Solution
    notes: tuple[Note, ...] = ()


class Run(NamedTuple):
    """What a step may use besides the solution."""

    settings: PlanSettings
    progress: Progress | None
    plan: Callable[[Planner, PlanSettings, Progress | None], PlanResult]


Step = Callable[[Solution, Run], Stepped]
