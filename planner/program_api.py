"""The whole pipeline for a task file that holds a program: program -> plans of its runs and
joint moves -> one timed trajectory -> one plan file.

Each run is planned and timed like a single path (`planner.api.plan_and_time`'s refinement:
where its trajectory cuts into the margin or leaves the tolerance region between samples, the
run is planned again with its sample intervals halved); the joint moves are found between the
planned runs; the stretches are timed and joined (`planner.timing.program`). The joined
trajectory's clearance is measured on the collision geometry at every sample, joint moves
included: below the margin less `tolerances.TRAJECTORY_CLEARANCE` it is a ClearanceError
naming the segment.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner import tolerances
from planner.api import REFINEMENTS, between_samples
from planner.diagnostics import Note, NoteKind, PlanResult
from planner.errors import ClearanceError
from planner.io.destination import check_destination
from planner.io.program_file import write_program
from planner.planning import plan
from planner.planning.program import ProgramPlan, move_notes, plan_moves, shifted, table
from planner.task.problem import Problem
from planner.task.program import JointMove, Program, Run
from planner.timing import TimedTrajectory, timing_limits, trajectory_dip
from planner.timing.program import Stretch, joined, stretches_of_run, time_joint_move

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]


@dataclass
class ProgramOutcome:
    plan: ProgramPlan
    timed: TimedTrajectory | None
    rows: np.ndarray | None  # the program table's row of every trajectory sample
    output: Path | None
    figure: Path | None


def plan_and_time_program(program: Program, *, progress: Progress | None = None, verbose: bool = False
                          ) -> tuple[ProgramPlan, TimedTrajectory | None, np.ndarray | None]:
    """The planned program, its one trajectory and the table row of each trajectory sample."""
    runs, results, run_stretches = [], [], []
    for run in program.runs:
        run, result, stretches = _plan_run(run, progress, verbose)
        runs.append(run)
        results.append(result)
        run_stretches.append(stretches)
    rows = table(program, runs)
    moves, taken = plan_moves(program, runs, results)
    for k, (before, after) in enumerate(zip(results, taken, strict=True)):
        if after is not before:  # whole turns: the same poses, velocities, torques and clearances
            turns = after.Q[0] - before.Q[0]
            for st in run_stretches[k]:
                st.timed.q = st.timed.q + turns
    planned = ProgramPlan(program, runs, taken, moves, rows)
    planned.notes = [*(shifted(n, off) for res, off in zip(taken, planned.offsets, strict=True) for n in res.notes),
                     *move_notes(moves)]
    problem = _timed_problem(runs)
    if problem is None:
        return planned, None, None
    timed, which = _timed(planned, problem, run_stretches)
    _check_clearance(planned, timed, which)
    return planned, timed, which


def _plan_run(run: Run, progress: Progress | None, verbose: bool) -> tuple[Run, PlanResult, list[Stretch]]:
    """The run planned and its stretches timed (rows: the run's piece indices), with up to
    `REFINEMENTS` halvings of its sample intervals where the trajectory needs them."""
    refined: list[Note] = []
    for attempt in range(REFINEMENTS + 1):
        result = plan(run.problem, progress=progress, verbose=verbose)
        result = dataclasses.replace(result, notes=[*result.notes, *refined])
        limits = timing_limits(run.problem)
        if limits is None:  # no time law, or a point alone
            return run, result, []
        stretches = stretches_of_run(result, run.pieces, list(range(len(run.pieces))))
        _measure(run.problem, stretches)
        whole = joined(stretches, limits).timed
        why = between_samples(result, whole)
        if why is None or attempt == REFINEMENTS:
            return run, result, stretches
        run = run.refine(2)
        N = run.problem.samples.N
        log.info("%s; planning the run again with %d samples", why[0], N)
        refined.append(Note(NoteKind.REFINED, f"run of {run.pieces[0].name}: planned with {N} samples: with half as "
                            f"many {why[0]}", (), {**why[1], "samples": N}))
    raise AssertionError("unreachable")


def _timed(planned: ProgramPlan, problem: Problem, run_stretches: list[list[Stretch]]
           ) -> tuple[TimedTrajectory, np.ndarray]:
    """The program's stretches in order (joint moves timed with `problem`'s law), joined; the
    table row of every sample (the table lists each run's pieces, then each joint move, in the
    program's order)."""
    stretches: list[Stretch] = []
    row = k = m = 0
    for part in planned.program.parts:
        if isinstance(part, JointMove):
            stretches.append(time_joint_move(problem, part.name, planned.moves[m].Q, part.speed, row))
            _measure(problem, stretches[-1:])
            row, m = row + 1, m + 1
            continue
        stretches += [Stretch(st.timed, st.rows + row) for st in run_stretches[k]]
        row, k = row + len(planned.runs[k].pieces), k + 1
    limits = timing_limits(problem)
    assert limits is not None
    whole = joined(stretches, limits)
    return whole.timed, whole.rows


def _timed_problem(runs: list[Run]) -> Problem | None:
    """A run's problem whose time law the program's stretches keep (every run's is the task's;
    a point alone has none), None where the program is not timed."""
    return next((r.problem for r in runs if timing_limits(r.problem) is not None), None)


def _measure(problem: Problem, stretches: list[Stretch]) -> None:
    """Each stretch's clearance at every sample (coal on the collision geometry), where the task
    has obstacles or self-collision."""
    if problem.scene is not None:
        for st in stretches:
            st.timed.clearance = problem.scene.clearance(st.timed.q, remembered=False).distance


def _check_clearance(planned: ProgramPlan, timed: TimedTrajectory, which: np.ndarray) -> None:
    """A ClearanceError naming the segment where the joined trajectory passes too far inside the
    margin (`trajectory_dip`, the single path's rule)."""
    dip = trajectory_dip(planned.results[0], timed)
    if dip is None:
        return
    assert timed.clearance is not None
    name = planned.rows[int(which[int(np.argmin(timed.clearance))])].name
    margin = planned.results[0].problem.margin
    raise ClearanceError(f"the program's trajectory comes to {dip[0]:.4g} m in segment {name}, more "
                         f"than {tolerances.TRAJECTORY_CLEARANCE:g} m inside environment.margin ({margin:g} m)",
                         pair="", distance=dip[0], time=dip[1])


def run_program(task_path: Path, program: Program, *, output: str | Path | None = None,
                plot: str | Path | None = None, progress: Progress | None = None, verbose: bool = False,
                force: bool = False) -> ProgramOutcome:
    """Plan a program and write its plan (and figure); every destination checked first."""
    out = Path(output) if output is not None else (program.output or task_path.with_suffix(".h5"))
    check_destination(out, kind="plan", protect=[task_path], force=force,
                      field="--output" if output is not None else "output")
    if plot is not None:
        check_destination(plot, kind="figure", protect=[task_path, out], field="--plot")
    for run in program.runs:
        timing_limits(run.problem)
    planned, timed, which = plan_and_time_program(program, progress=progress, verbose=verbose)
    write_program(out, planned, timed, which, force=force)
    fig = None
    if plot is not None:
        from planner.io.figures import plot_plan
        from planner.io.planfile import read_plan

        fig = plot_plan(read_plan(out), plot)
    return ProgramOutcome(planned, timed, which, out, fig)
