"""A time law sampled for the plan file: every `dt`, within the joint limits, with every limit's
use measured on the samples themselves (joint limits from Pinocchio's inverse dynamics, frame
limits from Pinocchio's frame velocity and acceleration)."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner import tolerances
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics, joint_uses
from planner.timing.tcp import FrameLimit, FrameMotion, frame_uses
from planner.timing.trajectory import TimedTrajectory, check_trajectory_size, within_bounds


def sampled(law: Any, stretch: float, robot: Robot, dyn: Dynamics, motion: FrameMotion, limits: TimingLimits,
            dt: float) -> tuple[TimedTrajectory, dict[str, np.ndarray]]:
    """TOPP-RA's `law` slowed by `stretch` (t' = stretch t: the same path, qd / stretch, qdd /
    stretch^2) sampled every `dt`, within the joint limits, verified: the trajectory and every
    limit's use at every sample."""
    duration = float(law.duration) * stretch
    check_trajectory_size(duration, dt)
    t = np.arange(0.0, duration, dt)
    if duration - t[-1] > tolerances.SAME_TIME:
        t = np.append(t, duration)
    tl = np.minimum(t / stretch, float(law.duration))
    q, qd, qdd, held = within_bounds(robot, law(tl), law(tl, 1) / stretch, law(tl, 2) / stretch**2)
    tau, uses = joint_uses(dyn, q, qd, qdd, limits)
    speed, frame = frame_uses(motion, tuple(FrameLimit(k, v) for k, v in limits.frame), q, qd, qdd)
    uses.update(frame)
    usage = {k: float(u.max(initial=0.0)) for k, u in uses.items()}
    return TimedTrajectory("toppra", t, q, qd, qdd, tau, limits, usage, notes=held, tcp_speed=speed), uses
