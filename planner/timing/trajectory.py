"""The timed trajectory: samples every `dt` of a time law along the planned joint path, with the
largest use of every limit, and the rules every time law's samples keep (within the joint
limits; a bounded size)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.diagnostics import Note, NoteKind
from planner.errors import InputError
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits

MAX_TRAJECTORY_SAMPLES = 500_000  # K x n x 5 float arrays in memory and in the plan file


@dataclass
class TimedTrajectory:
    method: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    limits: TimingLimits
    usage: dict[str, float]  # largest |use| / limit per kind
    grid_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    grid_sd: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: list[Note] = field(default_factory=list)
    clearance: np.ndarray | None = None  # m, at every sample of t, where the task has obstacles
    tcp_speed: np.ndarray | None = None  # m/s: the task frame's speed at every sample of t
    jerk: np.ndarray | None = None  # rad/s^3 | m/s^3 at every sample of t, where the law limits it

    @property
    def messages(self) -> list[str]:
        return [str(n) for n in self.notes]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def peak_torque_ratio(self) -> float:
        return self.usage.get("torque", float("nan"))


def within_bounds(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Note]]:
    """The trajectory's samples within the joint limits: the interpolating spline through path
    samples held at a limit overshoots it between them (by up to about 1e-3 rad); there the
    joint is held at the limit (q the bound, qd = qdd = 0). A note gives the largest overshoot."""
    lo, hi = robot.bounds.lower, robot.bounds.upper
    over = np.maximum(q - hi, lo - q)
    bad = over > 0
    if not bad.any():
        return q, qd, qdd, []
    q, qd, qdd = np.clip(q, lo, hi), np.where(bad, 0.0, qd), np.where(bad, 0.0, qdd)
    joints = [robot.joint_names[j] for j in np.flatnonzero(bad.any(axis=0))]
    note = Note(NoteKind.HELD_AT_LIMIT, f"the interpolated trajectory passed the limits of {', '.join(joints)} by up "
                f"to {float(over.max()):.3g} (rad|m) between path samples; held at the limit there",
                (), {"largest": float(over.max()), "samples": int(bad.any(axis=1).sum()), "joints": joints})
    return q, qd, qdd, [note]


def check_trajectory_size(duration: float, dt: float) -> None:
    """Refuse, before allocating, a trajectory of more than `MAX_TRAJECTORY_SAMPLES` samples."""
    count = duration / dt
    if count > MAX_TRAJECTORY_SAMPLES:
        raise InputError(f"a {duration:.6g} s trajectory sampled every {dt:g} s has {count:.3g} samples; at most "
                         f"{MAX_TRAJECTORY_SAMPLES} (raise timing.dt to at least "
                         f"{duration / MAX_TRAJECTORY_SAMPLES:.3g} s)", field="timing.dt")
