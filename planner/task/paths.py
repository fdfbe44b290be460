"""End-effector paths: a registry of path kinds.

A path maps time t in [t0, t1] to the desired task coordinates. `sample_path`
evaluates it at N points and returns `PathSamples` in SI units. Each kind
(`expression`, `line`, `circle`, `waypoints`, `point`) is one function
registered in `PATH_KINDS`: it takes the kind's task-file section and the
sample grid and returns the coordinate values (file units, in the order of
`coordinates`) and, where the kind prescribes them, the rotations. Adding a
kind is one function, one `@path_kind` line and one key in the task schema.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import InputError, UnknownNameError
from planner.task.expressions import Expression

CLOSED_TOL = tolerances.CLOSED_PATH  # m|rad: a path whose last task values are this close to its first is closed


@dataclass(frozen=True)
class PathSamples:
    """The sampled path, SI units. Arrays have N rows."""

    t: np.ndarray  # s
    s: np.ndarray  # path parameter in [0, 1]
    positions: np.ndarray  # N x (number of position coordinates), m
    phi: np.ndarray | None  # N, rad (planar orientation)
    rotations: np.ndarray | None  # N x 3 x 3 (orientation: full)
    directions: np.ndarray | None  # N x 3 unit vectors (orientation: axis)

    @property
    def N(self) -> int:
        return len(self.t)

    def take(self, rows: np.ndarray | slice) -> PathSamples:
        """These samples' rows `rows` (indices, in any order, or a slice) of every array."""

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return PathSamples(t=self.t[rows], s=self.s[rows], positions=self.positions[rows], phi=pick(self.phi),
                           rotations=pick(self.rotations), directions=pick(self.directions))

    @property
    def closed(self) -> bool:
        """The last sample's task values equal the first's."""
        if self.N < 2:
            return False
        pairs = [(self.positions[0], self.positions[-1])]
        if self.phi is not None:
            pairs.append((np.exp(1j * self.phi[0]), np.exp(1j * self.phi[-1])))
        for a in (self.rotations, self.directions):
            if a is not None:
                pairs.append((a[0], a[-1]))
        return all(np.allclose(x, y, rtol=0, atol=CLOSED_TOL) for x, y in pairs)

    def cycles(self, k: int) -> PathSamples:
        """This closed path run k times: k (N - 1) + 1 samples, time and s continuing."""
        if k == 1:
            return self
        N = self.N
        idx = np.concatenate([np.arange(N)] + [np.arange(1, N)] * (k - 1))
        cycle = np.repeat(np.arange(k), N - 1)
        lap = np.concatenate([[0], cycle])
        tiled = self.take(idx)
        phi = None if self.phi is None else self.phi[idx] + lap * (self.phi[-1] - self.phi[0])
        return replace(tiled, t=tiled.t + lap * (self.t[-1] - self.t[0]), s=(tiled.s + lap) / k, phi=phi)


def quat_wxyz_to_matrix(quaternion: Sequence[float], *, field: str) -> np.ndarray:
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < tolerances.TINY:
        raise InputError("a quaternion is four numbers [w, x, y, z], not all zero", field=field)
    return pin.Quaternion(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix()


def rpy_to_matrix(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw about fixed x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll)), radians."""
    r, p, y = (float(v) for v in rpy)
    return pin.rpy.rpyToMatrix(r, p, y)  # R = Rz(yaw) Ry(pitch) Rx(roll)


def _circle_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = normal / np.linalg.norm(normal)
    ref = np.array([1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.array([0, 1.0, 0])
    u = ref - (ref @ nrm) * nrm
    u /= np.linalg.norm(u)
    return u, np.cross(nrm, u)


@dataclass(frozen=True)
class PathGrid:
    """Where a path kind is sampled: times t (N), path parameter s in [0, 1], the task's
    coordinates and orientation, and the file's angle unit (radians per unit)."""

    t: np.ndarray
    s: np.ndarray
    coordinates: tuple[str, ...]
    orientation: str
    angle_scale: float
    time: tuple[float, float]

    def vector(self, v: Sequence[float], field: str) -> np.ndarray:
        """One value per coordinate, in the order of `coordinates`."""
        a = np.asarray(v, dtype=float)
        if a.shape != (len(self.coordinates),):
            raise InputError(f"expected {len(self.coordinates)} values (order {list(self.coordinates)}), got "
                             f"{a.size}", field=field)
        return a


KindResult = tuple[np.ndarray, np.ndarray | None]  # values (N x len(coordinates)), rotations or None
# (the task file's whole `path` section, the grid) -> values and rotations
PathKind = Callable[[Mapping[str, Any], PathGrid], KindResult]
PATH_KINDS: dict[str, PathKind] = {}


def path_kind(name: str) -> Callable[[PathKind], PathKind]:
    """Register a path kind under its task-file key."""

    def register(fn: PathKind) -> PathKind:
        PATH_KINDS[name] = fn
        return fn

    return register


@path_kind("expression")
def _expression(path: Mapping[str, Any], g: PathGrid) -> KindResult:
    spec = path["expression"]
    missing = [c for c in g.coordinates if c not in spec]
    extra = [c for c in spec if c not in g.coordinates]
    if missing or extra:
        raise InputError(f"needs exactly one formula per coordinate {list(g.coordinates)}; "
                         + (f"missing {missing}" if missing else f"not a coordinate: {extra}"), field="path.expression")
    values = np.zeros((len(g.t), len(g.coordinates)))
    for i, c in enumerate(g.coordinates):
        values[:, i] = Expression(spec[c], field=f"path.expression.{c}")(g.t)
    return values, None


@path_kind("line")
def _line(path: Mapping[str, Any], g: PathGrid) -> KindResult:
    spec = path["line"]
    start = g.vector(spec["start"], "path.line.start")
    end = g.vector(spec["end"], "path.line.end")
    return start + np.outer(g.s, end - start), None


@path_kind("point")
def _point(path: Mapping[str, Any], g: PathGrid) -> KindResult:
    return g.vector(path["point"], "path.point")[None, :], None


@path_kind("circle")
def _circle(path: Mapping[str, Any], g: PathGrid) -> KindResult:
    c = path["circle"]
    if "phi" in g.coordinates:
        raise InputError("a circle prescribes positions only; remove 'phi'", field="path.coordinates")
    center = np.asarray(c["center"], dtype=float)
    if center.shape not in ((2,), (3,)):
        raise InputError("center needs 2 or 3 values", field="path.circle.center")
    center3 = np.append(center, 0.0) if center.size == 2 else center
    normal = np.asarray(c.get("normal") or [0, 0, 1], dtype=float)
    if normal.shape != (3,) or np.linalg.norm(normal) == 0:
        raise InputError("normal must be a non-zero 3-vector", field="path.circle.normal")
    radius = float(c["radius"])
    if not radius > 0:
        raise InputError("radius must be positive", field="path.circle.radius")
    u, v = _circle_basis(normal)
    ang = float(c.get("start_angle", 0.0)) * g.angle_scale + 2 * np.pi * float(c.get("turns", 1.0)) * g.s
    pts = center3 + radius * (np.outer(np.cos(ang), u) + np.outer(np.sin(ang), v))
    idx = {"x": 0, "y": 1, "z": 2}
    return pts[:, [idx[k] for k in g.coordinates]], None


@path_kind("waypoints")
def _waypoints(path: Mapping[str, Any], g: PathGrid) -> KindResult:
    # scipy's interpolation and rotations load in a third of a second: only this kind needs them
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, Slerp

    wps, field = path["waypoints"], "path.waypoints"
    t0, t1 = g.time
    tw = np.array([float(w["t"]) for w in wps])
    if len(wps) < 2 or np.any(np.diff(tw) <= 0):
        raise InputError("needs at least two waypoints with strictly increasing t", field=field)
    if tw[0] > t0 + tolerances.TINY or tw[-1] < t1 - tolerances.TINY:
        raise InputError(f"waypoints span [{tw[0]}, {tw[-1]}] but path.time is [{t0}, {t1}]", field=field)
    P = np.stack([g.vector(w["position"], f"{field}[{i}].position") for i, w in enumerate(wps)])
    if path.get("interpolation", "linear") == "cubic" and len(wps) >= 3:
        values = CubicSpline(tw, P, axis=0, bc_type="natural")(g.t)
    else:
        values = np.stack([np.interp(g.t, tw, P[:, j]) for j in range(P.shape[1])], axis=1)
    quats = [w.get("quaternion") for w in wps]
    if not any(q is not None for q in quats):
        return values, None
    if g.orientation != "full" or any(q is None for q in quats):
        raise InputError("quaternions need orientation: full and one on every waypoint", field=field)
    Rw = Rotation.from_matrix(
        np.stack([quat_wxyz_to_matrix(q, field=f"{field}[{i}].quaternion") for i, q in enumerate(quats)]))
    return values, Slerp(tw, Rw)(g.t).as_matrix()


def sample_path(
    path: Mapping[str, Any],
    *,
    coordinates: Sequence[str],
    orientation: str,
    samples: int,
    time: tuple[float, float],
    angle_scale: float,
    held_rotation: np.ndarray | None,
    held_direction: np.ndarray | None,
) -> PathSamples:
    """Sample the path's kind (validated by the task schema) at `samples` points.

    `angle_scale` converts the file's angle unit to radians (phi, rpy,
    start_angle). `held_rotation` / `held_direction` are the orientation
    targets to hold when the file gives none (the initial configuration's).
    """
    given = [k for k in PATH_KINDS if path.get(k) is not None]
    if len(given) != 1:
        raise UnknownNameError("path kind", ", ".join(given) or "none", list(PATH_KINDS), field="path")
    kind = given[0]
    t0, t1 = time
    t = np.linspace(t0, t1, samples) if kind != "point" and samples > 1 else np.array([t0])
    s = (t - t0) / (t1 - t0) if t1 > t0 else np.zeros_like(t)
    grid = PathGrid(t, s, tuple(coordinates), orientation, angle_scale, (t0, t1))
    values, rotations = PATH_KINDS[kind](path, grid)
    N = len(t)
    pos_coords = [c for c in coordinates if c != "phi"]
    positions = values[:, [list(coordinates).index(c) for c in pos_coords]] if pos_coords else np.zeros((N, 0))
    phi = values[:, list(coordinates).index("phi")] * angle_scale if "phi" in coordinates else None
    if orientation == "full" and rotations is None:
        rotations = np.repeat(_held_rotation(path, angle_scale, held_rotation)[None], N, axis=0)
    directions = None
    if orientation == "axis":
        d = _direction(path, held_direction)
        directions = np.repeat((d / np.linalg.norm(d))[None], N, axis=0)
    return PathSamples(t=t, s=s, positions=positions, phi=phi, rotations=rotations, directions=directions)


def _held_rotation(path: Mapping[str, Any], angle_scale: float, held: np.ndarray | None) -> np.ndarray:
    if path.get("rotation") is not None:
        return quat_wxyz_to_matrix(path["rotation"], field="path.rotation")
    if path.get("rpy") is not None:
        rpy = np.asarray(path["rpy"], dtype=float)
        if rpy.shape != (3,):
            raise InputError("rpy needs [roll, pitch, yaw]", field="path.rpy")
        return rpy_to_matrix(rpy * angle_scale)
    if held is not None:
        return held
    raise InputError("orientation: full needs rotation or rpy when initial is 'optimal'", field="path.rotation")


def _direction(path: Mapping[str, Any], held: np.ndarray | None) -> np.ndarray:
    if path.get("direction") is not None:
        d = np.asarray(path["direction"], dtype=float)
        if d.shape != (3,) or np.linalg.norm(d) == 0:
            raise InputError("direction must be a non-zero 3-vector", field="path.direction")
        return d
    if held is not None:
        return held
    raise InputError("orientation: axis needs direction when initial is 'optimal'", field="path.direction")
