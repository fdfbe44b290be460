"""A program's timing: one trajectory for the whole job.

The program is cut into *stretches* timed one after the other, each at rest at both ends
(a point segment is where its neighbours meet, at rest; alone in its run it has no stretch):
a run's segments joined without a blend are separate stretches (the tool stops at the join),
segments joined by a blend share one (the tool passes the corner without stopping), and every
joint move is one. Each stretch has the task's limits and its own speed: a Cartesian segment's
`speed` is its feed (`timing.feed` on that stretch; the smallest of a blended stretch's), an
approach's, retreat's or joint move's `speed` a TCP speed limit. The stretches' trajectories
are joined end to start (the shared configuration once, times continued; their clearances too,
where measured), and every sample of the result carries the index of the program segment it
belongs to.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.diagnostics import PlanResult
from planner.task.problem import Problem
from planner.task.program import Piece
from planner.task.timing_limits import TimingLimits, timing_limits
from planner.timing.path_law import path_timing
from planner.timing.plan import task_payload
from planner.timing.toppra_law import grid_times, toppra_timing
from planner.timing.trajectory import TimedTrajectory


class Stretch(NamedTuple):
    """A timed stretch: its trajectory (time from 0) and the row of the program table each sample
    belongs to."""

    timed: TimedTrajectory
    rows: np.ndarray


def stretches_of_run(result: PlanResult, pieces: tuple[Piece, ...], rows: list[int]) -> list[Stretch]:
    """The run's stretches: its pieces grouped at the joins that are not blended. `rows[i]` is
    piece i's row in the program table."""
    out: list[Stretch] = []
    start = 0
    for i, piece in enumerate(pieces):
        if piece.blend > 0 and i + 1 < len(pieces):
            continue
        group = list(range(start, i + 1))
        if pieces[group[-1]].last > pieces[group[0]].first:  # a point alone is the join of its neighbours
            out.append(_time_group(result, pieces, group, rows))
        start = i + 1
    return out


def _limits(problem: Problem, speed: float | None, feed: bool) -> TimingLimits | None:
    base = timing_limits(problem)
    if base is None or speed is None:
        return base
    kind = "feed" if feed else "tcp_speed"
    frame = tuple((k, v) for k, v in base.frame if k != kind) + ((kind, float(speed)),)
    return dataclasses.replace(base, frame=frame)


def _time_group(result: PlanResult, pieces: tuple[Piece, ...], group: list[int], rows: list[int]) -> Stretch:
    pr = result.problem
    a, b = pieces[group[0]].first, pieces[group[-1]].last
    speeds = [v for g in group if (v := pieces[g].speed) is not None]
    process = all(pieces[g].kind == "path" for g in group)
    limits = _limits(pr, min(speeds) if speeds else None, feed=process)
    Q, s, t = result.Q[a:b + 1], pr.samples.s[a:b + 1], pr.samples.t[a:b + 1]
    timed = _timed(pr, Q, s, t, limits)
    # the path sample each trajectory sample is at (the law's path parameter), hence its piece
    s_t = _path_parameter(timed, s, t)
    ends = np.array([pr.samples.s[pieces[g].last] for g in group])
    which = np.minimum(np.searchsorted(ends, s_t, side="left"), len(group) - 1)
    _labelled(timed, " + ".join(pieces[g].name for g in group))
    return Stretch(timed, np.asarray([rows[group[k]] for k in which], dtype=np.int64))


def _labelled(timed: TimedTrajectory, label: str) -> None:
    """The time law's notes say which stretch they are of (their times count from its start)."""
    timed.notes = [dataclasses.replace(n, text=f"{label}: {n.text}", data={**n.data, "stretch": label})
                   for n in timed.notes]


def _timed(pr: Problem, Q: np.ndarray, s: np.ndarray, t: np.ndarray, limits: TimingLimits | None
           ) -> TimedTrajectory:
    tm = pr.task.timing
    if limits is None:
        raise ValueError("a program's timing needs a time law (timing.method toppra or path)")
    payload = task_payload(pr)
    if tm.method == "path":
        return path_timing(pr.robot, Q, t, limits, dt=tm.dt, payload=payload)
    return toppra_timing(pr.robot, Q, s, t, limits, dt=tm.dt, payload=payload, gridpoints=tm.gridpoints)


def _path_parameter(timed: TimedTrajectory, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """s at every trajectory sample: from the path's own time (method path) or from the
    time-optimal law's grid (constant path acceleration between grid points)."""
    if timed.method == "path" or len(timed.grid_s) < 2:
        return np.interp(timed.t, t - t[0], s)
    ts = grid_times(timed.grid_s, timed.grid_sd)
    return np.interp(timed.t, ts * (timed.duration / max(float(ts[-1]), tolerances.TINY)), timed.grid_s)


def time_joint_move(problem: Problem, name: str, Q: np.ndarray, speed: float | None, row: int) -> Stretch:
    """A joint move's stretch: its configurations as a path parameterised by joint arc length."""
    steps = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    s = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(Q))
    limits = _limits(problem, speed, feed=False)
    if limits is not None:  # a feed is a process speed: not the free move's
        limits = dataclasses.replace(limits, frame=tuple((k, v) for k, v in limits.frame if k != "feed"))
    timed = _timed(problem, Q, s, s * max(problem.samples.t[-1] - problem.samples.t[0], 1.0), limits)
    _labelled(timed, name)
    return Stretch(timed, np.full(len(timed.t), row, dtype=np.int64))


def joined(stretches: list[Stretch], base: TimingLimits) -> Stretch:
    """The stretches one after the other: each starts where the previous ends (the shared
    configuration, at rest, once), its times continued."""
    parts = [st.timed for st in stretches]
    starts = np.cumsum([0.0] + [p.t[-1] for p in parts[:-1]])

    def cat(arrays: list[np.ndarray]) -> np.ndarray:
        return np.concatenate([arrays[0]] + [a[1:] for a in arrays[1:]])

    def field(name: str) -> np.ndarray | None:
        arrays = [getattr(p, name) for p in parts]
        return None if any(a is None for a in arrays) else cat(arrays)

    usage: dict[str, float] = {}
    for p in parts:
        for k, v in p.usage.items():
            usage[k] = max(usage.get(k, 0.0), v)
    q, qd, qdd, tau = (cat([getattr(p, k) for p in parts]) for k in ("q", "qd", "qdd", "tau"))
    whole = TimedTrajectory(parts[0].method, cat([p.t + t0 for p, t0 in zip(parts, starts, strict=True)]), q, qd,
                            qdd, tau, base, usage, notes=[n for p in parts for n in p.notes],
                            clearance=field("clearance"), tcp_speed=field("tcp_speed"), jerk=field("jerk"))
    return Stretch(whole, cat([st.rows for st in stretches]))
