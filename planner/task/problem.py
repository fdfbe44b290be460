"""From a validated task file to a `Problem`: robot, sampled path, prioritised levels.

All values are converted to SI here (angles to radians, angle rates to rad/s).
A `Problem` is everything the planner needs and nothing it computes; the functions
and solvers built from it belong to its `planner.planning.Planner`.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from planner import tolerances
from planner.criteria import CATALOGUE, BoundCriterion, make_criterion
from planner.criteria.base import Context, make_context
from planner.criteria.catalogue import coupling_criterion
from planner.errors import CriterionParameterError, InputError, NotApplicableError, shown
from planner.model.collision import CollisionScene, ObstacleSpec, obstacle
from planner.model.robotfile import Payload, Tool
from planner.model.robots import Robot
from planner.model.sources import load_robot
from planner.model.symbolic import SymbolicModel
from planner.model.taskspace import TaskSpace, TaskSpaceSpec, least_aligned_axis
from planner.model.tolerance import ToleranceRegion, check_region
from planner.task.paths import PathSamples, sample_path
from planner.task.schema import RobotSpec, TaskFile

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanOptions:
    """How the redundancy is resolved (task file `redundancy`, SI units)."""

    method: str = "stationarity"  # or "minimize"
    form: str = "auto"  # cofactor | multiplier | auto
    search: str = "local"  # global | branch (local without the global search on a costly detour)
    slack: float = tolerances.DEFAULT_SLACK
    smoothness: float = tolerances.DEFAULT_SMOOTHNESS
    max_step: float = np.radians(5.0)  # rad per sample (auto: 995 deg over the path's N - 1 steps)
    starts: int = 48
    start_search: str = "batched"  # `initial.search`: batched | per-start
    cyclic: bool = False  # a closed path's plan ends where it starts
    repeat: int = 1  # the path runs this many times; each cycle has `cycle_samples` samples
    cycle_samples: int = 0


@dataclass(frozen=True)
class Term:
    """One criterion of a level with its weight and scale."""

    bound: BoundCriterion
    weight: float
    scale: float
    index: int  # position in redundancy.tasks
    slot: int  # position among all terms (the problem's coefficient vector, see `Problem.coefficients`)
    given_scale: float | None = None  # the task file's `scale`; None: the value at the initial configuration

    @property
    def sign(self) -> float:
        return -1.0 if self.bound.sense == "max" else 1.0


@dataclass
class Level:
    """Criteria sharing one priority: an objective sum w_i L_i / scale_i and direct functions."""

    priority: int
    objectives: list[Term] = field(default_factory=list)
    directs: list[Term] = field(default_factory=list)

    def objective(self, scales: ca.SX) -> ca.SX | None:
        """The combined objective sum w_i L_i / scale_i (minimised; max-sense terms enter with a
        minus sign), each scale the entry `slot` of `scales`."""
        if not self.objectives:
            return None
        return ca.SX(sum(t.sign * t.weight * t.bound.expr / scales[t.slot] for t in self.objectives))

    @property
    def first(self) -> BoundCriterion:
        """The level's first criterion as the task file lists it (objectives before direct ones):
        the one results and benchmarks report a plan by."""
        return (self.objectives + self.directs)[0].bound

    @cached_property
    def h(self) -> ca.SX:
        if not self.directs:
            return ca.SX(0, 1)
        return ca.vertcat(*[t.bound.expr for t in self.directs])

    @property
    def h_target(self) -> np.ndarray:
        return np.array([t.bound.target for t in self.directs], dtype=float)

    @property
    def h_weight(self) -> np.ndarray:
        return np.array([t.weight / t.scale for t in self.directs], dtype=float)

    @property
    def names(self) -> list[str]:
        return [t.bound.name for t in self.objectives + self.directs]


@dataclass(eq=False)
class Problem:
    """Everything the planner needs and nothing it computes (identity, not value, equality:
    a `Planner` is kept per problem)."""

    name: str
    task: TaskFile
    text: str
    robot: Robot
    sym: SymbolicModel
    ctx: Context
    samples: PathSamples
    levels: list[Level]
    options: PlanOptions
    q_start: np.ndarray | None  # given initial configuration (model q), or None for optimal
    initial_tolerance: float
    output: Path | None
    base_dir: Path
    scene: CollisionScene | None = None  # the environment's obstacles and the robot's links
    margin: float = 0.0  # m, the clearance the plan keeps
    refined: Callable[[int], Problem] | None = None  # a program's run: the problem with N samples

    @property
    def taskspace(self) -> TaskSpace:
        return self.ctx.task

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def m(self) -> int:
        """The task's exact rows (a tolerance's bounds are inequalities)."""
        return self.taskspace.spec.exact_m

    @property
    def r(self) -> int:
        return self.n - self.m

    @property
    def terms(self) -> list[Term]:
        """Every term of every level, in slot order."""
        return sorted((t for lv in self.levels for t in lv.objectives + lv.directs), key=lambda t: t.slot)

    @property
    def coefficients(self) -> np.ndarray:
        """The numbers the initial configuration decides: every term's scale (by slot), then every
        tracked term's target h_d (by slot). The symbolic functions take them as parameters, so
        rebinding the start (`rebound`) changes numbers, not functions."""
        terms = self.terms
        return np.array([t.scale for t in terms] + [t.bound.target or 0.0 for t in terms], dtype=float)

    @cached_property
    def params(self) -> np.ndarray:
        """Per-sample parameters (N x (task parameters + coefficients)): the task space's
        parameters of each sample, then `coefficients` (the same on every row)."""
        s = self.samples
        P = self.taskspace.sample_params(s.positions, s.phi, s.rotations, s.directions)
        return np.hstack([P, np.tile(self.coefficients, (len(P), 1))])

    def rebound(self, q0: np.ndarray) -> Problem:
        """The same problem with scales and targets referred to the initial configuration q0."""
        ctx = dataclasses.replace(self.ctx, q0=np.asarray(q0, dtype=float))
        levels = []
        for lv in self.levels:
            new = Level(lv.priority)
            for src, dst in ((lv.objectives, new.objectives), (lv.directs, new.directs)):
                for t in src:
                    c = t.bound.criterion
                    bound = c.bind(ctx) if c.uses_start() else BoundCriterion(c, t.bound.expr, ctx)
                    dst.append(dataclasses.replace(t, bound=bound, scale=_scale(t.given_scale, ctx, bound)))
            levels.append(new)
        return dataclasses.replace(self, ctx=ctx, levels=levels)

    def take(self, idx: slice | np.ndarray) -> Problem:
        """The same problem on the samples `idx` of its path (a stretch, or the path backwards)."""
        return dataclasses.replace(self, samples=self.samples.take(idx))

    def with_search(self, search: str) -> Problem:
        """The same problem under `redundancy.search: search`."""
        return dataclasses.replace(self, options=dataclasses.replace(self.options, search=search))

    def resampled(self, N: int) -> Problem:
        """The same task with N path samples, built again from this problem's task."""
        if self.refined is not None:
            return self.refined(N)
        task = self.task.model_copy(update={"path": self.task.path.model_copy(update={"samples": N})})
        return build_problem(task, self.text, self.base_dir)

    def first_cycle(self) -> Problem:
        """The problem of the first run of a repeated path (itself when it runs once)."""
        if self.options.repeat == 1:
            return self
        n = self.options.cycle_samples
        s = self.samples
        cut = dataclasses.replace(s.take(slice(None, n)), s=s.s[:n] * self.options.repeat)
        return dataclasses.replace(self, samples=cut, options=dataclasses.replace(self.options, repeat=1))

    @property
    def structure_follows_start(self) -> bool:
        """True when a criterion's expression itself is defined by the initial configuration (a
        posture without a reference): rebinding the start then changes functions too."""
        return any(t.bound.criterion.uses_start() for t in self.terms)

    @property
    def angle_scale(self) -> float:
        return np.pi / 180 if self.task.angle_unit == "deg" else 1.0

    def task_errors(self, Q: np.ndarray, rows: slice | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and orientation [rad] errors of Q against the samples `rows` (default all)."""
        s = self.samples
        rows = rows if rows is not None else slice(None)

        def sel(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return self.taskspace.errors(Q, s.positions[rows], sel(s.phi), sel(s.rotations), sel(s.directions))


def _angles(values, scale: float) -> np.ndarray:
    return np.asarray(values, dtype=float) * scale


# the sampled path of a task space, a robot, the start orientation's configuration and the angle scale
Compose = Callable[[TaskSpaceSpec, Robot, "np.ndarray | None", float], PathSamples]


def build_problem(task: TaskFile, text: str = "", base_dir: Path | None = None, *,
                  compose: Compose | None = None) -> Problem:
    """Validate a task against its robot and build the `Problem` (SI units). `compose` samples
    the path instead of `task.path` (a program's run: `planner.task.program`)."""
    if task.program is not None and compose is None:
        raise InputError("a program is built by planner.task.program.build_program", field="program")
    base_dir = base_dir or Path.cwd()
    a = np.pi / 180 if task.angle_unit == "deg" else 1.0
    robot = _robot(task, a, base_dir)
    spec = TaskSpaceSpec(tuple(task.path.coordinates), task.path.orientation, task.path.axis,
                         _tolerance(task, a, robot))
    if robot.n - spec.exact_m <= 0:
        raise InputError(
            f"the task has {spec.exact_m} exact rows ({', '.join(spec.exact_labels)}) and the robot {robot.n} "
            f"joints: no redundancy (r = n - m = {robot.n - spec.exact_m}); drop task rows, tolerate some "
            "(path.tolerance) or use a robot with more joints", field="path.coordinates")
    q_start = _start(task, robot)
    # criteria scales and tracked targets refer to this configuration
    q_ref = q_start if q_start is not None else robot.bounds.middle()
    sym = SymbolicModel(robot)
    task = _turns_as_runs(task)
    held = q_ref if q_start is not None else None
    cycle = compose(spec, robot, held, a) if compose is not None else _samples(task, spec, robot, held, a)
    if task.redundancy.cyclic and not cycle.closed:
        raise InputError("a cyclic plan needs a closed path (its last task values equal its first)",
                         field="redundancy.cyclic")
    if task.path.repeat > 1 and not cycle.closed:
        raise InputError("a path repeats only when it is closed (its last task values equal its first)",
                         field="path.repeat")
    samples = cycle.cycles(task.path.repeat)
    # the world axis least aligned with every direction (all equal on a single path)
    axis_ref = least_aligned_axis(np.abs(samples.directions).max(axis=0)) if samples.directions is not None else None
    scene = _scene(task, robot, a, base_dir, sym)
    ctx = make_context(robot, spec, q_ref, sym=sym, axis_reference=axis_ref, scene=scene)
    levels = _build_levels(task, ctx, a, robot.n - spec.exact_m)
    options = _options(task, cycle.N, a, robot.n - spec.exact_m, levels)
    output = None
    if task.output:
        output = Path(task.output)
        if not output.is_absolute():
            output = base_dir / output
    problem = Problem(name=task.name or "task", task=task, text=text, robot=robot, sym=sym, ctx=ctx, samples=samples,
                      levels=levels, options=options, q_start=q_start, initial_tolerance=task.initial.tolerance,
                      output=output, base_dir=base_dir, scene=scene,
                      margin=task.environment.margin if task.environment else 0.0)
    if q_start is not None:
        _check_on_path(problem, q_start)
    return problem


def _tolerance(task: TaskFile, a: float, robot: Robot) -> ToleranceRegion | None:
    """`path.tolerance` in SI units, checked against the path's rows (`a`: radians per file
    angle unit)."""
    tol = task.path.tolerance
    if tol is None:
        return None
    about = None
    if tol.about_axis is not None:
        lo, hi = (float(v) * a for v in tol.about_axis)
        if hi - lo < 2 * np.pi and not -np.pi <= lo <= hi <= np.pi:
            half = 180 if task.angle_unit == "deg" else np.pi
            raise InputError(f"about_axis [lo, hi] must lie within [-{half:g}, {half:g}] (or span a turn: free)",
                             field="path.tolerance.about_axis")
        about = (lo, hi)
    cone = None if tol.cone is None else float(tol.cone) * a
    if cone is not None and cone > np.pi + tolerances.TINY:
        raise InputError(f"cone {tol.cone:g} is over half a turn (180 deg)", field="path.tolerance.cone")
    pos = tol.position
    box = None if pos is None or pos.box is None else (float(pos.box[0]), float(pos.box[1]), float(pos.box[2]))
    region = ToleranceRegion(frame=tol.frame, box=box, radius=None if pos is None else pos.radius,
                             about_axis=about, cone=cone)
    check_region(region, tuple(c for c in task.path.coordinates if c != "phi"), task.path.orientation,
                 "phi" in task.path.coordinates)
    return region


def _turns_as_runs(task: TaskFile) -> TaskFile:
    """A cyclic plan of a circle of k whole turns is one turn run k times (its samples per
    turn), so that the joints return to the same values every turn."""
    pth = task.path
    c = pth.circle
    if not task.redundancy.cyclic or c is None or c.turns <= 1 or not float(c.turns).is_integer():
        return task
    k = int(c.turns)
    per_turn = max(2, (pth.samples - 1) // k + 1)
    t0, t1 = pth.time
    circle = c.model_copy(update={"turns": 1.0})
    path = pth.model_copy(update={"circle": circle, "repeat": pth.repeat * k, "samples": per_turn,
                                  "time": (t0, t0 + (t1 - t0) / k)})
    return task.model_copy(update={"path": path})


def task_obstacles(task: TaskFile, a: float, base_dir: Path, *, meshes: bool = True) -> list[ObstacleSpec]:
    """The task's obstacles (`a`: radians per file angle unit; mesh files relative to
    `base_dir`, left out when not `meshes`)."""
    if task.environment is None:
        return []
    return [obstacle(o.model_dump(exclude_none=True), a, base_dir, f"environment.obstacles[{i}]")
            for i, o in enumerate(task.environment.obstacles) if meshes or o.shape != "mesh"]


def _scene(task: TaskFile, robot: Robot, a: float, base_dir: Path, sym: SymbolicModel) -> CollisionScene | None:
    env = task.environment
    if env is None:
        return None
    obstacles = task_obstacles(task, a, base_dir)
    self_collision = env.self_collision if env.self_collision is not None else True
    return CollisionScene(robot, obstacles, self_collision=self_collision, link_radius=task.robot.link_radius,
                          sym=sym)


def task_robot(task: TaskFile, base_dir: Path) -> Robot:
    """The robot of a task file (files relative to `base_dir`, the task file's folder), as
    planning loads it."""
    return _robot(task, np.pi / 180 if task.angle_unit == "deg" else 1.0, base_dir)


def _robot(task: TaskFile, a: float, base_dir: Path) -> Robot:
    """The task's robot with its coordinates and joint limits (`a`: radians per file angle unit)."""
    rs = task.robot
    robot = load_robot(
        rs.model, frame=rs.frame, lock=rs.lock or None,
        lock_angle_scale=a,  # lock values of revolute joints are in the file's angle unit
        lengths=rs.links.lengths if rs.links else None, masses=rs.links.masses if rs.links else None,
        base_dir=base_dir, **_file_options(rs, a, base_dir),
    ).with_coordinates(rs.joint_coordinates)
    robot = _task_limits(robot, rs, a)
    if robot.placeholder_limits:
        name = robot.placeholder_limits[0]
        raise InputError(f"the robot file gives {', '.join(robot.placeholder_limits)} equal lower and upper limits, "
                         f"a placeholder, not a range: give the range (robot.joint_limits.{name}, the file's angle "
                         f"unit) or lock the joint (robot.lock.{name})", field=f"robot.joint_limits.{name}")
    return robot


def _task_limits(robot: Robot, rs: RobotSpec, a: float) -> Robot:
    """The robot with the task's `joint_limits` (`a`: radians per file angle unit)."""
    if not rs.joint_limits:
        return robot
    kinds = {j.name: j.kind for j in robot.joints}
    lim = {}
    for k, (lo, hi) in rs.joint_limits.items():
        s = a if kinds.get(k, "revolute") != "prismatic" else 1.0
        lim[k] = (lo * s, hi * s)
    return robot.with_limits(lim)


def _file_options(rs: RobotSpec, a: float, base_dir: Path) -> dict[str, Any]:
    """The robot-file keys of `robot` for `load_robot` (SI; paths relative to the task file)."""
    if not (rs.base or rs.tool or rs.payload or rs.package_paths or rs.srdf or rs.limits != "soft"):
        return {}
    tool = None if rs.tool is None else Tool(rs.tool.parent, rs.tool.position,
                                            (rs.tool.rpy[0] * a, rs.tool.rpy[1] * a, rs.tool.rpy[2] * a), rs.tool.name)
    payload = None if rs.payload is None else Payload(rs.payload.mass, rs.payload.com, rs.payload.inertia)
    return {"base": rs.base, "tool": tool, "limits": rs.limits, "payload": payload,
            "package_paths": tuple(base_dir / p for p in rs.package_paths) if isinstance(rs.package_paths, list)
            else (), "packages": _packages(rs, base_dir),
            "srdf": None if rs.srdf is None else base_dir / rs.srdf}


def _packages(rs: RobotSpec, base_dir: Path) -> tuple[tuple[str, Path], ...]:
    """`robot.package_paths` given as NAME -> folder: each folder exists."""
    if not isinstance(rs.package_paths, dict):
        return ()
    out = []
    for name, folder in rs.package_paths.items():
        path = base_dir / folder
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or not path.is_dir():
            raise InputError(f"expected a package name and the folder of that package, got {shown(name)}: "
                             f"{shown(folder)}" + ("" if path.is_dir() else " (no such folder)"),
                             field=f"robot.package_paths.{name}")
        out.append((name, path.resolve()))
    return tuple(out)


def _start(task: TaskFile, robot: Robot) -> np.ndarray | None:
    """The given initial configuration (model q), within the joint limits; None for optimal."""
    if task.initial.angles is None:
        return None
    return given_configuration(robot, task.initial.angles, "initial.angles", task.angle_unit)


def given_configuration(robot: Robot, angles: Sequence[float], field: str, unit: str) -> np.ndarray:
    """Angles of the task file (one per joint, the file's angle unit; absolute link angles with
    joint_coordinates: absolute) as model q, within the joint limits and their mimic couplings;
    an InputError naming `field` otherwise."""
    a = np.pi / 180 if unit == "deg" else 1.0
    th = np.asarray(angles, dtype=float)
    if th.shape != (robot.n,):
        raise InputError(f"expected {robot.n} angles ({', '.join(robot.joint_names)}), got {th.size}", field=field)
    q_start = robot.q_from_theta(th * a)
    bad = np.flatnonzero(robot.bounds.violated(q_start) != 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"joint {robot.joint_names[i]} at {q_start[i] / a:.6g} {unit} lies outside its limits "
            f"[{robot.lower[i] / a:.6g}, {robot.upper[i] / a:.6g}]", field=field)
    names = robot.joint_names
    for c in robot.couplings:  # a mimic joint follows its leader
        f, lead = names.index(c.follower), names.index(c.leader)
        if abs(q_start[f] - c.multiplier * q_start[lead] - c.offset) > tolerances.START_ON_PATH:
            raise InputError(f"joint {c.follower} mimics {c.leader} ({c.follower} = {c.multiplier:.6g} {c.leader} + "
                             f"{c.offset:.6g} SI): expected {c.multiplier * q_start[lead] + c.offset:.6g} SI, got "
                             f"{q_start[f]:.6g}", field=field)
    return q_start


def _samples(task: TaskFile, spec: TaskSpaceSpec, robot: Robot, q_held: np.ndarray | None, a: float) -> PathSamples:
    """The sampled path; orientations the file does not give are those of q_held (the given start)."""
    pth = task.path
    if pth.kind == "circle" and pth.circle is not None and len(pth.circle.center) == 2 and "z" in spec.coordinates:
        raise InputError("a circle with a 2-D center cannot prescribe z", field="path.circle.center")
    R0 = robot.frame_placement(q_held).rotation if q_held is not None else None
    return sample_path(
        pth.model_dump(exclude_none=True), coordinates=list(spec.coordinates), orientation=spec.orientation,
        samples=pth.samples, time=pth.time, angle_scale=a, held_rotation=R0,
        held_direction=R0[:, {"x": 0, "y": 1, "z": 2}[spec.axis]] if R0 is not None else None)


def _options(task: TaskFile, N: int, a: float, r: int, levels: list[Level]) -> PlanOptions:
    red = task.redundancy
    options = PlanOptions(
        method=red.method, form=red.form, search=red.search, slack=red.slack, smoothness=red.smoothness,
        max_step=red.max_step * a if red.max_step is not None else auto_max_step(N), starts=task.initial.starts,
        start_search=task.initial.search,
        cyclic=red.cyclic, repeat=task.path.repeat, cycle_samples=N)
    if options.search == "global" and r != 1:
        raise InputError(f"search: global needs r = 1 (this task has r = {r})", field="redundancy.search")
    if task.initial.optimal and not levels[0].objectives:
        raise InputError("initial: optimal needs an optimising (min or max) criterion at the top priority",
                         field="initial")
    return options


def _check_on_path(problem: Problem, q_start: np.ndarray) -> None:
    e_pos, e_rot = problem.task_errors(q_start[None])
    err = max(e_pos[0], e_rot[0])
    tol = problem.initial_tolerance
    if err > tol:
        raise InputError(
            f"the initial configuration is not on the path: task error {err:.3g} (m or rad) at "
            f"t = {problem.samples.t[0]:.6g} exceeds initial.tolerance = {tol:g}", field="initial.angles")


def auto_max_step(N: int) -> float:
    """Default joint step bound: 995 deg over the whole path, spread evenly over its N - 1 steps
    (5 deg per sample at N = 200). A bound on |dq/ds| rather than per sample, so that sampling
    the path more finely narrows what counts as continuous instead of admitting the same jump."""
    return float(np.radians(5.0) * 199.0 / max(N - 1, 1))


def _scale(given: float | None, ctx: Context, bound: BoundCriterion) -> float:
    """A term's scale: as given, else |L(q0)|, or 1 where that is zero."""
    if given is not None:
        return given
    value0 = abs(ctx.value_at_q0(bound.expr))
    return value0 if value0 > tolerances.TINY else 1.0


def _with_couplings(levels: list[Level], ctx: Context, first_slot: int) -> list[Level]:
    """The robot's coupled joints (`Robot.couplings`) as tracked terms of the top level: exact
    equalities of the plan, whatever the task's priorities (slots after the task's own terms)."""
    couplings = ctx.robot.couplings
    if not couplings:
        return levels
    top = levels[0] if levels else Level(0)
    for i, c in enumerate(couplings):
        top.directs.append(Term(coupling_criterion(c).bind(ctx), 1.0, 1.0, first_slot + i, first_slot + i, 1.0))
    return levels or [top]


def _build_levels(task: TaskFile, ctx: Context, a: float, r: int) -> list[Level]:
    by_priority: dict[int, Level] = {}
    for i, entry in enumerate(task.redundancy.tasks):
        fld = f"redundancy.tasks[{i}]"
        params = entry.params
        # angle-valued parameters arrive in the file's unit
        cls = CATALOGUE.get(entry.criterion)
        if cls is not None:
            for p in cls.params:
                if p.angle and params.get(p.name) is not None:
                    params[p.name] = _angles(params[p.name], a).tolist()
        if entry.sense is not None:
            params["sense"] = entry.sense
        try:
            crit = make_criterion(entry.criterion, params, field=f"{fld}.criterion")
            bound = crit.bind(ctx)
            if bound.sense == "track":
                _ = bound.target  # evaluated inside the try, so a bad value names its field
        except NotApplicableError as exc:
            exc.field = f"{fld}.{exc.parameter}"
            raise
        except CriterionParameterError as exc:
            raise InputError(exc.message, field=f"{fld}.{exc.parameter}") from None
        except InputError as exc:
            if exc.field is None or not exc.field.startswith("redundancy"):
                raise InputError(exc.message, field=f"{fld}") from None
            raise
        term = Term(bound, entry.weight, _scale(entry.scale, ctx, bound), i, i, entry.scale)
        level = by_priority.setdefault(entry.priority, Level(entry.priority))
        (level.directs if bound.sense == "track" else level.objectives).append(term)
    levels = _with_couplings([by_priority[p] for p in sorted(by_priority)], ctx, len(task.redundancy.tasks))
    for lv in levels:
        k = len(lv.directs)
        if k > r or (k == r and lv.objectives):
            raise InputError(
                f"priority {lv.priority} asks for {k} tracked function(s)"
                + (" plus an optimality condition" if lv.objectives else "")
                + f" but the redundancy is only r = {r}",
                field="redundancy.tasks",
            )
    return levels
