"""The task frame's motion in the time law: TCP speed, angular speed and acceleration limits.

Along the joint path q(s) the task frame moves with

    v = p'(s) sd,   omega = w'(s) sd,   a = p''(s) sd^2 + p'(s) sdd,

p'(s) = J_v(q) q'(s), w'(s) = J_w(q) q'(s) and p''(s) = J_v q'' + dJ_v/ds q': the frame's
classical acceleration for joint velocity q' and joint acceleration q'' (Pinocchio,
world-aligned). In TOPP-RA's canonical form (u = sdd, x = sd^2):

- a speed limit |v| <= v_max (or |omega| <= w_max) bounds x alone: x <= (v_max / |p'(s)|)^2,
  TOPP-RA's `xbound` (a first-order constraint, like its joint velocity constraint);
- the acceleration limit |a| <= a_max is linear in (u, x) once the ball is replaced by the
  polytope d_k . (p' u + p'' x) <= a_max cos(rho) over `DIRECTIONS` unit directions d_k, rho
  their covering angle (every unit vector lies within rho of some d_k): every acceleration the
  polytope admits has |a| <= a_max, and it admits every |a| <= a_max cos(rho).

Each limit is a `FrameLimit`: its TOPP-RA constraint and its use, measured independently on a
sampled trajectory (Pinocchio frame velocity and classical acceleration from q, qd, qdd).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.model.robots import Robot
from planner.timing.toppra_import import toppra_api

DIRECTIONS = 96  # unit directions of the acceleration polytope (a Fibonacci sphere)
WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@cache
def directions() -> tuple[np.ndarray, float]:
    """`DIRECTIONS` unit vectors spread over the sphere and cos(rho), rho their covering angle
    (measured on a dense Fibonacci sphere of test vectors, less a margin for the gaps between
    them)."""
    D = _fibonacci(DIRECTIONS)
    test = _fibonacci(20_000)
    rho = float(np.arccos(np.clip((test @ D.T).max(axis=1).min(), -1.0, 1.0)))
    return D, float(np.cos(1.05 * rho))


def _fibonacci(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class FrameMotion:
    """p'(s), w'(s), p''(s) of the task frame at path positions, from the joint path's spline."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.fid = robot.frame_id()

    def along(self, path: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p', w', p'') at the path positions `s` (each N x 3)."""
        q, q1, q2 = path(s), path(s, 1), path(s, 2)
        return self.at(q, q1, q2)

    def at(self, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear and angular velocity and classical linear acceleration of the task frame at the
        rows of (Q, QD, QDD) (world-aligned, each N x 3)."""
        configs = self.robot.pin_configurations(np.atleast_2d(Q))
        QD, QDD = np.atleast_2d(QD), np.atleast_2d(QDD)
        v, w, a = (np.empty((len(configs), 3)) for _ in range(3))
        for k, q in enumerate(configs):
            pin.forwardKinematics(self.model, self.data, q, QD[k], QDD[k])
            twist = pin.getFrameVelocity(self.model, self.data, self.fid, WORLD)
            v[k], w[k] = twist.linear, twist.angular
            a[k] = pin.getFrameClassicalAcceleration(self.model, self.data, self.fid, WORLD).linear
        return v, w, a


@dataclass(frozen=True)
class FrameLimit:
    """One limit on the task frame's motion: `kind` tcp_speed, tcp_angular_speed,
    tcp_acceleration (or feed, a speed the law keeps to), `value` in SI."""

    kind: str
    value: float

    def constraint(self, motion: FrameMotion, scale: float = 1.0) -> Any:
        """Its TOPP-RA constraint (the limit times `scale`)."""
        cls = _constraint_classes()["acceleration" if self.kind == "tcp_acceleration" else "speed"]
        return cls(motion, self.kind, self.value * scale)

    def use(self, v: np.ndarray, w: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Use of the limit (|quantity| / limit) at every sample, from the frame's velocity v,
        angular velocity w and acceleration a (N x 3 each)."""
        quantity = {"tcp_speed": v, "feed": v, "tcp_angular_speed": w, "tcp_acceleration": a}[self.kind]
        return np.linalg.norm(quantity, axis=1) / self.value


@cache
def _constraint_classes() -> dict[str, type]:
    """TOPP-RA constraint classes of the frame limits (built once toppra is imported)."""
    base = toppra_api().con.LinearConstraint

    class SpeedBound(base):  # type: ignore[misc, valid-type]
        """x = sd^2 <= (limit / |rate(s)|)^2, rate = p' (speed) or w' (angular speed)."""

        def __init__(self, motion: FrameMotion, kind: str, limit: float) -> None:
            super().__init__()
            self.motion, self.kind, self.limit = motion, kind, limit
            self.dof = motion.robot.n

        def compute_constraint_params(self, path: Any, gridpoints: np.ndarray) -> tuple:
            p1, w1, _ = self.motion.along(path, gridpoints)
            rate = np.linalg.norm(w1 if self.kind == "tcp_angular_speed" else p1, axis=1)
            xmax = np.where(rate > tolerances.TINY, (self.limit / np.maximum(rate, tolerances.TINY)) ** 2,
                            tolerances.UNBOUNDED_SPEED)
            return None, None, None, None, None, None, np.column_stack([np.zeros_like(xmax), xmax])

    class AccelerationBound(base):  # type: ignore[misc, valid-type]
        """d_k . (p' u + p'' x) <= limit cos(rho) for the unit directions d_k."""

        def __init__(self, motion: FrameMotion, kind: str, limit: float) -> None:
            super().__init__()
            self.motion, self.limit = motion, limit
            self.dof = motion.robot.n
            self.identical = True

        def compute_constraint_params(self, path: Any, gridpoints: np.ndarray) -> tuple:
            p1, _, p2 = self.motion.along(path, gridpoints)
            D, cos_rho = directions()
            return p1, p2, np.zeros_like(p1), D, np.full(len(D), self.limit * cos_rho), None, None

    return {"speed": SpeedBound, "acceleration": AccelerationBound}


def frame_uses(motion: FrameMotion, limits: tuple[FrameLimit, ...], q: np.ndarray, qd: np.ndarray,
               qdd: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The task frame's speed |v| at every sample and each frame limit's use there, measured on
    the sampled trajectory itself (Pinocchio)."""
    v, w, a = motion.at(q, qd, qdd)
    return np.linalg.norm(v, axis=1), {f.kind: f.use(v, w, a) for f in limits}
