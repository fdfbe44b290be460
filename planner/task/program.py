"""A program (`program:` in the task file): its segments grouped into runs and joint moves.

A *run* is a maximal sequence of consecutive Cartesian segments (with the approach and retreat
segments they generate). Its segments meet: the next starts where the previous ends (position
and orientation within `tolerances.JOIN`), so the run is one path, planned as one `Problem` on
the concatenated samples, and its segments join with equal joints. A *joint move* connects the
configuration where the previous part ends with the one where the next begins: the angles it
names (`to: [...]`), or the next run's optimal start (`to: optimal`).

Geometry (SI, world frame):

- approach of length d before a segment starting at p_0 with tool axis a_0 (the task frame's
  `path.axis` at its target orientation): the straight line p_0 - d a_0 -> p_0 at that
  orientation; a retreat after a segment ending at p_1 with axis a_1: p_1 -> p_1 - d a_1;
- blend of radius rho at the corner P where segment k meets segment k + 1: A and B are the
  points of the two segments at distance rho from P (on the sampled polyline); the samples with
  times strictly between t_A and t_B keep their times and take the quadratic Bezier
  b(u) = (1-u)^2 A + 2u(1-u) P + u^2 B, u = (t - t_A) / (t_B - t_A), which is tangent to both
  segments at A and B and lies within rho of P (a convex combination of A, P, B); orientation
  is slerped from A's to B's. Outside (t_A, t_B) the path is the segments' own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import InputError
from planner.model.robots import Robot
from planner.model.taskspace import TaskSpaceSpec
from planner.task.paths import PathSamples, sample_path
from planner.task.problem import Problem, build_problem, given_configuration
from planner.task.schema import Initial, Segment, TaskFile

APPROACH_SAMPLES = 21  # samples of a generated approach or retreat
BLEND_SAMPLES = 3  # a blend holds at least this many path samples
XYZ = ("x", "y", "z")


@dataclass(frozen=True)
class Piece:
    """A Cartesian segment's place in its run: samples first..last (inclusive; a join's sample
    belongs to both sides), the blend into the next piece as samples [blend_first, blend_last]
    (empty: joined at rest) and the piece's speed [m/s] (a feed on a segment, a cap on an
    approach or retreat)."""

    name: str
    kind: str  # "path" | "approach" | "retreat"
    index: int  # the segment's position in the task file's program
    first: int
    last: int
    speed: float | None
    blend: float = 0.0
    blend_first: int = -1
    blend_last: int = -2


@dataclass(frozen=True)
class Run:
    """A run's problem (its samples the pieces' one after the other) and its pieces; `refine(k)`
    is the same run with every sample interval divided in k."""

    problem: Problem
    pieces: tuple[Piece, ...]
    refine: Callable[[int], Run]


@dataclass(frozen=True)
class JointMove:
    name: str
    index: int
    to: np.ndarray | None  # model q; None: the next run's start
    speed: float | None  # m/s, the largest TCP speed
    time_budget: float  # s


Part = Run | JointMove


@dataclass(frozen=True)
class Program:
    """A task file's program, built (no planning): its parts in order and where it starts."""

    name: str
    task: TaskFile
    text: str
    base_dir: Path
    output: Path | None
    parts: tuple[Part, ...]
    q_initial: np.ndarray | None  # where the program starts (model q), or None: the first run's optimal start

    @property
    def runs(self) -> list[Run]:
        return [p for p in self.parts if isinstance(p, Run)]

    @property
    def first(self) -> Problem:
        """The first run's problem: the robot, the scene, the criteria every run shares."""
        return self.runs[0].problem


def build_program(task: TaskFile, text: str = "", base_dir: Path | None = None) -> Program:
    """Validate a program against its robot and build its runs' problems (SI units)."""
    base_dir = base_dir or Path.cwd()
    segments = task.program or []
    _check_segments(task, segments)
    a = np.pi / 180 if task.angle_unit == "deg" else 1.0
    parts: list[Part] = []
    q_initial: np.ndarray | None = None
    group: list[int] = []
    for i, seg in enumerate([*segments, None]):
        if seg is not None and seg.path is not None:
            group.append(i)
            continue
        if group:
            parts.append(_run(task, text, base_dir, group, _run_initial(task, parts), a))
            group = []
        if seg is not None:
            parts.append(_joint_move(i, seg))
    first = next(p for p in parts if isinstance(p, Run)).problem
    parts = _move_targets(task, parts, first.robot)
    if isinstance(parts[0], JointMove):
        if task.initial.angles is None:
            raise InputError("a program that starts with a joint move starts from initial.angles (give them)",
                             field="initial")
        q_initial = given_configuration(first.robot, task.initial.angles, "initial.angles", task.angle_unit)
    output = Path(task.output) if task.output else None
    if output is not None and not output.is_absolute():
        output = base_dir / output
    return Program(task.name or "program", task, text, base_dir, output, tuple(parts), q_initial)


def _check_segments(task: TaskFile, segments: list[Segment]) -> None:
    if task.timing.duration is not None:
        raise InputError("a program's duration follows from its segments and their speeds (no timing.duration)",
                         field="timing.duration")
    if task.redundancy.cyclic:
        raise InputError("a program is not cyclic (plan its closed path as a single path)", field="redundancy.cyclic")
    ref = segments[next(i for i, g in enumerate(segments) if g.path is not None)].path
    assert ref is not None
    for i, seg in enumerate(segments):
        nxt = segments[i + 1] if i + 1 < len(segments) else None
        if seg.path is None:
            if seg.to == "optimal" and (nxt is None or nxt.path is None):
                raise InputError("to: optimal ends the move at the next Cartesian segment's optimal start; there is "
                                 "none next (give the angles: to: [...])", field=f"program[{i}].to")
            continue
        p = seg.path
        for key in ("coordinates", "orientation", "axis", "tolerance"):
            if getattr(p, key) != getattr(ref, key):
                raise InputError(f"every Cartesian segment of a program tracks the same rows: {key} differs from the "
                                 f"first segment's ({getattr(ref, key)})", field=f"program[{i}].path.{key}")
        if p.repeat != 1:
            raise InputError("a program's segments are paths run once (no repeat)", field=f"program[{i}].path.repeat")
        if p.kind == "point" and seg.blend > 0:
            raise InputError("a point is reached at rest: it takes no blend", field=f"program[{i}].blend")
        if seg.blend > 0 and (seg.retreat is not None or nxt is None or nxt.path is None or nxt.approach is not None):
            raise InputError("a blend joins this segment to the next Cartesian one without stopping: it needs one "
                             "next, and no retreat or approach between them", field=f"program[{i}].blend")
        if (seg.approach or seg.retreat) and (set(XYZ) - set(p.coordinates) or p.orientation == "none"):
            raise InputError("an approach or retreat runs along the tool axis: it needs coordinates x, y, z and "
                             "orientation axis or full", field=f"program[{i}]")


def _run_initial(task: TaskFile, parts: list[Part]) -> Initial:
    """The start of the run after `parts`: the task's initial (the first part), the angles of the
    joint move before it, or its optimal start."""
    if not parts:
        return task.initial
    move = parts[-1]
    assert isinstance(move, JointMove)
    base = task.initial.model_dump(exclude={"angles", "optimal"})
    to = (task.program or [])[move.index].to
    return Initial(**base, optimal=True) if to == "optimal" else Initial(**base, angles=list(to))


def _joint_move(i: int, seg: Segment) -> JointMove:
    return JointMove(seg.name, i, None, seg.speed, seg.time_budget)


def _move_targets(task: TaskFile, parts: list[Part], robot: Robot) -> list[Part]:
    """The joint moves' `to` angles as model q, checked against the robot (`given_configuration`)."""
    segments = task.program or []
    out: list[Part] = []
    for p in parts:
        to = segments[p.index].to if isinstance(p, JointMove) else "optimal"
        if isinstance(p, JointMove) and to != "optimal":
            p = replace(p, to=given_configuration(robot, to, f"program[{p.index}].to", task.angle_unit))
        out.append(p)
    return out


def _run(task: TaskFile, text: str, base_dir: Path, group: list[int], initial: Initial, a: float,
         factor: int = 1) -> Run:
    """The run of the program's segments `group` (indices), its samples each subdivided `factor` times."""
    segments = task.program or []
    first = segments[group[0]].path
    assert first is not None
    run_task = task.model_copy(update={"program": None, "path": first, "initial": initial})
    pieces: list[Piece] = []

    def compose(spec: TaskSpaceSpec, robot: Robot, q_held: np.ndarray | None, scale: float) -> PathSamples:
        samples, found = compose_run(segments, group, spec, robot, q_held, scale, factor)
        pieces[:] = found
        return samples

    try:
        problem = build_problem(run_task, text, base_dir, compose=compose)
    except InputError as exc:
        if exc.field and exc.field.startswith("path"):
            exc.field = f"program[{group[0]}].{exc.field}"
        elif exc.field == "initial.angles" and group[0] > 0:
            exc.field = f"program[{group[0] - 1}].to"  # the joint move that ends at this run
        raise

    def refine(k: int) -> Run:
        return _run(task, text, base_dir, group, initial, a, factor * k)

    def refined(N: int) -> Problem:
        k = (N - 1) // max(problem.samples.N - 1, 1)
        if k * (problem.samples.N - 1) + 1 != N:
            raise ValueError(f"a program's run is refined by whole subdivisions, not to {N} samples")
        return refine(k).problem

    problem.refined = refined
    return Run(problem, tuple(pieces), refine)


def compose_run(segments: list[Segment], group: list[int], spec: TaskSpaceSpec, robot: Robot,
                q_held: np.ndarray | None, a: float, factor: int) -> tuple[PathSamples, list[Piece]]:
    """The run's samples (its pieces one after the other, joins shared, corners blended) and its pieces."""
    parts: list[tuple[str, str, int, PathSamples, float | None, float]] = []
    R0 = robot.frame_placement(q_held).rotation if q_held is not None else None
    for i in group:
        seg = segments[i]
        assert seg.path is not None
        p = seg.path
        try:
            own = sample_path(p.model_dump(exclude_none=True), coordinates=list(spec.coordinates),
                              orientation=spec.orientation, samples=factor * (p.samples - 1) + 1, time=p.time,
                              angle_scale=a, held_rotation=R0,
                              held_direction=R0[:, XYZ.index(spec.axis)] if R0 is not None else None)
        except InputError as exc:
            exc.field = f"program[{i}].{exc.field or 'path'}"
            raise
        n_gen = factor * (APPROACH_SAMPLES - 1) + 1
        if seg.approach is not None:
            parts.append((f"{seg.name}.approach", "approach", i, _straight(own, 0, seg.approach, spec, n_gen, True),
                          seg.speed, 0.0))
        parts.append((seg.name, "path", i, own, seg.speed, seg.blend))
        if seg.retreat is not None:
            parts.append((f"{seg.name}.retreat", "retreat", i, _straight(own, -1, seg.retreat, spec, n_gen, False),
                          seg.speed, 0.0))
    return _concatenate(parts, spec)


def _axis(smp: PathSamples, k: int, spec: TaskSpaceSpec) -> np.ndarray:
    if smp.directions is not None:
        return smp.directions[k]
    assert smp.rotations is not None
    return smp.rotations[k][:, XYZ.index(spec.axis)]


def _straight(own: PathSamples, k: int, length: float, spec: TaskSpaceSpec, n: int, before: bool) -> PathSamples:
    """The approach to sample k of `own` (before) or the retreat from it, along the tool axis."""
    cols = [XYZ.index(c) for c in spec.coordinates if c != "phi"]
    p = own.positions[k]
    a = _axis(own, k, spec)[cols]
    far = p - length * a
    u = np.linspace(0.0, 1.0, n)
    pos = np.outer(1 - u, far) + np.outer(u, p) if before else np.outer(1 - u, p) + np.outer(u, far)
    length_own = float(np.linalg.norm(np.diff(own.positions, axis=0), axis=1).sum())
    speed = length_own / float(own.t[-1] - own.t[0]) if length_own > 0 else 0.0
    duration = length / speed if speed > 0 else 1.0
    t = np.linspace(0.0, duration, n)

    def held(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else np.repeat(x[k][None], n, axis=0)

    return PathSamples(t=t, s=u, positions=pos, phi=held(own.phi), rotations=held(own.rotations),
                       directions=held(own.directions))


def _concatenate(parts: list[tuple[str, str, int, PathSamples, float | None, float]], spec: TaskSpaceSpec
                 ) -> tuple[PathSamples, list[Piece]]:
    arrays: list[PathSamples] = []
    pieces: list[Piece] = []
    t_end, N = 0.0, 0
    for j, (name, kind, index, smp, speed, blend) in enumerate(parts):
        if j:
            _check_meets(parts[j - 1][3], smp, name, index)
        shifted = replace(smp, t=smp.t - smp.t[0] + (t_end if j else smp.t[0]))
        first = max(N - 1, 0)
        arrays.append(shifted if not j else shifted.take(slice(1, None)))
        N += shifted.N - (1 if j else 0)
        t_end = float(shifted.t[-1])
        pieces.append(Piece(name, kind, index, first, N - 1, speed, blend))
    whole = PathSamples(t=np.concatenate([x.t for x in arrays]), s=np.zeros(N),
                        positions=np.vstack([x.positions for x in arrays]),
                        phi=_stack([x.phi for x in arrays]), rotations=_stack([x.rotations for x in arrays]),
                        directions=_stack([x.directions for x in arrays]))
    for j, piece in enumerate(pieces[:-1]):
        if piece.blend > 0:
            floor = max(piece.first, pieces[j - 1].blend_last + 1 if j else 0)
            whole, pieces[j] = blend_corner(whole, piece, floor, pieces[j + 1].last)
    t = whole.t
    span = t[-1] - t[0]
    return replace(whole, s=(t - t[0]) / span if span > 0 else np.zeros_like(t)), pieces


def _stack(xs: list[np.ndarray | None]) -> np.ndarray | None:
    return None if xs[0] is None else np.concatenate(xs)  # type: ignore[arg-type]


def _check_meets(prev: PathSamples, nxt: PathSamples, name: str, index: int) -> None:
    pairs = [(prev.positions, nxt.positions), (prev.phi, nxt.phi), (prev.rotations, nxt.rotations),
             (prev.directions, nxt.directions)]
    gap = max(float(np.linalg.norm(np.asarray(a[-1]) - np.asarray(b[0]))) for a, b in pairs
              if a is not None and b is not None)
    if gap > tolerances.JOIN:
        raise InputError(f"{name} starts {gap:.4g} (m or rad) from where the segment before it ends; "
                         "consecutive Cartesian segments meet (or put a move: joint between them)",
                         field=f"program[{index}].path")


def blend_corner(s: PathSamples, piece: Piece, floor: int, ceiling: int) -> tuple[PathSamples, Piece]:
    """The samples with the corner at `piece.last` blended (radius `piece.blend`, the module's
    Bezier), searching no further back than sample `floor` and no further on than `ceiling`."""
    J, rho = piece.last, piece.blend
    P = s.positions[J]
    a_i, a_lam = _at_distance(s.positions, J, -1, floor, rho, piece)
    b_i, b_lam = _at_distance(s.positions, J, 1, ceiling, rho, piece)
    t_a = s.t[a_i] + a_lam * (s.t[a_i + 1] - s.t[a_i])
    t_b = s.t[b_i - 1] + b_lam * (s.t[b_i] - s.t[b_i - 1])
    zone = np.arange(a_i + 1, b_i)
    if len(zone) < BLEND_SAMPLES:
        raise InputError(f"the blend of radius {rho:g} m holds {len(zone)} path samples, fewer than {BLEND_SAMPLES}: "
                         "raise the segments' samples or the radius", field=f"program[{piece.index}].blend")
    A = s.positions[a_i] + a_lam * (s.positions[a_i + 1] - s.positions[a_i])
    B = s.positions[b_i - 1] + b_lam * (s.positions[b_i] - s.positions[b_i - 1])
    u = (s.t[zone] - t_a) / (t_b - t_a)
    pos = s.positions.copy()
    pos[zone] = np.outer((1 - u) ** 2, A) + np.outer(2 * u * (1 - u), P) + np.outer(u**2, B)
    rot, drc, phi = s.rotations, s.directions, s.phi
    if rot is not None:
        ra, rb = _slerp_rot(rot[a_i], rot[a_i + 1], a_lam), _slerp_rot(rot[b_i - 1], rot[b_i], b_lam)
        rot = rot.copy()
        rot[zone] = np.stack([_slerp_rot(ra, rb, x) for x in u])
    if drc is not None:
        da, db = _slerp_dir(drc[a_i], drc[a_i + 1], a_lam), _slerp_dir(drc[b_i - 1], drc[b_i], b_lam)
        drc = drc.copy()
        drc[zone] = np.stack([_slerp_dir(da, db, x) for x in u])
    if phi is not None:
        fa = phi[a_i] + a_lam * (phi[a_i + 1] - phi[a_i])
        fb = phi[b_i - 1] + b_lam * (phi[b_i] - phi[b_i - 1])
        phi = phi.copy()
        phi[zone] = fa + u * (fb - fa)
    out = replace(s, positions=pos, rotations=rot, directions=drc, phi=phi)
    return out, replace(piece, blend_first=int(zone[0]), blend_last=int(zone[-1]))


def _at_distance(P: np.ndarray, J: int, step: int, stop: int, rho: float, piece: Piece) -> tuple[int, float]:
    """Where the polyline P[J], P[J + step], ... first reaches distance rho from P[J]: the sample
    index i (the interval [i, i + 1] going back, [i - 1, i] going on) and the fraction along it."""
    k = J
    while True:
        k2 = k + step
        if (k2 < stop) if step < 0 else (k2 > stop):
            raise InputError(f"the blend radius {rho:g} m is larger than the stretch of path beside the corner",
                             field=f"program[{piece.index}].blend")
        if np.linalg.norm(P[k2] - P[J]) >= rho:
            break
        k = k2
    d0, d = P[k] - P[J], P[k2] - P[k]
    # |d0 + lam d| = rho, the root in [0, 1]
    qa, qb, qc = d @ d, 2 * d0 @ d, d0 @ d0 - rho**2
    lam = float((-qb + np.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa))
    return (k2, 1 - lam) if step < 0 else (k2, lam)


def _slerp_rot(Ra: np.ndarray, Rb: np.ndarray, u: float) -> np.ndarray:
    return Ra @ pin.exp3(u * pin.log3(Ra.T @ Rb))


def _slerp_dir(da: np.ndarray, db: np.ndarray, u: float) -> np.ndarray:
    w = np.cross(da, db)
    ang = float(np.arctan2(np.linalg.norm(w), da @ db))
    if ang < tolerances.JOIN:
        return da
    axis = w / np.linalg.norm(w)
    return np.asarray(pin.exp3(u * ang * axis) @ da)
