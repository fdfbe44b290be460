"""The sphere cover of a URDF robot's links among its obstacles: the avoidance rows.

The cover (`planner.model.spheres.RobotSpheres`) contains the links, so its distances
are lower bounds of the exact ones (coal on the collision geometry): `CoverRows` name
the rows worth a constraint along a plan, `cover_function` makes them a CasADi function,
and `pair_lower_bounds` bounds every checked pair from below.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.model.robots import Robot
from planner.model.spheres import RobotSpheres
from planner.model.symbolic import SymbolicModel
from planner.numerics.codegen import NumpyFunction, compiled

_COVERS: dict[tuple, RobotSpheres] = {}  # by URDF and locked joints: fitting a cover takes a fraction of a second
INFLUENCE = 0.05  # m: cover pairs farther apart than margin + this along a plan get no avoidance row
MAPS_KEPT = 16  # mapped cover functions kept per cover, by batch size


@dataclass(frozen=True)
class CoverRows:
    """Which avoidance rows a clearance function has: (sphere, obstacle) and (sphere, sphere),
    and how far below 0 each may go (`relaxed`, m, <= 0; empty: none may). A cover row that is
    negative where the plan is held (or where the exact pair keeps the margin) is relaxed to that
    value: the cover is larger than the link, and the exact clearance decides."""

    obstacle: tuple[tuple[int, int], ...]
    self_pairs: tuple[tuple[int, int], ...]
    relaxed: tuple[float, ...] = ()

    def __len__(self) -> int:
        return len(self.obstacle) + len(self.self_pairs)

    def relax(self, values: np.ndarray) -> CoverRows:
        """These rows allowed down to min(0, values) per row, less 1 mm (a midpoint of a step
        from a held sample may dip below both ends)."""
        low = np.minimum(0.0, np.asarray(values, dtype=float))
        low = np.where(low < 0.0, low - tolerances.ROW_RELAX_SPARE, 0.0)
        return CoverRows(self.obstacle, self.self_pairs, tuple(float(v) for v in np.round(low, 6)))


class SphereCover:
    """The cover of `robot`'s links (geometry objects 0..link_count-1 of `geom`) against the
    obstacles `specs` (geometry objects link_count.. ) and itself, for the checked `pairs`."""

    def __init__(self, robot: Robot, geom: pin.GeometryModel, link_count: int, pairs: list[tuple[int, int]],
                 specs: list[Any], sym: Callable[[], SymbolicModel]) -> None:
        self.robot, self.geom, self.link_count, self.pairs, self.specs, self.sym = (
            robot, geom, link_count, pairs, specs, sym)

    @cached_property
    def spheres(self) -> RobotSpheres:
        """The sphere cover of the robot's links (built once per robot model and process)."""
        key = (str(self.robot.source), tuple(sorted(self.robot.locked.items())))
        if key not in _COVERS:
            _COVERS[key] = RobotSpheres.of(self.geom, self.link_count)
        return _COVERS[key]

    @cached_property
    def sphere_pairs(self) -> np.ndarray:
        """Sphere index pairs (P x 2) of the link pairs checked for self-collision."""
        g = self.spheres.geometry
        out = [(a, b) for i, j in self.pairs if j < self.link_count
               for a in np.flatnonzero(g == i) for b in np.flatnonzero(g == j)]
        return np.array(out, dtype=int).reshape(-1, 2)

    @cached_property
    def _centres(self) -> ca.Function:
        """q -> (the world centres of the cover's spheres, 3 x K; their distances to the
        obstacles less their radii, K x O), in m, compiled."""
        sp = self.spheres
        world = sp.world(self.sym().joint_poses)
        obst = ca.SX(len(world), len(self.specs))
        for o, ob in enumerate(self.specs):
            for k, c in enumerate(world):
                obst[k, o] = ob.distance_from(c) - sp.radii[k]
        return compiled(ca.Function("sphere_centres", [self.sym().q], [ca.horzcat(*world), obst]))

    def _mapped(self, N: int) -> NumpyFunction:
        """`_centres` mapped over N configurations, on numpy buffers (kept per N: building a map
        costs more than a small call)."""
        maps = self.__dict__.setdefault("_maps", {})
        if N not in maps:
            if len(maps) >= MAPS_KEPT:
                maps.pop(next(iter(maps)))
            maps[N] = NumpyFunction(self._centres.map(N))
        return maps[N]

    def _cover(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`_centres` at every row of Q: N x K x 3 and N x K x O, in one mapped call."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        N, K, O = len(Q), len(self.spheres.radii), len(self.specs)
        if not N:
            return np.zeros((0, K, 3)), np.zeros((0, K, O))
        C, obst = self._mapped(N)(Q.T)
        return C.T.reshape(N, K, 3), obst.reshape(K, N, O).transpose(1, 0, 2)

    def cover_distances(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cover distances [m] at every row of Q: spheres to obstacles (N x K x O) and the
        self-collision sphere pairs (N x P)."""
        C, obst = self._cover(Q)
        r = self.spheres.radii
        a, b = self.sphere_pairs.T
        return obst, np.linalg.norm(C[:, a] - C[:, b], axis=2) - r[a] - r[b]

    def cover_rows(self, Q: np.ndarray, margin: float) -> CoverRows:
        """The rows worth a constraint along the configurations Q: pairs that come within
        margin + INFLUENCE of each other on the cover there."""
        obst, pairs = self.cover_distances(Q)
        near_o = np.argwhere(obst.min(axis=0) < margin + INFLUENCE)
        near_s = np.flatnonzero(pairs.min(axis=0) < margin + INFLUENCE) if pairs.size else np.zeros(0, dtype=int)
        return CoverRows(tuple((int(k), int(o)) for k, o in near_o),
                         tuple((int(a), int(b)) for a, b in self.sphere_pairs[near_s]))

    def cover_function(self, joint_poses: list, q: ca.SX, rows: CoverRows, margin: float) -> ca.Function | None:
        """q -> cover distance - margin for the given rows (None: no rows)."""
        sp = self.spheres
        used = sorted({k for k, _ in rows.obstacle} | {k for pair in rows.self_pairs for k in pair})
        world = dict(zip(used, RobotSpheres(sp.geometry[used], sp.joint[used], sp.local[used],
                                            sp.radii[used]).world(joint_poses), strict=True))
        out = [self.specs[o].distance_from(world[k]) - (sp.radii[k] + margin) for k, o in rows.obstacle]
        out += [ca.sqrt(ca.sumsqr(world[a] - world[b]) + tolerances.SQRT_GUARD) - (sp.radii[a] + sp.radii[b] + margin)
                for a, b in rows.self_pairs]
        if not out:
            return None
        low = ca.DM(list(rows.relaxed)) if rows.relaxed else ca.DM.zeros(len(out))
        return ca.Function("clearance", [q], [ca.vertcat(*out) - low])

    def row_pairs(self, rows: CoverRows) -> list[tuple[int, int]]:
        """The geometry pair (link, obstacle or link) of every cover row."""
        g = self.spheres.geometry
        return ([(int(g[k]), self.link_count + o) for k, o in rows.obstacle]
                + [tuple(sorted((int(g[a]), int(g[b])))) for a, b in rows.self_pairs])  # type: ignore[misc]

    @cached_property
    def _pair_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The columns of [obstacle distances (K x O flattened) | sphere pairs] that bound each
        checked pair, concatenated pair after pair; each pair's first column there; and which
        pairs have none."""
        g = self.spheres.geometry
        O = len(self.specs)
        K = len(g)
        a, b = (self.sphere_pairs.T if self.sphere_pairs.size else (np.zeros(0, int), np.zeros(0, int)))
        cols = [np.flatnonzero(g == i) * O + (j - self.link_count) if j >= self.link_count else
                K * O + np.flatnonzero((g[a] == i) & (g[b] == j)) for i, j in self.pairs]
        counts = np.array([len(c) for c in cols], dtype=int)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, dtype=int)
        flat = np.concatenate(cols) if cols else np.zeros(0, dtype=int)
        return flat.astype(int), starts, counts == 0

    def pair_lower_bounds(self, Q: np.ndarray) -> np.ndarray:
        """Cover distances of every checked pair at every row of Q (N x pairs), at most coal's;
        -inf for a pair without cover columns."""
        obst, pairs = self.cover_distances(Q)
        flat, starts, empty = self._pair_columns
        N = len(obst)
        if not len(self.pairs):
            return np.zeros((N, 0))
        # one +inf column closes the last pair's range (reduceat's ranges end at the next start)
        allcols = np.hstack([obst.reshape(N, -1), pairs, np.full((N, 1), np.inf)])
        gathered = allcols[:, np.append(flat, allcols.shape[1] - 1)]
        out = np.minimum.reduceat(gathered, starts, axis=1)
        out[:, empty] = -np.inf
        return out
