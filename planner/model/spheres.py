"""Conservative spheres around a robot's collision geometry, and clearance rows in CasADi.

The exact clearance (coal, on the URDF's collision meshes: `planner.model.collision`)
has no CasADi expression, so the avoidance constraints use a cover that contains
the geometry, as cuRobo does with spheres:

- a mesh (a link's, or a mesh obstacle's) is covered through points of its surface,
  its vertices and points spread over every triangle at most `SURFACE_STEP` apart:
  k-means splits them into up to `PARTS` clusters, each enclosed in its smallest
  capsule (below). The surface is covered up to the spacing of those points (the sag
  of a capsule over a gap between points, well under a millimetre); distances from
  outside are then never larger than to the mesh;
- a box or cylinder is enclosed in the capsule around its principal axis that
  contains its corners (or rim polygon around it), its end points chosen for the
  smallest volume (a capsule is convex: it contains the points' convex hull); a
  capsule is covered by spheres of radius r sqrt(1 + 1/16) half a radius apart
  along its segment (each covers the capsule's slice around it).

Sphere-to-obstacle distances are smooth where the nearest points are unique: a
point to a sphere's centre, to a capsule's or cylinder's axis segment (a cylinder
as the capsule around it), to a box (the signed distance in the box's frame), to a
mesh obstacle's own covering spheres. Distances on the cover are never larger than
on the geometry itself, so rows d_cover >= margin keep the exact clearance (measured
after planning) at least the margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.numerics.arrays_cache import cached_arrays, source_of

SPACING = 0.5  # sphere centres this many radii apart along a capsule's segment
SURFACE_STEP = 0.01  # m: points on every mesh triangle at most this far apart
PARTS = 4  # a mesh is split into at most this many capsules
COVER = float(np.sqrt(1.0 + (SPACING / 2) ** 2))  # radius factor that covers the capsule between them


class Spheres(NamedTuple):
    centres: np.ndarray  # K x 3, m, in the frame of the points given
    radii: np.ndarray  # K, m


def capsule_spheres(a: np.ndarray, b: np.ndarray, r: float) -> Spheres:
    """Spheres covering the capsule of radius r [m] around the segment a-b."""
    length = float(np.linalg.norm(b - a))
    count = max(1, int(np.ceil(length / (SPACING * r))) + 1) if r > 0 else 2
    t = np.linspace(0.0, 1.0, count)[:, None]
    return Spheres(a + t * (b - a), np.full(count, r * COVER if count > 1 else r))


def cover_points(points: np.ndarray) -> Spheres:
    """Spheres whose union contains the convex hull of `points` (P x 3, m): the smallest-volume
    capsule around their principal axis that contains them, covered by `capsule_spheres`."""
    centre = points.mean(axis=0)
    X = points - centre
    axis = np.linalg.svd(X, full_matrices=False)[2][0] if len(points) > 1 else np.array([1.0, 0, 0])
    t = X @ axis
    lo, hi = float(t.min()), float(t.max())
    perp = np.linalg.norm(X - np.outer(t, axis), axis=1)
    best = None
    for f in np.linspace(0.0, 0.5, 26):  # the segment's ends moved in by f of the extent
        a, b = lo + f * (hi - lo), hi - f * (hi - lo)
        along = np.maximum(np.maximum(a - t, t - b), 0.0)
        r = float(np.sqrt(along**2 + perp**2).max())
        volume = np.pi * r**2 * (b - a) + 4.0 / 3.0 * np.pi * r**3
        if best is None or volume < best[0]:
            best = (volume, a, b, r)
    assert best is not None
    _, a, b, r = best
    return capsule_spheres(centre + a * axis, centre + b * axis, max(r, tolerances.SMALLEST_SPHERE))


def mesh_surface(shape: object) -> np.ndarray:
    """The vertices of a coal mesh and points on its triangles at most `SURFACE_STEP` apart."""
    V: np.ndarray = np.array(shape.vertices(), dtype=float)  # type: ignore[attr-defined]
    pts = [V]
    for i in range(int(shape.num_tris)):  # type: ignore[attr-defined]
        t = shape.tri_indices(i)  # type: ignore[attr-defined]
        a, b, c = V[t[0]], V[t[1]], V[t[2]]
        steps = int(np.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)) / SURFACE_STEP))
        if steps <= 1:
            continue
        iu, iv = np.meshgrid(np.arange(steps + 1), np.arange(steps + 1))
        keep = iu + iv <= steps
        u, v = iu[keep] / steps, iv[keep] / steps
        pts.append(a + u[:, None] * (b - a) + v[:, None] * (c - a))
    return np.vstack(pts)


def kmeans(points: np.ndarray, k: int, iterations: int = 20, fit: int = 1500) -> np.ndarray:
    """Cluster labels of the points: Lloyd's k-means from farthest-point seeds on at most `fit`
    of them (evenly strided; deterministic), every point then labelled by its nearest centre."""
    sub = points[:: max(1, len(points) // fit)]
    seeds = [int(np.argmax(np.linalg.norm(sub - sub.mean(axis=0), axis=1)))]
    for _ in range(1, k):
        seeds.append(int(np.argmax(np.min(np.linalg.norm(sub[:, None, :] - sub[seeds][None], axis=2), axis=1))))
    centres = sub[seeds].copy()
    for _ in range(iterations):
        label = np.argmin(np.linalg.norm(sub[:, None, :] - centres[None], axis=2), axis=1)
        moved = np.array([sub[label == i].mean(axis=0) if (label == i).any() else centres[i] for i in range(k)])
        if np.allclose(moved, centres, atol=tolerances.KMEANS_MOVED):
            break
        centres = moved
    return np.argmin(np.linalg.norm(points[:, None, :] - centres[None], axis=2), axis=1)


def cluster_spheres(points: np.ndarray) -> Spheres:
    """Spheres containing every point: the points split by k-means into `PARTS` clusters, each
    enclosed in its smallest capsule (`cover_points`), the union of the fewest spheres kept
    (a thick link, an elbow housing on an arm, is two or three capsules rather than one fat one)."""
    best = cover_points(points)
    for k in range(2, PARTS + 1):
        if len(points) <= k:
            break
        label = kmeans(points, k)
        parts = [cover_points(points[label == i]) for i in np.unique(label)]
        if max(s.radii.max() for s in parts) < 0.85 * best.radii.max():  # worth more spheres
            best = Spheres(np.vstack([s.centres for s in parts]), np.concatenate([s.radii for s in parts]))
    return best


def mesh_cover(shape: object) -> Spheres:
    """`cluster_spheres(mesh_surface(shape))` of a coal mesh (its own frame), cached on disk by
    the mesh's vertices and triangles and this module's source (`planner.numerics.arrays_cache`)."""
    V = np.ascontiguousarray(np.asarray(shape.vertices(), dtype=np.float64))  # type: ignore[attr-defined]
    tris = [shape.tri_indices(i) for i in range(int(shape.num_tris))]  # type: ignore[attr-defined]
    T = np.array([[t[0], t[1], t[2]] for t in tris], dtype=np.int64)

    def fit() -> dict[str, np.ndarray]:
        s = cluster_spheres(mesh_surface(shape))
        return {"centres": s.centres, "radii": s.radii}

    got = cached_arrays("mesh_cover", (V.tobytes(), T.tobytes(), source_of(__file__)), fit)
    centres, radii = got.get("centres"), got.get("radii")
    if centres is None or radii is None or centres.shape != (len(radii), 3) or (radii <= 0).any():
        fitted = fit()
        centres, radii = fitted["centres"], fitted["radii"]
    return Spheres(centres, radii)


def shape_points(shape: object) -> np.ndarray | None:
    """Points whose convex hull contains a coal box or cylinder (its own frame); None otherwise."""
    import coal

    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    if isinstance(shape, coal.Cylinder):
        ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        # a polygon's circumcircle: rim points pushed out so that the polygon contains the circle
        rim = shape.radius / np.cos(np.pi / 32) * np.column_stack([np.cos(ang), np.sin(ang)])
        return np.vstack([np.column_stack([rim, np.full(32, z)]) for z in (-shape.halfLength, shape.halfLength)])
    return None


def shape_spheres(shape: object, placement: pin.SE3) -> Spheres:
    """Spheres covering a coal shape placed at `placement` (their centres in the placement's
    parent frame)."""
    import coal

    R, p = placement.rotation, placement.translation
    if isinstance(shape, coal.Sphere):
        return Spheres(p[None, :].copy(), np.array([float(shape.radius)]))
    if isinstance(shape, coal.Capsule):
        z = R[:, 2] * shape.halfLength
        return capsule_spheres(p - z, p + z, float(shape.radius))
    if hasattr(shape, "vertices"):
        s = mesh_cover(shape)
        return Spheres(s.centres @ R.T + p, s.radii)
    pts = shape_points(shape)
    if pts is None:
        raise ValueError(f"no sphere cover for {type(shape).__name__}")
    return cover_points(pts @ R.T + p)


@dataclass(frozen=True)
class RobotSpheres:
    """The spheres of every link geometry, in its parent joint's frame."""

    geometry: np.ndarray  # K, index of the geometry object each sphere covers
    joint: np.ndarray  # K, its parent joint (Pinocchio index in the robot's model)
    local: np.ndarray  # K x 3, m, centres in the joint frame
    radii: np.ndarray  # K, m

    @classmethod
    def of(cls, geom: pin.GeometryModel, link_count: int) -> RobotSpheres:
        g, j, c, r = [], [], [], []
        for i in range(link_count):
            obj = geom.geometryObjects[i]
            s = shape_spheres(obj.geometry, obj.placement)
            g += [i] * len(s.radii)
            j += [obj.parentJoint] * len(s.radii)
            c.append(s.centres)
            r.append(s.radii)
        return cls(np.array(g, dtype=int), np.array(j, dtype=int), np.vstack(c), np.concatenate(r))

    def world(self, joint_poses: list) -> list[ca.SX]:
        """Symbolic world centres (3-vectors) from the joints' symbolic poses (R, p)."""
        out = []
        for jid, c in zip(self.joint, self.local, strict=True):
            pose = joint_poses[jid]
            out.append(pose.p + pose.R @ ca.DM(c))
        return out


CLEARANCE_SOFTNESS = tolerances.CLEARANCE_SOFTNESS  # m: the clearance rows' smooth minimum


def smooth_min(d: ca.SX, s: float) -> ca.SX:
    """-s log sum_i exp(-d_i / s) [units of d]: smooth, at most min d_i and within s log(len d)
    of it; evaluated shifted by min d_i, so that no exponential overflows."""
    m = ca.mmin(d)
    return m - s * ca.log(ca.sum1(ca.exp(-(d - m) / s)))


def point_segment(c: ca.SX | ca.DM, a: ca.SX | ca.DM, b: ca.SX | ca.DM) -> ca.SX:
    """Distance [m] from point c to the segment a-b (smooth where the nearest point is inside)."""
    ab = b - a
    t = ca.fmin(ca.fmax(ca.dot(c - a, ab) / (ca.dot(ab, ab) + tolerances.SQRT_GUARD), 0.0), 1.0)
    d = c - (a + t * ab)
    return ca.sqrt(ca.dot(d, d) + tolerances.SQRT_GUARD)


def point_box(c: ca.SX | ca.DM, placement: pin.SE3, half: np.ndarray) -> ca.SX:
    """Signed distance [m] from point c to a box (half sizes `half`) at `placement`."""
    local = ca.DM(placement.rotation.T) @ (c - ca.DM(placement.translation))
    d = ca.fabs(local) - ca.DM(half)
    outside = ca.sqrt(ca.sumsqr(ca.fmax(d, 0.0)) + tolerances.SQRT_GUARD)
    inside = ca.fmin(ca.mmax(d), 0.0)
    return outside + inside
