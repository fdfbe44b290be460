"""The limits a task's time law keeps: the task's values, else the robot file's, checked (what
`redplan check` and `redplan plan`, before planning, validate; `planner.timing` keeps them)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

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
    # task frame limits (kind, SI): tcp_speed, tcp_angular_speed, tcp_acceleration, feed
    frame: tuple[tuple[str, float], ...] = ()
    duration: float | None = None  # s: the target duration of the law
    jerk: np.ndarray | None = None  # rad/s^3 or m/s^3 per model joint: a jerk-limited law

    def scaled(self, scale: dict[str, float]) -> TimingLimits:
        """Every limit (the feed too) times its kind's factor in `scale` (1 where absent)."""
        return TimingLimits(self.velocity * scale.get("velocity", 1.0),
                            self.acceleration * scale.get("acceleration", 1.0), self.torque * scale.get("torque", 1.0),
                            tuple((k, v * scale.get(k, 1.0)) for k, v in self.frame), self.duration, self.jerk)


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
    joints = resolve_limits(problem.robot, tm.velocity_limit, tm.acceleration_limit, tm.torque_limit,
                            need_acceleration=tm.method == "toppra")
    a = np.pi / 180 if problem.task.angle_unit == "deg" else 1.0
    given = {"tcp_speed": tm.tcp_speed, "tcp_angular_speed": None if tm.tcp_angular_speed is None else
             tm.tcp_angular_speed * a, "tcp_acceleration": tm.tcp_acceleration, "feed": tm.feed}
    frame = tuple((k, float(v)) for k, v in given.items() if v is not None)
    jerk = None
    if tm.jerk_limit is not None:
        jerk = np.asarray(tm.jerk_limit, dtype=float)
        n = problem.robot.n
        if jerk.shape != (n,) or not np.all(jerk > 0):
            raise InputError(f"expected {n} positive values, one per joint ({', '.join(problem.robot.joint_names)}), "
                             f"got {jerk.tolist()}", field="timing.jerk_limit")
    asked = [k for k, _ in frame] + [k for k, v in (("duration", tm.duration), ("jerk_limit", jerk)) if v is not None]
    for key in asked:
        if tm.method != "toppra":
            raise InputError(f"needs timing.method: toppra (got {tm.method})", field=f"timing.{key}")
    if tm.feed is not None and tm.duration is not None:
        raise InputError("a feed and a target duration exclude each other (the feed decides the duration)",
                         field="timing.duration")
    if tm.feed is not None and tm.tcp_speed is not None and tm.feed > tm.tcp_speed:
        raise InputError(f"the feed {tm.feed:g} m/s is above timing.tcp_speed {tm.tcp_speed:g} m/s",
                         field="timing.feed")
    return replace(joints, frame=frame, duration=tm.duration, jerk=jerk)
