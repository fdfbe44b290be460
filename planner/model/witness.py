"""The exact distance of one checked pair and its gradient, from coal's witness points.

For a pair (A, B) of collision geometries at the configuration q, coal gives the
distance d and the nearest points p_A on A and p_B on B. Where d > 0 and the nearest
points are unique, d is differentiable and

    dd/dq = n^T (J_A(p_A) - J_B(p_B)),   n = (p_A - p_B) / |p_A - p_B|,

J_X(p) being the linear Jacobian of the point p carried by X's joint (zero for an
obstacle, which is fixed in the world): moving either witness point along n changes
the distance at first order, moving it tangentially does not.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from planner.model.collision import CollisionScene


class PairDistance(NamedTuple):
    """One pair's exact distance [m] at q and its gradient dd/dq (n,)."""

    distance: float
    gradient: np.ndarray


def pair_distance(scene: CollisionScene, q: np.ndarray, pair: int) -> PairDistance:
    """The exact distance of checked pair `pair` (an index of `scene.pairs`) at q, and its
    gradient by the witness points (zero where the points coincide: penetration)."""
    robot = scene.robot
    model, data, geom, gdata = robot.model, scene.data, scene.geom, scene.gdata
    pq = robot.pin_q(q)
    pin.computeJointJacobians(model, data, pq)  # also the joint placements
    pin.updateGeometryPlacements(model, data, geom, gdata)
    res = pin.computeDistance(geom, gdata, pair)
    pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
    gap = pa - pb
    length = float(np.linalg.norm(gap))
    if length == 0.0:
        return PairDistance(float(res.min_distance), np.zeros(robot.n))
    i, j = scene.pairs[pair]
    normal = gap / length
    grad = normal @ (_point_jacobian(scene, i, pa) - _point_jacobian(scene, j, pb))
    return PairDistance(float(res.min_distance), grad)


def _point_jacobian(scene: CollisionScene, obj: int, p: np.ndarray) -> np.ndarray:
    """3 x n: the world velocity of the point p (world coordinates) carried by geometry `obj`'s
    joint, per joint velocity (after `computeJointJacobians`)."""
    model, data = scene.robot.model, scene.data
    joint = scene.geom.geometryObjects[obj].parentJoint
    if joint == 0:
        return np.zeros((3, model.nv))
    J = pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return J[:3] - pin.skew(p - data.oMi[joint].translation) @ J[3:]


def pair_index(scene: CollisionScene, name: str) -> int:
    """The index in `scene.pairs` of the checked pair 'link|obstacle' or 'link|link' (as
    `Clearance.pair` names it)."""
    names = scene.names
    return [f"{names[i]}|{names[j]}" for i, j in scene.pairs].index(name)
