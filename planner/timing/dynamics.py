"""Inverse dynamics along a trajectory (Pinocchio's `rnea`, the task's payload as a point mass at
the task frame, viscous friction V qd) and the independent verification of a trajectory's
joint limits."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from planner.errors import TimingError
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits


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


def verify(dyn: Dynamics, q, qd, qdd, limits: TimingLimits) -> tuple[np.ndarray, dict[str, float]]:
    """Recompute tau independently and return it with the largest use ratio per joint limit."""
    tau, uses = joint_uses(dyn, q, qd, qdd, limits)
    return tau, {k: float(u.max(initial=0.0)) for k, u in uses.items()}


def joint_uses(dyn: Dynamics, q, qd, qdd, limits: TimingLimits) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """tau recomputed independently, and each joint limit's use (largest |value| / limit over the
    joints) at every sample."""
    tau = dyn.torque(q, qd, qdd)
    return tau, {"velocity": (np.abs(qd) / limits.velocity).max(axis=1),
                 "acceleration": (np.abs(qdd) / limits.acceleration).max(axis=1),
                 "torque": (np.abs(tau) / limits.torque).max(axis=1)}


def check_static(dyn: Dynamics, Q: np.ndarray, t: np.ndarray, limits: TimingLimits) -> None:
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


def friction_bound(V: np.ndarray, grid: np.ndarray, sd: np.ndarray | None
                    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """s-grid, q'(s) -> the largest friction torque V |q'| sd(s) a speed profile sd can cause
    (none for the first, friction-free solve)."""
    def bound(g: np.ndarray, ps: np.ndarray) -> np.ndarray:
        if sd is None:
            return np.zeros_like(ps)
        return V[None, :] * np.abs(ps) * np.interp(g, grid, sd)[:, None]

    return bound
