"""Time parameterisation of a planned joint path: `time_plan` times a plan as its task says
(`toppra_law`: time-optimal under the limits; `path_law`: the path's own time law); every
trajectory is verified independently (`dynamics.verify`)."""

from planner.task.timing_limits import TimingLimits, timing_limits
from planner.timing.dynamics import Dynamics, verify
from planner.timing.path_law import path_timing
from planner.timing.plan import time_plan, trajectory_dip
from planner.timing.toppra_law import refined_grid, toppra_timing
from planner.timing.trajectory import MAX_TRAJECTORY_SAMPLES, TimedTrajectory, check_trajectory_size, within_bounds

__all__ = ["MAX_TRAJECTORY_SAMPLES", "Dynamics", "TimedTrajectory", "TimingLimits", "check_trajectory_size",
           "path_timing", "refined_grid", "time_plan", "timing_limits", "toppra_timing", "trajectory_dip", "verify",
           "within_bounds"]
