"""A plan's time law as its task file's `timing` section says."""

from __future__ import annotations

import numpy as np

from planner import tolerances
from planner.diagnostics import PlanResult
from planner.task.problem import Problem
from planner.task.timing_limits import timing_limits
from planner.timing.path_law import path_timing
from planner.timing.toppra_law import toppra_timing
from planner.timing.trajectory import TimedTrajectory


def time_plan(result: PlanResult) -> TimedTrajectory | None:
    """Time-parameterise a `PlanResult` as its task file's `timing` section says; among obstacles
    with the trajectory's clearance at every time sample (measured on the collision geometry)."""
    timed = _time_plan(result)
    scene = result.problem.scene
    if timed is not None and scene is not None:
        timed.clearance = scene.clearance(timed.q).distance
    return timed


def trajectory_dip(result: PlanResult, timed: TimedTrajectory | None) -> tuple[float, float] | None:
    """Where the timed trajectory passes more than `tolerances.TRAJECTORY_CLEARANCE` inside the
    margin between path samples: (its smallest clearance [m], its time [s]); None where it does not."""
    if timed is None or timed.clearance is None or not len(timed.clearance):
        return None
    k = int(np.argmin(timed.clearance))
    if timed.clearance[k] >= result.problem.margin - tolerances.TRAJECTORY_CLEARANCE:
        return None
    return float(timed.clearance[k]), float(timed.t[k])


def task_payload(pr: Problem) -> float:
    """The point mass [kg] at the task frame the time law's dynamics carry: timing.payload, else
    the payload_gravity criterion's mass, else none."""
    if pr.task.timing.payload is not None:
        return pr.task.timing.payload
    return next((float(t.bound.criterion.values["mass"]) for lv in pr.levels for t in lv.objectives
                 if t.bound.name == "payload_gravity"), 0.0)


def _time_plan(result: PlanResult) -> TimedTrajectory | None:
    pr = result.problem
    tm = pr.task.timing
    limits = timing_limits(pr)
    if limits is None:
        return None
    payload = task_payload(pr)
    if tm.method == "path":
        return path_timing(pr.robot, result.Q, pr.samples.t, limits, dt=tm.dt, payload=payload)
    return toppra_timing(pr.robot, result.Q, pr.samples.s, pr.samples.t, limits, dt=tm.dt, payload=payload,
                         gridpoints=tm.gridpoints)
