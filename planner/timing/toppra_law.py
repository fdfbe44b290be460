"""The time-optimal law (`timing.method: toppra`).

`toppra`: time-optimal under joint velocity, acceleration and torque limits
with TOPP-RA. Torques come from Pinocchio's inverse dynamics (`rnea`, with the
task's payload as a point mass at the task frame). Viscous friction V qd is
linear in the path speed sd, which TOPP-RA's canonical form (linear in sd^2)
cannot express, so it is handled by tighten-and-resolve:

1. solve without friction: path speed profile sd_1(s);
2. tighten each torque limit pointwise by the largest friction the first
   profile can cause, V |q'(s)| sd_1(s), and solve again: sd_2 <= sd_1 because
   the feasible set only shrank, hence |V q' sd_2| <= V |q'| sd_1 and the real
   torque (rigid body + friction) stays within the original limit.

Every trajectory is then verified independently: tau is recomputed with
Pinocchio from the sampled q, qd, qdd plus friction and each limit's largest
use ratio is recorded; a ratio above 1 + `VERIFY_RTOL` triggers a re-solve, on
a grid refined where the limit broke, else with the offending limit scaled
down (at most `MAX_TIMING_ROUNDS` solves).

All limits refer to the model joints q (the actuators), in SI units.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.errors import TimingError
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics, check_static, friction_bound
from planner.timing.process import process_law
from planner.timing.sampled import sampled
from planner.timing.tcp import FrameLimit, FrameMotion
from planner.timing.toppra_import import toppra_api
from planner.timing.trajectory import TimedTrajectory

log = logging.getLogger(__name__)
logging.getLogger("toppra").setLevel(logging.WARNING)

VERIFY_RTOL = tolerances.VERIFY_RTOL
MAX_TIMING_ROUNDS = 12  # solves of one time law: grid refinements, then tightened limits


def toppra_timing(robot: Robot, Q: np.ndarray, s: np.ndarray, t_path: np.ndarray, limits: TimingLimits,
                  *, dt: float, payload: float = 0.0, gridpoints: int | None = None) -> TimedTrajectory:
    """The time-optimal law under the limits. TOPP-RA's reachability sets on a discretisation grid
    can come out empty by rounding on one grid and not on its neighbours (case 3.2 at 5,000
    samples: on 1,500 points, not on 1,499 or 1,501): with the default grid, a grid of one point
    more is tried before the law is declared infeasible."""
    if gridpoints is not None:
        return _toppra_on_grid(robot, Q, s, t_path, limits, dt, payload, gridpoints)
    n_grid = int(np.clip(3 * len(s), 200, 1500))
    try:
        return _toppra_on_grid(robot, Q, s, t_path, limits, dt, payload, n_grid)
    except TimingError as first:
        log.info("TOPP-RA on %d grid points: %s; trying %d", n_grid, first, n_grid + 1)
        try:
            return _toppra_on_grid(robot, Q, s, t_path, limits, dt, payload, n_grid + 1)
        except TimingError:
            raise first from None


def _toppra_on_grid(robot: Robot, Q: np.ndarray, s: np.ndarray, t_path: np.ndarray, limits: TimingLimits,
                    dt: float, payload: float, n_grid: int) -> TimedTrajectory:
    """Solve, sample every `dt` and verify. Where the sampled trajectory breaks a limit, the grid
    is refined first (TOPP-RA assumes a constant path acceleration between grid points, which a
    corner of the joint path inside one interval breaks); only where refining adds no point is
    the offending limit scaled down. A target duration slows the verified law (`stretched`)."""
    tp = toppra_api()
    dyn, motion = Dynamics(robot, payload), FrameMotion(robot)
    check_static(dyn, Q, t_path, limits)
    path = tp.SplinePath(s, Q)
    grid = np.linspace(s[0], s[-1], n_grid)
    scale: dict[str, float] = {}
    notes: list[Note] = []
    for _attempt in range(MAX_TIMING_ROUNDS):
        law, sd_grid = _solve_law(tp, dyn, motion, path, grid, limits.scaled(scale), s, t_path, robot)
        timed, uses = sampled(law, 1.0, robot, dyn, motion, limits, dt)
        over = {k: v for k, v in timed.usage.items() if v > 1 + VERIFY_RTOL}
        if not over:
            timed.grid_s, timed.grid_sd, timed.notes = grid, sd_grid, notes + timed.notes
            return process_law(timed, uses, law, robot, dyn, motion, limits, dt, path)
        broke = np.any([u > 1 + VERIFY_RTOL for u in uses.values()], axis=0)
        finer = refined_grid(grid, sd_grid, s, timed.t[broke], max(4 * n_grid, 2 * len(s)))
        if finer is not None:
            notes.append(Note(NoteKind.TIMING_RETRY, f"the timed trajectory's verification found {_uses(over)}; "
                              f"re-solved on a grid refined there ({len(grid)} -> {len(finer)} points)",
                              data={"over": dict(over), "grid": len(finer)}))
            grid = finer
            continue
        for k, v in over.items():
            scale[k] = scale.get(k, 1.0) * 0.995 / v
        notes.append(Note(NoteKind.TIMING_RETRY, f"the timed trajectory's verification found {_uses(over)}; "
                          "re-solved with tightened limits", data={"over": dict(over), "grid": len(grid)}))
    raise TimingError(f"the timed trajectory exceeds its limits after re-solving: {_uses(over)}")


def _solve_law(tp: Any, dyn: Dynamics, motion: FrameMotion, path: Any, grid: np.ndarray, lim: TimingLimits,
               s: np.ndarray, t_path: np.ndarray, robot: Robot) -> tuple[Any, np.ndarray]:
    """TOPP-RA's time-optimal law on `grid` under `lim` (friction by tighten-and-resolve) and its
    path speed at the grid points."""
    cons = [("velocity", tp.con.JointVelocityConstraint(np.column_stack([-lim.velocity, lim.velocity]))),
            ("acceleration", tp.con.JointAccelerationConstraint(np.column_stack([-lim.acceleration,
                                                                                 lim.acceleration])))]
    cons += [(kind, FrameLimit(kind, value).constraint(motion)) for kind, value in lim.frame]
    torque_on = bool(np.all(np.isfinite(lim.torque)))
    sd_bound: np.ndarray | None = None  # the first (friction-free) solve's speed, then the friction bound's
    traj, sd = None, np.zeros(0)
    for _stage in ("plain", "tightened") if torque_on and np.any(dyn.V > 0) else ("plain",):
        c_all = list(cons)
        if torque_on:
            c_all.append(("torque", tp.TorqueConstraint(dyn, lim.torque, friction_bound(dyn.V, grid, sd_bound))))
        inst = tp.algo.TOPPRA([c for _, c in c_all], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        traj = inst.compute_trajectory(0, 0)
        data = inst.problem_data
        if traj is None or data.sd_vec is None:
            raise _infeasible(data, c_all, path, grid, s, t_path, robot)
        sd = sd_bound = np.asarray(data.sd_vec, dtype=float)
    return traj, sd


def refined_grid(grid: np.ndarray, sd: np.ndarray, s: np.ndarray, t_over: np.ndarray, cap: int
                 ) -> np.ndarray | None:
    """`grid` with the path samples `s` inside each interval (and its neighbours) that holds a time of
    `t_over`, or the interval's midpoint where it holds no sample; None when nothing is added or the
    grid would pass `cap` points. The grid times are the law's (`grid_times`)."""
    ts = grid_times(grid, sd)
    last = len(grid) - 2
    hit = np.clip(np.searchsorted(ts, t_over, side="right") - 1, 0, last)
    bad = np.zeros(last + 1, bool)
    bad[np.unique(np.concatenate([hit - 1, hit, hit + 1]).clip(0, last))] = True
    inner = s[(s > grid[0]) & (s < grid[-1]) & ~np.isin(s, grid)]
    where = np.searchsorted(grid, inner, side="right") - 1
    added = inner[bad[where]]
    empty = np.flatnonzero(bad & (np.bincount(where, minlength=last + 1) == 0)
                           & (np.diff(grid) > 2 * tolerances.SAME_TIME))
    finer = np.union1d(grid, np.concatenate([added, 0.5 * (grid[empty] + grid[empty + 1])]))
    return finer if len(grid) < len(finer) <= cap else None


def grid_times(grid: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """The law's time at each grid point from its path speed there, with a constant path
    acceleration per interval: t_{i+1} - t_i = 2 (s_{i+1} - s_i) / (sd_i + sd_{i+1}), t_0 = 0."""
    speed = sd[:-1] + sd[1:]
    step = np.where(speed > 0, 2 * np.diff(grid) / np.where(speed > 0, speed, 1.0), 0.0)
    return np.concatenate([[0.0], np.cumsum(step)])


def _uses(over: dict[str, float]) -> str:
    """"velocity at 1.02 x its limit, torque at 1.01 x its limit"."""
    return ", ".join(f"{k} at {v:.4g} x its limit" for k, v in over.items())


def _infeasible(data: Any, constraints: list[tuple[str, Any]], path: Any, grid: np.ndarray, s: np.ndarray,
                t_path: np.ndarray, robot: Robot) -> TimingError:
    """Where TOPP-RA's controllable sets end and which limit ends them: the first constraint
    subset (velocity; + acceleration; + the frame limits in turn; + torque) that has no time law,
    solved again."""
    which = constraints[-1][0]
    for i in range(1, len(constraints)):
        trial = toppra_api().algo.TOPPRA([c for _, c in constraints[:i]], path, gridpoints=grid,
                                         parametrizer="ParametrizeConstAccel")
        if trial.compute_trajectory(0, 0) is None:
            which, data = constraints[i - 1][0], trial.problem_data
            break
    K = data.K if data.K is not None else np.full((len(grid), 2), np.nan)
    bad = np.flatnonzero(~np.isfinite(K).all(axis=1) | (K[:, 0] > K[:, 1] + tolerances.SAME_TIME))
    i = int(bad[-1]) if bad.size else len(grid) - 1  # the backward pass fails from the end
    k = int(np.argmin(np.abs(s - grid[min(i, len(grid) - 1)])))
    key = f"timing.{which}_limit" if which in ("velocity", "acceleration", "torque") else f"timing.{which}"
    return TimingError(f"TOPP-RA found no feasible time law ({data.return_code.value}): the {which} limits admit "
                       f"no path speed near s = {grid[min(i, len(grid) - 1)]:.4g}; check {key} and "
                       "the joint path there (a jump between samples needs unbounded acceleration)",
                       sample=k, time=float(t_path[k]))
