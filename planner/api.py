"""The whole pipeline for one task file: task -> problem -> plan -> timed trajectory -> file.

Everything the command line does for `redplan plan` and `redplan check`, as
functions a script can call.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from planner import tolerances
from planner.diagnostics import Note, NoteKind, PlanResult
from planner.errors import ClearanceError
from planner.io.destination import check_destination
from planner.io.hdf5 import write_plan
from planner.io.planfile import read_plan
from planner.planning import plan
from planner.planning.start_cache import one_command
from planner.task.check import CheckReport, check, collision_parts  # noqa: F401 - the api's names
from planner.task.load import load_problem
from planner.task.problem import Problem
from planner.timing import TimedTrajectory, time_plan, timing_limits, trajectory_dip
from planner.timing.region import Excursion, region_excursion

log = logging.getLogger(__name__)


@dataclass
class Outcome:
    result: PlanResult
    timed: TimedTrajectory | None
    output: Path | None
    figure: Path | None


def default_output(problem: Problem, task_path: Path) -> Path:
    return problem.output or task_path.with_suffix(".h5")


REFINEMENTS = 2  # at most this many times the samples are doubled for the trajectory between samples


def plan_and_time(problem: Problem, *, progress: Callable[[str, int, int], None] | None = None,
                  verbose: bool = False) -> tuple[PlanResult, TimedTrajectory | None]:
    """The plan and its timed trajectory. Where the trajectory passes more than
    `tolerances.TRAJECTORY_CLEARANCE` inside the margin between two path samples, or leaves the
    tolerance region there by more than its chordal slack (`planner.timing.region`), the path
    is planned again with twice the samples (`Problem.resampled`: the same task with N samples,
    from the same start search's answer; at most `REFINEMENTS` times; a note says so). A
    trajectory that still comes too close is a ClearanceError (the samples alone are not the
    plan's safety); one that still leaves the region is kept, its note giving the excess."""
    with one_command():
        return _refined(problem, progress, verbose)


def _refined(problem: Problem, progress: Callable[[str, int, int], None] | None,
             verbose: bool) -> tuple[PlanResult, TimedTrajectory | None]:
    result = plan(problem, progress=progress, verbose=verbose)
    timed = time_plan(result)
    for _ in range(REFINEMENTS):
        why = between_samples(result, timed)
        if why is None:
            return result, timed
        N = 2 * problem.samples.N - 1
        log.info("%s; planning again with %d samples", why[0], N)
        problem = problem.resampled(N)
        result = plan(problem, progress=progress, verbose=verbose)
        note = Note(NoteKind.REFINED, f"planned with {N} samples: with half as many {why[0]}", (),
                    {**why[1], "samples": N})
        result = dataclasses.replace(result, notes=[*result.notes, note])
        timed = time_plan(result)
    dip = trajectory_dip(result, timed)
    if dip is not None:
        raise ClearanceError(f"the timed trajectory comes to {dip[0]:.4g} m between path samples, more than "
                             f"{tolerances.TRAJECTORY_CLEARANCE:g} m inside environment.margin "
                             f"({problem.margin:g} m), also with {problem.samples.N} samples",
                             pair="", distance=dip[0], time=dip[1])
    left = region_excursion(result)
    if left is not None:
        note = Note(NoteKind.REFINED, f"with {problem.samples.N} samples the joint path still {_left(left)}", (),
                    {**left._asdict(), "samples": problem.samples.N})
        result = dataclasses.replace(result, notes=[*result.notes, note])
    return result, timed


def between_samples(result: PlanResult, timed: TimedTrajectory | None) -> tuple[str, dict] | None:
    """Why the path must be planned with more samples (a sentence and the note's data), or None."""
    dip = trajectory_dip(result, timed)
    if dip is not None:
        return (f"the timed trajectory came to {dip[0]:.4g} m at t = {dip[1]:.4g} s, more than "
                f"{tolerances.TRAJECTORY_CLEARANCE:g} m inside environment.margin between samples",
                {"clearance": dip[0], "time": dip[1]})
    left = region_excursion(result)
    if left is not None:
        return f"the joint path {_left(left)}", left._asdict()
    return None


def _left(left: Excursion) -> str:
    return (f"leaves the tolerance region between samples by {left.excess:.3g} (m or rad) at t = {left.time:.4g} s, "
            f"more than its chordal error {left.chord:.3g} or {tolerances.TRAJECTORY_REGION:g}")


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
    timing_limits(problem)  # the time law's limits, checked before planning
    result, timed = plan_and_time(problem, progress=progress, verbose=verbose)
    write_plan(out, result, timed, force=force)
    fig = None
    if plot is not None:
        from planner.io.figures import plot_plan

        fig = plot_plan(read_plan(out), plot)
    return Outcome(result, timed, out, fig)
