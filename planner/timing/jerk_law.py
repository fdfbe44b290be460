"""The jerk-limited law's trajectory: solved (`planner.timing.jerk`), sampled every dt, verified
on the samples (the jerk also by finite differences of qdd on a denser re-evaluation), and
solved again with the broken limits tightened."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner import tolerances
from planner.errors import TimingError
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics
from planner.timing.jerk import DENSE, PathFunctions, Profile, smooth_start, solve_profile
from planner.timing.sampled import measured, sample_times
from planner.timing.tcp import FrameMotion
from planner.timing.trajectory import TimedTrajectory

VERIFY_RTOL = tolerances.VERIFY_RTOL
JERK_ROUNDS = 5  # NLP solves of one jerk-limited law (the first, then with broken limits tightened)
JERK_INTERVALS = 100  # equal time steps of the jerk profile (300 gave a 0.16 % shorter law in 4x the time)
JERK_MARGIN = 0.98  # the first solve's jerk limit as a share of the limit: between knots the jerk runs up to 2 % over
FRAME_MARGIN = 0.98  # and its frame limits' (the feed's too): between knots the frame's speed runs up to 2 % over;
# the feed, a process speed rather than a limit, is verified to within `tolerances.FEED_RTOL`


def jerk_limited(path: Any, robot: Robot, dyn: Dynamics, motion: FrameMotion, limits: TimingLimits,
                 optimal: TimedTrajectory, dt: float) -> tuple[TimedTrajectory, dict[str, np.ndarray]]:
    """The jerk-limited law along `path` under `limits` (its `jerk`, its target `duration`),
    started from the verified time-optimal law `optimal`."""
    assert limits.jerk is not None
    pf = PathFunctions(path, dyn, motion, float(optimal.grid_s[0]), float(optimal.grid_s[-1]))
    scale: dict[str, float] = {"jerk": JERK_MARGIN, **{k: FRAME_MARGIN for k, _ in limits.frame}}
    profile = None
    for _round in range(JERK_ROUNDS):
        lim = limits.scaled(scale)
        jerk = limits.jerk * scale.get("jerk", 1.0)
        profile = profile or smooth_start(pf, lim, jerk, dyn.V, JERK_INTERVALS, optimal.duration)
        profile = solve_profile(pf, lim, jerk, dyn.V, profile, limits.duration)
        timed, uses = jerk_trajectory(profile, path, robot, dyn, motion, limits, dt)
        over = {k: v for k, v in timed.usage.items() if v > 1 + (tolerances.FEED_RTOL if k == "feed" else VERIFY_RTOL)}
        if not over:
            timed.grid_s, timed.grid_sd = profile.s, profile.sd
            return timed, uses
        for k, v in over.items():
            scale[k] = scale.get(k, 1.0) * 0.995 / v
    raise TimingError(f"the jerk-limited law exceeds its limits after re-solving: {over}")


def jerk_trajectory(profile: Profile, path: Any, robot: Robot, dyn: Dynamics, motion: FrameMotion,
                    limits: TimingLimits, dt: float) -> tuple[TimedTrajectory, dict[str, np.ndarray]]:
    """The profile sampled every dt: q, qd, qdd, the jerk, tau, and every limit's use per sample
    (the jerk's peak use also from finite differences of qdd, `DENSE` times denser)."""
    assert limits.jerk is not None
    t = sample_times(profile.duration, dt)
    q, qd, qdd, jerk = _joint_motion(profile, path, t)
    timed, uses = measured("jerk-limited", t, q, qd, qdd, robot, dyn, motion, limits,
                           {"jerk": (np.abs(jerk) / limits.jerk).max(axis=1)}, jerk)
    timed.usage["jerk"] = max(timed.usage["jerk"], differenced_jerk(profile, path, dt / DENSE, limits.jerk))
    return timed, uses


def _joint_motion(profile: Profile, path: Any, t: np.ndarray) -> tuple[np.ndarray, ...]:
    s, sd, sdd, u = profile.at(t)
    s = np.clip(s, path.spline.x[0], path.spline.x[-1])  # on the path (Ipopt meets s_M = s_end to its tolerance)
    q1, q2, q3 = path(s, 1), path(s, 2), path.spline(s, 3)
    sd, sdd, u = sd[:, None], sdd[:, None], u[:, None]
    return path(s), q1 * sd, q1 * sdd + q2 * sd**2, q1 * u + 3 * q2 * sd * sdd + q3 * sd**3


def differenced_jerk(profile: Profile, path: Any, step: float, limit: np.ndarray) -> float:
    """The largest jerk use from central differences of qdd every `step` (independent of the
    closed form: it sees a jump of qdd that the formula would miss)."""
    t = np.arange(0.0, profile.duration, step)
    _, _, qdd, _ = _joint_motion(profile, path, t)
    fd = (qdd[2:] - qdd[:-2]) / (2 * step)
    return float((np.abs(fd) / limit).max(initial=0.0))
