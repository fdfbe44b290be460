"""The robot among its obstacles: collision geometry and exact clearances.

Robot geometry is the URDF's `<collision>` elements (meshes included) read with
Pinocchio's geometry model, locked joints removed as the robot's model was; the
built-in planar arms get a capsule per link of radius `link_radius`.
Obstacles are coal shapes fixed in the world. Distances are coal's, between the
robot's links and every obstacle, and between the robot's own links except
adjacent ones and the pairs the robot's SRDF disables.

`CollisionScene.clearance(Q)` is the smallest distance over all checked pairs
at every row of Q, measured on the collision geometry itself, with the pair.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import InputError, UnknownNameError
from planner.model.cover import CoverRows, SphereCover
from planner.model.meshes import load_mesh
from planner.model.robotfile import file_geometry
from planner.model.robots import Robot
from planner.model.spheres import (
    RobotSpheres,
    capsule_spheres,
    point_box,
    point_segment,
    shape_spheres,
    smooth_min,
)
from planner.model.symbolic import SymbolicModel
from planner.numerics.codegen import NumpyFunction, compiled

# spheres a quarter radius apart along an axis (`ObstacleSpec.spheres`) fall short of the capsule
# or cylinder side round them by at most 1 - sqrt(1 - 1/64) of its radius
AXIS_SPHERES_INSIDE = tolerances.AXIS_SPHERES_INSIDE
LOWER_CHUNK = 1024  # configurations per call of a planar arm's lower bound


@dataclass(frozen=True)
class ObstacleSpec:
    """An obstacle in SI units: a coal shape and its placement in the world."""

    name: str
    shape: Any  # coal.ShapeBase or coal.BVHModelBase
    placement: pin.SE3
    kind: str = "sphere"
    radius: float = 0.0
    length: float = 0.0

    def spheres(self) -> list[tuple[np.ndarray, float]]:
        """Spheres (centre, radius) covering a sphere or a capsule's axis, at most a quarter
        radius apart (for the avoidance constraints; clearances are measured on the shape)."""
        if self.kind == "sphere":
            return [(self.placement.translation.copy(), self.radius)]
        count = int(np.ceil(self.length / (0.25 * self.radius))) + 1
        axis = self.placement.rotation[:, 2]
        c = self.placement.translation
        return [(c + s * axis, self.radius) for s in np.linspace(-self.length / 2, self.length / 2, count)]

    def distance_from(self, c: ca.SX | ca.DM) -> ca.SX:
        """Distance [m] from the point c to this obstacle, never more than to the shape itself
        (a cylinder as the capsule around it, a mesh as its covering spheres)."""
        if self.kind == "sphere":
            return ca.sqrt(ca.sumsqr(c - ca.DM(self.placement.translation)) + tolerances.SQRT_GUARD) - self.radius
        if self.kind in ("capsule", "cylinder"):
            z = self.placement.rotation[:, 2] * self.length / 2
            p = self.placement.translation
            return point_segment(c, ca.DM(p - z), ca.DM(p + z)) - self.radius
        if self.kind == "box":
            return point_box(c, self.placement, np.asarray(self.shape.halfSide))
        cover = shape_spheres(self.shape, self.placement)
        return ca.mmin(ca.vertcat(*[ca.sqrt(ca.sumsqr(c - ca.DM(x)) + tolerances.SQRT_GUARD) - r
                                    for x, r in zip(cover.centres, cover.radii, strict=True)]))


@dataclass(frozen=True)
class Clearance:
    distance: np.ndarray  # N, m (negative: penetration depth where coal reports it)
    pair: list[str]  # N, "link|obstacle" or "link|link"


class CollisionScene:
    """Robot links and obstacles in one Pinocchio geometry model, with the pairs to check."""

    def __init__(self, robot: Robot, obstacles: list[ObstacleSpec], *, self_collision: bool,
                 link_radius: float = 0.05, sym: SymbolicModel | None = None) -> None:
        self.robot = robot
        self._sym = sym  # the robot's symbolic model (built on first use when not given)
        self.specs = obstacles
        self.link_radius = link_radius
        geom = _robot_geometry(robot, link_radius)
        self.link_count = len(geom.geometryObjects)
        for ob in obstacles:
            geom.addGeometryObject(pin.GeometryObject(ob.name, 0, ob.placement, ob.shape))
        self.names = [g.name for g in geom.geometryObjects]
        links = range(self.link_count)
        pairs = [(i, j) for i in links for j in range(self.link_count, len(self.names))]
        if self_collision:
            pairs += [(i, j) for i in links for j in links if i < j and self._may_touch(geom, i, j)]
        for i, j in pairs:
            geom.addCollisionPair(pin.CollisionPair(i, j))
        srdf = _srdf(robot)
        if self_collision and srdf is not None:
            pin.removeCollisionPairs(robot.model, geom, str(srdf))  # the pairs the SRDF disables
        self.pairs = [(int(p.first), int(p.second)) for p in geom.collisionPairs]
        self.geom = geom
        self.data = robot.model.createData()
        self.gdata = _precise(geom.createData())
        self._last: tuple[tuple, Clearance] | None = None  # the last configurations measured, and what

    def _may_touch(self, geom: pin.GeometryModel, i: int, j: int) -> bool:
        """Not the same or adjacent bodies (their geometries meet at the joint by design)."""
        a, b = geom.geometryObjects[i].parentJoint, geom.geometryObjects[j].parentJoint
        parents = self.robot.model.parents
        return a != b and parents[a] != b and parents[b] != a

    def symbolic(self, sym: Any, margin: float) -> ca.Function | None:
        """q -> distance - (margin + radii) for a planar arm's links (`sym` its SymbolicModel):
        against a sphere, capsule or cylinder obstacle exactly (capsule axes as spheres of its
        radius at most a quarter radius apart), against a box or mesh through the spheres that
        cover the capsule (`link_spheres`); and, with self-collision, every checked pair of
        non-adjacent links as the spheres covering one against the other's axis segment. None for a
        URDF robot (`cover_function`) or where there are no rows."""
        if self.robot.source is not None:
            return None
        ends = self._planar_ends(sym)
        rows = self._planar_obstacle_rows(ends, margin)
        for i, j in self.pairs:
            if j < self.link_count:  # two links of the arm
                rows += [point_segment(c, ends[j], ends[j + 1]) - (r + self.link_radius + margin)
                         for c, r in self._planar_link_spheres(ends, i)]
        return ca.Function("clearance", [sym.q], [ca.vertcat(*rows)]) if rows else None

    def _planar_obstacle_rows(self, ends: list[ca.SX], margin: float) -> list[ca.SX]:
        """A planar arm's link capsules (end points `ends`) against every obstacle, less the margin."""
        rows = []
        for ob in self.specs:
            if ob.kind in ("sphere", "capsule", "cylinder"):
                for a, b in zip(ends[:-1], ends[1:], strict=True):
                    for c, r in ob.spheres():
                        rows.append(point_segment(ca.DM(c), a, b) - (self.link_radius + r + margin))
            else:
                rows += [ob.distance_from(c) - (r + margin) for i in range(self.link_count)
                         for c, r in self._planar_link_spheres(ends, i)]
        return rows

    def obstacle_function(self, sym: Any, margin: float, softness: float) -> ca.Function | None:
        """q -> the smooth minimum (`smooth_min`, `softness` m) of the links' cover distances to
        every obstacle less `margin` (a planar arm's capsule rows, as in `symbolic`); at most the
        smallest, so >= 0 keeps the margin from every obstacle. None without obstacles. Not the
        self-collision pairs (a URDF robot's rows depend on the plan: `cover_rows`)."""
        if not self.specs:
            return None
        if self.robot.source is None:
            d = ca.vertcat(*self._planar_obstacle_rows(self._planar_ends(sym), margin))
        else:
            d = ca.vertcat(*[ob.distance_from(c) - (r + margin) for c, r in self.link_spheres(sym)
                             for ob in self.specs])
        return ca.Function("obstacle_clearance", [sym.q], [smooth_min(d, softness)])

    def _planar_ends(self, sym: Any) -> list[ca.SX]:
        """A planar arm's link end points from the base (symbolic)."""
        return [ca.SX.zeros(3)] + [sym.frame_pose(f"link{j}").p for j in range(1, self.robot.n + 1)]

    def link_spheres(self, sym: Any) -> list[tuple[ca.SX, float]]:
        """The links as spheres (symbolic world centre, radius [m]) that cover them: a planar
        arm's capsules as spheres along each link, a URDF robot's sphere cover."""
        if self.robot.source is not None:
            return list(zip(self.spheres.world(sym.joint_poses), self.spheres.radii.tolist(), strict=True))
        ends = self._planar_ends(sym)
        return [sphere for i in range(self.link_count) for sphere in self._planar_link_spheres(ends, i)]

    def _planar_link_spheres(self, ends: list[ca.SX], i: int) -> list[tuple[ca.SX, float]]:
        """Spheres (symbolic world centre, radius [m]) covering planar link i's capsule."""
        obj = self.geom.geometryObjects[i]
        cover = capsule_spheres(np.zeros(3), np.array([2 * obj.geometry.halfLength, 0.0, 0.0]), self.link_radius)
        a, b = ends[i], ends[i + 1]
        return [(a + t * (b - a), float(r)) for t, r in zip(np.linspace(0.0, 1.0, len(cover.radii)), cover.radii,
                                                            strict=True)]

    def obstacle_index(self, names: list[str] | None, field: str) -> list[int]:
        """Indices of the obstacles `names` (None: all); UnknownNameError lists those that exist."""
        if names is None:
            return list(range(len(self.specs)))
        have = [o.name for o in self.specs]
        for name in names:
            if name not in have:
                raise UnknownNameError("obstacle", name, have, field=field)
        return [have.index(n) for n in names]

    # ---- the sphere cover of a URDF robot (`planner.model.cover`) ---------------------------
    @cached_property
    def sym(self) -> SymbolicModel:
        return self._sym if self._sym is not None else SymbolicModel(self.robot)

    @cached_property
    def cover(self) -> SphereCover:
        return SphereCover(self.robot, self.geom, self.link_count, self.pairs, self.specs, lambda: self.sym)

    @property
    def spheres(self) -> RobotSpheres:
        return self.cover.spheres

    @property
    def sphere_pairs(self) -> np.ndarray:
        return self.cover.sphere_pairs

    def cover_distances(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.cover.cover_distances(Q)

    def cover_rows(self, Q: np.ndarray, margin: float) -> CoverRows:
        return self.cover.cover_rows(Q, margin)

    def cover_function(self, joint_poses: list, q: ca.SX, rows: CoverRows, margin: float) -> ca.Function | None:
        return self.cover.cover_function(joint_poses, q, rows, margin)

    def row_pairs(self, rows: CoverRows) -> list[tuple[int, int]]:
        return self.cover.row_pairs(rows)

    def pair_distances(self, q: np.ndarray) -> dict[tuple[int, int], float]:
        """Exact distance [m] of every checked geometry pair at q."""
        pin.computeDistances(self.robot.model, self.data, self.geom, self.gdata, self.robot.pin_q(q))
        return {pair: r.min_distance for pair, r in zip(self.pairs, self.gdata.distanceResults, strict=True)}

    def clearance(self, Q: np.ndarray, *, remembered: bool = True) -> Clearance:
        """The smallest pair distance [m] at every row of Q (model coordinates), and its pair,
        measured by coal on the collision geometry. For a URDF robot the pairs are measured in
        the order of their cover distance, a lower bound, until the next bound exceeds the
        smallest distance found (1 mm to spare: coal's penetration depths are estimates).
        `remembered`: the last configurations measured are answered from memory."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        key = (Q.shape, Q.tobytes())
        # the avoidance and the final check measure one plan: the second asks from memory
        if not remembered or self._last is None or self._last[0] != key:
            self._last = (key, self._clearance_all(Q) if self.robot.source is None or not self.pairs
                          else self._clearance_ordered(Q))
        return self._last[1]

    def remember(self, Q: np.ndarray, measured: Clearance) -> None:
        """Answer `clearance(Q)` from `measured` (coal's measurement of Q's rows, made in parts)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        self._last = ((Q.shape, Q.tobytes()), measured)

    def keeps(self, Q: np.ndarray, margin: float) -> np.ndarray:
        """Per row of Q: whether its clearance (`clearance`, coal on the collision geometry) is at
        least `margin` [m]. coal measures only the rows that a lower bound of their clearance
        (`lower_bounds`) does not put above the margin: the answer is `clearance`'s, at a
        fraction of its cost where most rows are clear by far (the nodes of a manifold sweep)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = self.lower_bounds(Q) >= margin
        undecided = np.flatnonzero(~out)
        if undecided.size:
            out[undecided] = self.clearance(Q[undecided], remembered=False).distance >= margin
        return out

    def lower_bounds(self, Q: np.ndarray) -> np.ndarray:
        """Per row of Q: at most its clearance [m], from the sphere cover of the links (a URDF
        robot) or a planar arm's capsules against the obstacles (`symbolic`, less
        AXIS_SPHERES_INSIDE of a capsule or cylinder obstacle's radius), in one mapped call; +inf
        where no pair is checked."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if not len(Q) or not self.pairs:
            return np.full(len(Q), np.inf)
        if self.robot.source is not None:
            return self.cover.pair_lower_bounds(Q).min(axis=1)
        f = self._planar_lower
        if f is None:
            return np.full(len(Q), np.inf)
        slack = max([AXIS_SPHERES_INSIDE * o.radius for o in self.specs if o.kind in ("capsule", "cylinder")],
                    default=0.0)
        padded = np.vstack([Q, np.repeat(Q[-1:], -len(Q) % LOWER_CHUNK, axis=0)])
        out = np.concatenate([f(block.T)[0].ravel() for block in np.split(padded, len(padded) // LOWER_CHUNK)])
        return out[:len(Q)] - slack

    @cached_property
    def _planar_lower(self) -> NumpyFunction | None:
        """LOWER_CHUNK configurations (columns) -> the least of a planar arm's clearance rows
        without margin (`symbolic`) at each, compiled."""
        f = self.symbolic(self.sym, 0.0)
        if f is None:
            return None
        q = ca.SX.sym("q", self.robot.n)
        least = ca.Function("planar_lower_bound", [q], [ca.mmin(f(q))])
        return NumpyFunction(compiled(least).map(LOWER_CHUNK))

    def _clearance_ordered(self, Q: np.ndarray) -> Clearance:
        lower = self.cover.pair_lower_bounds(Q)
        dist = np.full(len(Q), np.inf)
        which: list[str] = []
        for k, q in enumerate(Q):
            pin.updateGeometryPlacements(self.robot.model, self.data, self.geom, self.gdata, self.robot.pin_q(q))
            best, arg = np.inf, -1
            for m in np.argsort(lower[k], kind="stable"):
                if lower[k, m] >= best + tolerances.BOUND_SKIP:
                    break
                d = pin.computeDistance(self.geom, self.gdata, int(m)).min_distance
                if d < best:
                    best, arg = d, int(m)
            dist[k] = best
            which.append(self._pair_name(arg))
        return Clearance(dist, which)

    def _pair_name(self, m: int) -> str:
        """'link|obstacle' or 'link|link' of checked pair m."""
        i, j = self.pairs[m]
        return f"{self.names[i]}|{self.names[j]}"

    def _clearance_all(self, Q: np.ndarray) -> Clearance:
        dist = np.full(len(Q), np.inf)
        which: list[str] = []
        for k, q in enumerate(Q):
            pin.computeDistances(self.robot.model, self.data, self.geom, self.gdata, self.robot.pin_q(q))
            values = [r.min_distance for r in self.gdata.distanceResults]
            if not values:
                which.append("")
                continue
            m = int(np.argmin(values))
            dist[k] = values[m]
            which.append(self._pair_name(m))
        return Clearance(dist, which)


def frame_clearance(scene: CollisionScene, Q: np.ndarray, name: str) -> float | None:
    """Smallest distance [m] from the robot's task frame, at the configurations Q, to the
    obstacle `name` of `scene` (a sphere, capsule or box: exact; None for a cylinder or a mesh,
    whose point distances here are bounds). Where it is below a planar arm's link radius plus
    the margin, no configuration on the path keeps the margin."""
    spec = next((o for o in scene.specs if o.name == name), None)
    if spec is None or spec.kind not in ("sphere", "capsule", "box"):
        return None
    fid = scene.robot.frame_id()
    out = np.inf
    for q in np.atleast_2d(Q):
        pin.framesForwardKinematics(scene.robot.model, scene.data, scene.robot.pin_q(q))
        p = scene.data.oMf[fid].translation
        out = min(out, float(spec.distance_from(ca.DM(p))))
    return out


def _precise(gdata: pin.GeometryData) -> pin.GeometryData:
    """`gdata` with coal's GJK tolerance at `tolerances.GJK` on every pair: witness points
    precise enough for a distance gradient (`planner.model.witness`)."""
    for request in gdata.distanceRequests:
        request.gjk_tolerance = tolerances.GJK
    return gdata


def _srdf(robot: Robot) -> Path | None:
    """The robot's SRDF: the one given (`robot.srdf`), else the one next to its file
    (example-robot-data: ../srdf/<name>.srdf)."""
    if robot.srdf is not None:
        if not robot.srdf.is_file():
            raise InputError(f"SRDF file {str(robot.srdf)!r} does not exist", field="robot.srdf")
        return robot.srdf
    if robot.source is None:
        return None
    folder = robot.source.parent.parent / "srdf"
    found = sorted(folder.glob(f"{robot.source.stem}*.srdf")) if folder.is_dir() else []
    return found[0] if found else None


def _robot_geometry(robot: Robot, link_radius: float) -> pin.GeometryModel:
    if robot.source is None:
        return _planar_capsules(robot, link_radius)
    geom = file_geometry(robot, pin.GeometryType.COLLISION)
    if not geom.geometryObjects:
        raise InputError(f"robot {robot.name!r} has no collision geometry (<collision> elements): an environment "
                         "needs it to keep clear of obstacles", field="environment")
    return geom


def _planar_capsules(robot: Robot, radius: float) -> pin.GeometryModel:
    """A capsule of `radius` along every link of a built-in planar arm."""
    import coal

    return planar_link_geometry(robot, lambda length: coal.Capsule(radius, length))


def planar_link_geometry(robot: Robot, shape: Callable[[float], Any]) -> pin.GeometryModel:
    """One `shape(length)` (a capsule or cylinder along its z axis) per link of a built-in planar
    arm, turned onto the link's x axis and centred on it, named link1, link2, ..."""
    model = robot.model
    geom = pin.GeometryModel()
    tip = model.frames[robot.frame_id()].placement.translation
    for jid in range(1, model.njoints):
        end = model.jointPlacements[jid + 1].translation if jid + 1 < model.njoints else tip
        length = float(np.linalg.norm(end))
        place = pin.SE3(pin.utils.rotate("y", np.pi / 2), np.array([length / 2, 0.0, 0.0]))
        geom.addGeometryObject(pin.GeometryObject(f"link{jid}", jid, place, shape(length)))
    return geom


def planar3(v: Any) -> np.ndarray:
    """A point of the task file: [x, y] means z = 0 (planar arms)."""
    a = np.asarray(v, dtype=float)
    return np.append(a, 0.0) if a.size == 2 else a


def obstacle(spec: dict[str, Any], angle_scale: float, base_dir: Path, field: str) -> ObstacleSpec:
    """An obstacle of the task file (validated by the schema) as a coal shape and placement."""
    import coal

    shape = spec["shape"]
    name = spec["name"]
    rotation = np.eye(3)
    if spec.get("rotation") is not None:
        w, x, y, z = spec["rotation"]
        rotation = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    elif spec.get("rpy") is not None:
        r, p, yaw = (float(v) * angle_scale for v in spec["rpy"])
        rotation = pin.rpy.rpyToMatrix(r, p, yaw)
    if shape == "sphere":
        return ObstacleSpec(name, coal.Sphere(spec["radius"]), pin.SE3(np.eye(3), planar3(spec["center"])),
                            "sphere", float(spec["radius"]))
    if shape == "box":
        return ObstacleSpec(name, coal.Box(*map(float, spec["size"])), pin.SE3(rotation, planar3(spec["center"])),
                            "box")
    if shape in ("capsule", "cylinder"):
        a, b = planar3(spec["start"]), planar3(spec["end"])
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length == 0:
            raise InputError("start and end must differ", field=f"{field}.end")
        z = axis / length
        helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        cls = coal.Capsule if shape == "capsule" else coal.Cylinder
        return ObstacleSpec(name, cls(spec["radius"], length), pin.SE3(R, 0.5 * (a + b)), shape, float(spec["radius"]),
                            length)
    path = Path(spec["file"])
    path = path if path.is_absolute() else base_dir / path
    mesh = load_mesh(path, f"{field}.file")
    return ObstacleSpec(name, mesh, pin.SE3(rotation, planar3(spec.get("position") or [0, 0, 0])), "mesh")
