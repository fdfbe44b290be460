"""The path's own time law (`timing.method: path`): velocities and accelerations from a cubic
spline of the joint path over the path's time; violated limits are reported, not fixed."""

from __future__ import annotations

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics, verify
from planner.timing.tcp import FrameMotion, frame_uses
from planner.timing.trajectory import TimedTrajectory, check_trajectory_size, within_bounds

VERIFY_RTOL = tolerances.VERIFY_RTOL


def path_timing(robot: Robot, Q: np.ndarray, t_path: np.ndarray, limits: TimingLimits, *, dt: float,
                payload: float = 0.0) -> TimedTrajectory:
    from scipy.interpolate import CubicSpline

    dyn = Dynamics(robot, payload)
    check_trajectory_size(float(t_path[-1] - t_path[0]), dt)
    spline = CubicSpline(t_path, Q, axis=0)
    t = np.arange(t_path[0], t_path[-1], dt)
    if t_path[-1] - t[-1] > tolerances.SAME_TIME:
        t = np.append(t, t_path[-1])
    q, qd, qdd, held = within_bounds(robot, spline(t), spline(t, 1), spline(t, 2))
    tau, usage = verify(dyn, q, qd, qdd, limits)
    speed, _ = frame_uses(FrameMotion(robot), (), q, qd, qdd)
    notes = [Note(NoteKind.TIMING_LIMITS, f"the path's time law uses {k} up to {v:.3g} x its limit",
                  data={"limit": k, "ratio": v})
             for k, v in usage.items() if v > 1 + VERIFY_RTOL]
    return TimedTrajectory("path", t - t[0], q, qd, qdd, tau, limits, usage, notes=notes + held, tcp_speed=speed)
