"""The limits a task's time law keeps: the task's values, else the robot file's, checked (what
`redplan check` and `redplan plan`, before planning, validate; `planner.timing` keeps them)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from planner.errors import InputError
from planner.model.robots import Robot
from planner.task.problem import Problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TimingLimits:
    velocity: np.ndarray  # rad/s or m/s per model joint; inf = none
    acceleration: np.ndarray
    torque: np.ndarray  # N m or N


def resolve_limits(robot: Robot, velocity, acceleration, torque, *, need_acceleration: bool) -> TimingLimits:
    """Limits in SI for the model joints: the task's values, else the URDF's.

    Timing limits are always SI (rad/s, rad/s^2, N m; m/s, m/s^2, N for prismatic
    joints), as URDFs and drive data sheets state them, whatever `angle_unit` says.
    """
    n = robot.n

    def vec(v, name: str, default: np.ndarray) -> np.ndarray:
        if v is None:
            return default.astype(float)
        a = np.asarray(v, dtype=float)
        if a.shape != (n,):
            raise InputError(f"expected {n} values, one per joint ({', '.join(robot.joint_names)}), got {a.size}",
                             field=f"timing.{name}")
        if np.any(~(a > 0)):
            raise InputError(f"limits must be positive, got {a.tolist()}", field=f"timing.{name}")
        return a

    vel = vec(velocity, "velocity_limit", robot.velocity_limit)
    acc = vec(acceleration, "acceleration_limit", np.full(n, np.inf))
    tau = vec(torque, "torque_limit", robot.effort_limit)
    if robot.massless_links and np.isfinite(tau).any():
        links = ", ".join(robot.massless_links)
        if torque is not None:
            raise InputError(f"torque limits need the links' masses, and the robot file gives none for {links} "
                             "(no <inertial>): add them, or leave timing.torque_limit out", field="timing.torque_limit")
        log.warning("%s: the robot file's effort limits are not checked: it gives no masses for %s", robot.name, links)
        tau = np.full(n, np.inf)
    if need_acceleration and not np.all(np.isfinite(acc)):
        raise InputError("TOPP-RA timing needs acceleration limits (the model has none): give "
                         f"{n} values", field="timing.acceleration_limit")
    if need_acceleration and not np.all(np.isfinite(vel)):
        raise InputError(f"the model has no velocity limits: give {n} values", field="timing.velocity_limit")
    return TimingLimits(vel, acc, tau)


def timing_limits(problem: Problem) -> TimingLimits | None:
    """The limits the problem's time law keeps (None where it has none), checked: what `redplan
    check` and `redplan plan` (before planning) validate."""
    tm = problem.task.timing
    if tm.method == "none" or problem.samples.N < 2:
        return None
    return resolve_limits(problem.robot, tm.velocity_limit, tm.acceleration_limit, tm.torque_limit,
                          need_acceleration=tm.method == "toppra")
