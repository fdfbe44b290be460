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


def sample_times(duration: float, dt: float) -> np.ndarray:
    """Every `dt` from 0, and the law's end (a trajectory of bounded size: `check_trajectory_size`)."""
    check_trajectory_size(duration, dt)
    t = np.arange(0.0, duration, dt)
    return np.append(t, duration) if duration - t[-1] > tolerances.SAME_TIME else t


def measured(method: str, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, robot: Robot,
             dyn: Dynamics, motion: FrameMotion, limits: TimingLimits,
             extra_uses: dict[str, np.ndarray] | None = None, jerk: np.ndarray | None = None
             ) -> tuple[TimedTrajectory, dict[str, np.ndarray]]:
    """The samples within the joint limits, verified: the trajectory and every limit's use at
    every sample (`extra_uses`: those of limits measured by the caller)."""
    q, qd, qdd, held = within_bounds(robot, q, qd, qdd)
    tau, uses = joint_uses(dyn, q, qd, qdd, limits)
    speed, frame = frame_uses(motion, tuple(FrameLimit(k, v) for k, v in limits.frame), q, qd, qdd)
    uses.update(frame)
    uses.update(extra_uses or {})
    usage = {k: float(u.max(initial=0.0)) for k, u in uses.items()}
    return TimedTrajectory(method, t, q, qd, qdd, tau, limits, usage, notes=held, tcp_speed=speed, jerk=jerk), uses


def sampled(law: Any, stretch: float, robot: Robot, dyn: Dynamics, motion: FrameMotion, limits: TimingLimits,
            dt: float) -> tuple[TimedTrajectory, dict[str, np.ndarray]]:
    """TOPP-RA's `law` slowed by `stretch` (t' = stretch t: the same path, qd / stretch, qdd /
    stretch^2) sampled every `dt`, within the joint limits, verified: the trajectory and every
    limit's use at every sample."""
    t = sample_times(float(law.duration) * stretch, dt)
    tl = np.minimum(t / stretch, float(law.duration))
    return measured("toppra", t, law(tl), law(tl, 1) / stretch, law(tl, 2) / stretch**2, robot, dyn, motion, limits)
