"""The whole pipeline for one task file: task -> problem -> plan -> timed trajectory -> file.

Everything the command line does for `redplan plan` and `redplan check`, as
functions a script can call.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from planner.diagnostics import PlanResult
from planner.io.destination import check_destination
from planner.io.hdf5 import write_plan
from planner.io.planfile import read_plan
from planner.planning import plan
from planner.task.load import load_problem
from planner.task.problem import Problem
from planner.timing import TimedTrajectory, time_plan

log = logging.getLogger(__name__)


@dataclass
class Outcome:
    result: PlanResult
    timed: TimedTrajectory | None
    output: Path | None
    figure: Path | None


def default_output(problem: Problem, task_path: Path) -> Path:
    return problem.output or task_path.with_suffix(".h5")


def run(task_path: str | Path, *, output: str | Path | None = None, samples: int | None = None,
        plot: str | Path | None = None, progress: Callable[[str, int, int], None] | None = None,
        verbose: bool = False, problem: Problem | None = None, force: bool = False) -> Outcome:
    """Plan one task file and write its plan (and figure). Raises PlannerError subclasses.

    Every destination is checked before any planning (`planner.io.destination`): the task
    file itself is never replaced, nor a file that is not a plan unless `force`."""
    task_path = Path(task_path)
    problem = problem or load_problem(task_path, samples=samples)
    out = Path(output) if output is not None else default_output(problem, task_path)
    check_destination(out, kind="plan", protect=[task_path], force=force,
                      field="--output" if output is not None else "output")
    if plot is not None:
        check_destination(plot, kind="figure", protect=[task_path, out], field="--plot")
    result = plan(problem, progress=progress, verbose=verbose)
    timed = time_plan(result)
    write_plan(out, result, timed, force=force)
    fig = None
    if plot is not None:
        from planner.io.figures import plot_plan

        fig = plot_plan(read_plan(out), plot)
    return Outcome(result, timed, out, fig)
