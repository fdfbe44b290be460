"""`redplan check`: every validation `redplan plan` makes before planning, and what the task
file derived (the robot's chain, locks, limits and their sources, collision geometry), without
the planner's solvers or the plan files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from planner.errors import InputError
from planner.model.robots import Robot
from planner.task.load import holds_program, load_problem, load_program
from planner.task.problem import Problem
from planner.task.program import Program
from planner.task.timing_limits import TimingLimits, timing_limits


@dataclass(frozen=True)
class CheckReport:
    """What `redplan check` derived from a task file: the problem, the limits its time law keeps,
    and the robot's collision geometry per link (names of its parts; empty for a robot with none)."""

    problem: Problem  # a program's: its first run's
    timing: TimingLimits | None
    geometry: dict[str, list[str]]
    program: Program | None = None


def check(task_path: str | Path) -> CheckReport:
    """Every validation `run` makes before planning, on a task file; raises as `run` would."""
    if holds_program(task_path):
        program = load_program(Path(task_path))
        for run in program.runs:
            timing_limits(run.problem)
        first = program.first
        return CheckReport(first, timing_limits(first), collision_parts(first.robot), program)
    problem = load_problem(Path(task_path))
    return CheckReport(problem, timing_limits(problem), collision_parts(problem.robot))


def collision_parts(robot: Robot) -> dict[str, list[str]]:
    """The robot's collision geometry: link (joint) name -> its geometry objects (built-in arms:
    their capsules)."""
    import pinocchio as pin

    from planner.model.robotfile import file_geometry

    if robot.source is None:
        return {j.name: ["capsule"] for j in robot.joints}
    try:
        geom = file_geometry(robot, pin.GeometryType.COLLISION)
    except InputError as exc:  # needed only among obstacles, where building the problem reports it
        return {"(unreadable)": [exc.message]}
    out: dict[str, list[str]] = {}
    for g in geom.geometryObjects:
        out.setdefault(robot.model.names[g.parentJoint], []).append(g.name)
    return out
