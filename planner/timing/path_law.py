"""The path's own time law (`timing.method: path`): velocities and accelerations from a cubic
spline of the joint path over the path's time; violated limits are reported, not fixed."""

from __future__ import annotations

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics
from planner.timing.sampled import measured, sample_times
from planner.timing.tcp import FrameMotion
from planner.timing.trajectory import TimedTrajectory

VERIFY_RTOL = tolerances.VERIFY_RTOL


def path_timing(robot: Robot, Q: np.ndarray, t_path: np.ndarray, limits: TimingLimits, *, dt: float,
                payload: float = 0.0) -> TimedTrajectory:
    from scipy.interpolate import CubicSpline

    dyn = Dynamics(robot, payload)
    spline = CubicSpline(t_path, Q, axis=0)
    t = t_path[0] + sample_times(float(t_path[-1] - t_path[0]), dt)
    timed, _ = measured("path", t - t[0], spline(t), spline(t, 1), spline(t, 2), robot, dyn, FrameMotion(robot),
                        limits)
    timed.notes = [Note(NoteKind.TIMING_LIMITS, f"the path's time law uses {k} up to {v:.3g} x its limit",
                        data={"limit": k, "ratio": v})
                   for k, v in timed.usage.items() if v > 1 + VERIFY_RTOL] + timed.notes
    return timed
