"""Time parameterisation of a planned joint path.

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
use ratio is recorded; a ratio above 1 + 1e-3 triggers a re-solve with the
offending limit scaled down (at most three times).

`path`: the path's own time law; velocities and accelerations from a cubic
spline of the joint path; violated limits are reported, not fixed.

All limits refer to the model joints q (the actuators), in SI units.
"""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import logging
import sys
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.diagnostics import Note, NoteKind, PlanResult
from planner.errors import InputError, TimingError
from planner.model.robots import Robot
from planner.numerics.spline import natural_cubic_spline
from planner.task.timing_limits import TimingLimits, timing_limits

log = logging.getLogger(__name__)
logging.getLogger("toppra").setLevel(logging.WARNING)

VERIFY_RTOL = tolerances.VERIFY_RTOL
MAX_TIMING_ROUNDS = 12  # solves of one time law: grid refinements, then tightened limits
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

    @property
    def messages(self) -> list[str]:
        return [str(n) for n in self.notes]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def peak_torque_ratio(self) -> float:
        return self.usage.get("torque", float("nan"))


class Dynamics:
    """Inverse dynamics with payload and viscous friction (model coordinates)."""

    def __init__(self, robot: Robot, payload: float = 0.0) -> None:
        self.robot = robot
        model = robot.model.copy()
        if payload > 0:
            f = model.frames[robot.frame_id()]
            model.appendBodyToJoint(f.parentJoint, pin.Inertia(payload, np.zeros(3), np.zeros((3, 3))),
                                    f.placement)
        self.model = model
        self.data = model.createData()
        self.V = robot.viscous_friction

    def rnea(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Rigid-body torque (no friction)."""
        return pin.rnea(self.model, self.data, self.robot.pin_q(q), qd, qdd).copy()

    def rnea_rows(self, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray) -> np.ndarray:
        """Rigid-body torques (no friction) at the rows of Q, QD, QDD (N x n)."""
        configs = self.robot.pin_configurations(Q)
        QD, QDD = np.broadcast_to(QD, np.shape(Q)), np.broadcast_to(QDD, np.shape(Q))
        out = np.empty(np.shape(Q))
        for k in range(len(out)):
            out[k] = pin.rnea(self.model, self.data, configs[k], QD[k], QDD[k])
        return out

    def torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """tau = M qdd + C qd + G + V qd for rows of q, qd, qdd."""
        q, qd, qdd = np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(qdd)
        return self.rnea_rows(q, qd, qdd) + self.V * qd


class _Deferred:
    """An attribute of a module not imported yet: the first call or attribute read imports it."""

    def __init__(self, module: str, name: str) -> None:
        self._module, self._name = module, name

    def _target(self) -> Any:
        if isinstance(sys.modules.get(self._module), _ModuleOnFirstUse):
            del sys.modules[self._module]  # used inside another thread's toppra import: the real one now
        return getattr(importlib.import_module(self._module), self._name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._target()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target(), name)


class _ModuleOnFirstUse(types.ModuleType):
    """Stands in for a module while TOPP-RA is imported; its attributes are `_Deferred`."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return _Deferred(self.__name__, name)


# What TOPP-RA imports at module level and redplan never uses: matplotlib for its plotting
# helpers, scipy's splines (redplan passes its own path, `planner.numerics.spline`) and
# scipy.sparse for a solver wrapper redplan does not choose. Importing them costs more than
# timing a plan of the patent's cases.
_DEFERRED_FOR_TOPPRA = ("matplotlib", "matplotlib.pyplot", "scipy.interpolate", "scipy.sparse")


@functools.cache
def _import_toppra() -> None:
    """toppra's modules, imported on first timing. While toppra is imported, the modules of
    `_DEFERRED_FOR_TOPPRA` not imported yet are stand-ins; they leave `sys.modules` as soon as
    toppra is in, so any later import of them is the real one, and toppra's own references
    import the real module on first use."""
    stand_ins = {name: _ModuleOnFirstUse(name) for name in _DEFERRED_FOR_TOPPRA if name not in sys.modules}
    for name, module in stand_ins.items():
        module.__spec__ = importlib.machinery.ModuleSpec(name, None)
        parent, _, child = name.rpartition(".")
        if parent in stand_ins:
            setattr(stand_ins[parent], child, module)
    sys.modules.update(stand_ins)
    try:
        for name in ("toppra", "toppra.algorithm", "toppra.constraint", "toppra.constraint.linear_constraint",
                     "toppra.interpolator"):
            importlib.import_module(name)
    finally:
        for name, module in stand_ins.items():
            if sys.modules.get(name) is module:
                del sys.modules[name]
    sys.modules["toppra"].setup_logging("WARNING")


def _toppra() -> Any:
    """TOPP-RA, the torque constraint class and the spline path, built on first timing (toppra's
    modules are in `sys.modules` once `_import_toppra` has run: these imports find them there)."""
    _import_toppra()
    import toppra.algorithm as ta_algo
    import toppra.constraint as ta_con
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate
    from toppra.interpolator import AbstractGeometricPath

    class _TorqueConstraint(ta_con.SecondOrderConstraint):
        """Two-sided torque limits, tightened pointwise by a friction bound."""

        def __init__(self, dyn: Dynamics, limit: np.ndarray, friction_bound) -> None:
            n = len(limit)
            self.dyn = dyn
            self.limit = limit
            self.friction_bound = friction_bound  # s-grid -> (N, n) friction torque bound
            F = np.vstack([np.eye(n), -np.eye(n)])
            super().__init__(dyn.rnea, lambda _: F, lambda _: np.concatenate([limit, limit]), n,
                             discretization_scheme=ta_con.DiscretizationType.Interpolation)

        def compute_constraint_params(self, path, gridpoints):
            n = self.dof
            p, ps, pss = path(gridpoints), path(gridpoints, 1), path(gridpoints, 2)
            zero = np.zeros(n)
            c = self.dyn.rnea_rows(p, zero, zero)
            a = self.dyn.rnea_rows(p, zero, ps) - c
            b = self.dyn.rnea_rows(p, ps, pss) - c
            fb = self.friction_bound(gridpoints, ps)
            lim = self.limit[None, :] - fb
            F = np.repeat(np.vstack([np.eye(n), -np.eye(n)])[None], len(gridpoints), axis=0)
            g = np.hstack([lim, lim])
            return canlinear_colloc_to_interpolate(a, b, c, F, g, None, None, gridpoints)

    class _SplinePath(AbstractGeometricPath):
        """The joint path as TOPP-RA's geometric path: the natural cubic spline through the samples."""

        def __init__(self, s: np.ndarray, Q: np.ndarray) -> None:
            self.spline = natural_cubic_spline(s, Q)

        def __call__(self, path_positions, order: int = 0) -> np.ndarray:
            return self.spline(path_positions, order)

        @property
        def dof(self) -> int:
            return self.spline.y.shape[1]

        @property
        def path_interval(self) -> np.ndarray:
            return np.array([self.spline.x[0], self.spline.x[-1]])

        @property
        def waypoints(self) -> tuple[np.ndarray, np.ndarray]:
            return self.spline.x, self.spline.y

    return types.SimpleNamespace(algo=ta_algo, con=ta_con, TorqueConstraint=_TorqueConstraint,
                                 SplinePath=_SplinePath)


def verify(dyn: Dynamics, q, qd, qdd, limits: TimingLimits) -> tuple[np.ndarray, dict[str, float]]:
    """Recompute tau independently and return it with the largest use ratio per limit."""
    tau = dyn.torque(q, qd, qdd)
    usage = {
        "velocity": float(np.max(np.abs(qd) / limits.velocity)),
        "acceleration": float(np.max(np.abs(qdd) / limits.acceleration)),
        "torque": float(np.max(np.abs(tau) / limits.torque)),
    }
    return tau, usage


def _check_static(dyn: Dynamics, Q: np.ndarray, t: np.ndarray, limits: TimingLimits) -> None:
    """A limit too small to hold the arm still can never be met: say where."""
    zero = np.zeros(Q.shape[1])
    for k, g in enumerate(dyn.rnea_rows(Q, zero, zero)):
        bad = np.flatnonzero(np.abs(g) > limits.torque)
        if bad.size:
            j = int(bad[0])
            name = dyn.robot.joint_names[j]
            raise TimingError(
                f"torque limit {limits.torque[j]:.6g} N m of joint {name} cannot hold the arm against gravity "
                f"({abs(g[j]):.6g} N m needed)", joint=name, sample=k, time=float(t[k]))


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
    the offending limit scaled down."""
    tp = _toppra()
    dyn = Dynamics(robot, payload)
    _check_static(dyn, Q, t_path, limits)
    path = tp.SplinePath(s, Q)
    grid = np.linspace(s[0], s[-1], n_grid)
    scale = {"velocity": 1.0, "acceleration": 1.0, "torque": 1.0}
    notes: list[Note] = []
    for _attempt in range(MAX_TIMING_ROUNDS):
        scaled = TimingLimits(limits.velocity * scale["velocity"], limits.acceleration * scale["acceleration"],
                              limits.torque * scale["torque"])
        traj, sd_grid = _solve_law(tp, dyn, path, grid, scaled, s, t_path, robot)
        duration = float(traj.duration)
        check_trajectory_size(duration, dt)
        t = np.arange(0.0, duration, dt)
        if duration - t[-1] > tolerances.SAME_TIME:
            t = np.append(t, duration)
        q, qd, qdd, held = within_bounds(robot, traj(t), traj(t, 1), traj(t, 2))
        tau, usage = verify(dyn, q, qd, qdd, limits)
        over = {k: v for k, v in usage.items() if v > 1 + VERIFY_RTOL}
        if not over:
            return TimedTrajectory("toppra", t, q, qd, qdd, tau, limits, usage, grid, sd_grid, notes + held)
        finer = refined_grid(grid, sd_grid, s, t[_over_at(qd, qdd, tau, limits)], max(4 * n_grid, 2 * len(s)))
        if finer is not None:
            notes.append(Note(NoteKind.TIMING_RETRY, f"the timed trajectory's verification found {_uses(over)}; "
                              f"re-solved on a grid refined there ({len(grid)} -> {len(finer)} points)",
                              data={"over": dict(over), "grid": len(finer)}))
            grid = finer
            continue
        for k, v in over.items():
            scale[k] *= 0.995 / v
        notes.append(Note(NoteKind.TIMING_RETRY, f"the timed trajectory's verification found {_uses(over)}; "
                          "re-solved with tightened limits", data={"over": dict(over), "grid": len(grid)}))
    raise TimingError(f"the timed trajectory exceeds its limits after re-solving: {_uses(over)}")


def _solve_law(tp: Any, dyn: Dynamics, path: Any, grid: np.ndarray, lim: TimingLimits, s: np.ndarray,
               t_path: np.ndarray, robot: Robot) -> tuple[Any, np.ndarray]:
    """TOPP-RA's time-optimal law on `grid` under `lim` (friction by tighten-and-resolve) and its
    path speed at the grid points."""
    cons = [tp.con.JointVelocityConstraint(np.column_stack([-lim.velocity, lim.velocity])),
            tp.con.JointAccelerationConstraint(np.column_stack([-lim.acceleration, lim.acceleration]))]
    torque_on = bool(np.all(np.isfinite(lim.torque)))
    sd_bound: np.ndarray | None = None  # the first (friction-free) solve's speed, then the friction bound's
    traj, sd = None, np.zeros(0)
    for _stage in ("plain", "tightened") if torque_on and np.any(dyn.V > 0) else ("plain",):
        c_all = list(cons)
        if torque_on:
            c_all.append(tp.TorqueConstraint(dyn, lim.torque, _friction_bound(dyn.V, grid, sd_bound)))
        inst = tp.algo.TOPPRA(c_all, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        traj = inst.compute_trajectory(0, 0)
        data = inst.problem_data
        if traj is None or data.sd_vec is None:
            raise _infeasible(data, c_all, path, grid, s, t_path, robot)
        sd = sd_bound = np.asarray(data.sd_vec, dtype=float)
    return traj, sd


def _over_at(qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray, limits: TimingLimits) -> np.ndarray:
    """The time samples where a limit is used beyond 1 + `VERIFY_RTOL`."""
    ratio = np.maximum.reduce([np.abs(qd) / limits.velocity, np.abs(qdd) / limits.acceleration,
                               np.abs(tau) / limits.torque])
    return np.asarray(ratio.max(axis=1) > 1 + VERIFY_RTOL)


def refined_grid(grid: np.ndarray, sd: np.ndarray, s: np.ndarray, t_over: np.ndarray, cap: int
                 ) -> np.ndarray | None:
    """`grid` with the path samples `s` inside each interval (and its neighbours) that holds a time of
    `t_over`, or the interval's midpoint where it holds no sample; None when nothing is added or the
    grid would pass `cap` points. The grid times follow from the law's constant path acceleration
    per interval: t_{i+1} - t_i = 2 (s_{i+1} - s_i) / (sd_i + sd_{i+1})."""
    speed = sd[:-1] + sd[1:]
    step = np.where(speed > 0, 2 * np.diff(grid) / np.where(speed > 0, speed, 1.0), 0.0)
    ts = np.concatenate([[0.0], np.cumsum(step)])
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


def _uses(over: dict[str, float]) -> str:
    """"velocity at 1.02 x its limit, torque at 1.01 x its limit"."""
    return ", ".join(f"{k} at {v:.4g} x its limit" for k, v in over.items())


def _friction_bound(V: np.ndarray, grid: np.ndarray, sd: np.ndarray | None
                    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """s-grid, q'(s) -> the largest friction torque V |q'| sd(s) a speed profile sd can cause
    (none for the first, friction-free solve)."""
    def bound(g: np.ndarray, ps: np.ndarray) -> np.ndarray:
        if sd is None:
            return np.zeros_like(ps)
        return V[None, :] * np.abs(ps) * np.interp(g, grid, sd)[:, None]

    return bound


def check_trajectory_size(duration: float, dt: float) -> None:
    """Refuse, before allocating, a trajectory of more than `MAX_TRAJECTORY_SAMPLES` samples."""
    count = duration / dt
    if count > MAX_TRAJECTORY_SAMPLES:
        raise InputError(f"a {duration:.6g} s trajectory sampled every {dt:g} s has {count:.3g} samples; at most "
                         f"{MAX_TRAJECTORY_SAMPLES} (raise timing.dt to at least "
                         f"{duration / MAX_TRAJECTORY_SAMPLES:.3g} s)", field="timing.dt")


def _infeasible(data, constraints: list, path, grid: np.ndarray, s: np.ndarray, t_path: np.ndarray,
                robot: Robot) -> TimingError:
    """Where TOPP-RA's controllable sets end and which limit ends them: the first constraint
    subset (velocity; + acceleration; + torque) that has no time law, solved again."""
    kinds = ["velocity", "acceleration", "torque"][: len(constraints)]
    which = kinds[-1]
    for i in range(1, len(constraints)):
        trial = _toppra().algo.TOPPRA(constraints[:i], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        if trial.compute_trajectory(0, 0) is None:
            which, data = kinds[i - 1], trial.problem_data
            break
    K = data.K if data.K is not None else np.full((len(grid), 2), np.nan)
    bad = np.flatnonzero(~np.isfinite(K).all(axis=1) | (K[:, 0] > K[:, 1] + tolerances.SAME_TIME))
    i = int(bad[-1]) if bad.size else len(grid) - 1  # the backward pass fails from the end
    k = int(np.argmin(np.abs(s - grid[min(i, len(grid) - 1)])))
    return TimingError(f"TOPP-RA found no feasible time law ({data.return_code.value}): the {which} limits admit "
                       f"no path speed near s = {grid[min(i, len(grid) - 1)]:.4g}; check timing.{which}_limit and "
                       "the joint path there (a jump between samples needs unbounded acceleration)",
                       sample=k, time=float(t_path[k]))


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
    notes = [Note(NoteKind.TIMING_LIMITS, f"the path's time law uses {k} up to {v:.3g} x its limit",
                  data={"limit": k, "ratio": v})
             for k, v in usage.items() if v > 1 + VERIFY_RTOL]
    return TimedTrajectory("path", t - t[0], q, qd, qdd, tau, limits, usage, notes=notes + held)


def time_plan(result: PlanResult) -> TimedTrajectory | None:
    """Time-parameterise a `PlanResult` as its task file's `timing` section says; among obstacles
    with the trajectory's clearance at every time sample (measured on the collision geometry)."""
    timed = _time_plan(result)
    scene = result.problem.scene
    if timed is not None and scene is not None:
        timed.clearance = scene.clearance(timed.q).distance
    return timed


def trajectory_dip(result: PlanResult, timed: TimedTrajectory | None) -> tuple[float, float] | None:
    """Where the timed trajectory passes more than `tolerances.TRAJECTORY_CLEARANCE` inside the
    margin between path samples: (its smallest clearance [m], its time [s]); None where it does not."""
    if timed is None or timed.clearance is None or not len(timed.clearance):
        return None
    k = int(np.argmin(timed.clearance))
    if timed.clearance[k] >= result.problem.margin - tolerances.TRAJECTORY_CLEARANCE:
        return None
    return float(timed.clearance[k]), float(timed.t[k])


def _time_plan(result: PlanResult) -> TimedTrajectory | None:
    pr = result.problem
    tm = pr.task.timing
    limits = timing_limits(pr)
    if limits is None:
        return None
    payload = tm.payload
    if payload is None:
        payload = next((float(t.bound.criterion.values["mass"]) for lv in pr.levels for t in lv.objectives
                        if t.bound.name == "payload_gravity"), 0.0)
    if tm.method == "path":
        return path_timing(pr.robot, result.Q, pr.samples.t, limits, dt=tm.dt, payload=payload)
    return toppra_timing(pr.robot, result.Q, pr.samples.s, pr.samples.t, limits, dt=tm.dt, payload=payload,
                         gridpoints=tm.gridpoints)
