"""CasADi expressions of a robot's kinematics and dynamics.

Pinocchio's own CasADi bindings are not in the pip wheels, so the symbolic model
is built here from the Pinocchio `Model`'s joint placements, axes and body
inertias, and tested against Pinocchio numerics (tests/test_symbolic.py):

- joint frames by the forward recursion  oMi = oM_parent(i) * jointPlacement_i * X_i(q_i);
- frame poses  oMf = oMi(parent) * placement_f;
- world-aligned Jacobians: linear rows d p / d q (automatic differentiation),
  angular column j = R_j a_j for every joint j supporting the point;
- joint inertia by composite rigid bodies: M_ij = S_i^T I_c S_j with the world twists S of
  the joints' motions and the spatial inertia I_c of the bodies the deeper joint carries;
- gravity torque G(q) = dV/dq, V = -sum_b m_b g . c_b (the potential energy).

Everything is in model joint coordinates q; `UserQuantities` turns them into the
user's coordinates theta (q = S theta): J_theta = J S, M_theta = S^T M S,
G_theta = S^T G.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from planner.model.robots import Robot


def _rot(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation by `angle` about the unit `axis` (Rodrigues; sparse for x, y, z)."""
    c, s = ca.cos(angle), ca.sin(angle)
    ax = np.round(axis, 15)
    if np.allclose(np.abs(ax), [0, 0, 1]):
        s = s * float(np.sign(ax[2]))
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    if np.allclose(np.abs(ax), [0, 1, 0]):
        s = s * float(np.sign(ax[1]))
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if np.allclose(np.abs(ax), [1, 0, 0]):
        s = s * float(np.sign(ax[0]))
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    K = ca.DM(np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]]))
    return ca.DM.eye(3) + s * K + (1 - c) * (K @ K)


@dataclass(frozen=True)
class Pose:
    R: ca.SX  # 3 x 3
    p: ca.SX  # 3


class SymbolicModel:
    """Symbolic kinematics and dynamics of `robot` in model coordinates q."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.q = ca.SX.sym("q", robot.n)
        model = robot.model
        joint_of = {j.pin_id: j for j in robot.joints}
        self._oMi: list[Pose] = [Pose(ca.SX.eye(3), ca.SX.zeros(3))]
        self._axis: dict[int, ca.SX] = {}
        for jid in range(1, model.njoints):
            parent = self._oMi[model.parents[jid]]
            plc = model.jointPlacements[jid]
            R = parent.R @ ca.DM(plc.rotation)
            p = parent.p + parent.R @ ca.DM(plc.translation)
            j = joint_of.get(jid)
            if j is not None:
                qi = self.q[j.idx_v]
                if j.kind == "prismatic":
                    p = p + R @ ca.DM(j.axis) * qi
                else:
                    R = R @ _rot(j.axis, qi)
                self._axis[jid] = R @ ca.DM(j.axis)
            self._oMi.append(Pose(R, p))

    # ---- kinematics --------------------------------------------------------
    @property
    def joint_poses(self) -> list[Pose]:
        """World pose of every joint frame of the robot's Pinocchio model (index 0: the world)."""
        return self._oMi

    def frame_pose(self, frame: str | None = None) -> Pose:
        f = self.robot.model.frames[self.robot.frame_id(frame)]
        base = self._oMi[f.parentJoint]
        return Pose(base.R @ ca.DM(f.placement.rotation), base.p + base.R @ ca.DM(f.placement.translation))

    def _support_columns(self, jid: int) -> list[int]:
        """redplan joint indices of the joints supporting Pinocchio joint `jid`."""
        joint_of = {j.pin_id: j.idx_v for j in self.robot.joints}
        return [joint_of[s] for s in self.robot.model.supports[jid] if s in joint_of]

    def angular_jacobian(self, jid: int) -> ca.SX:
        """3 x n world angular-velocity Jacobian of the body of Pinocchio joint `jid`."""
        Jw = ca.SX.zeros(3, self.robot.n)
        joint_of = {j.pin_id: j for j in self.robot.joints}
        for s in self.robot.model.supports[jid]:
            j = joint_of.get(s)
            if j is not None and j.kind != "prismatic":
                Jw[:, j.idx_v] = self._axis[s]
        return Jw

    def frame_jacobian(self, frame: str | None = None) -> ca.SX:
        """6 x n world-aligned Jacobian [v; w] of the frame origin (LOCAL_WORLD_ALIGNED)."""
        f = self.robot.model.frames[self.robot.frame_id(frame)]
        pose = self.frame_pose(frame)
        return ca.vertcat(ca.jacobian(pose.p, self.q), self.angular_jacobian(f.parentJoint))

    # ---- dynamics ------------------------------------------------------------
    @cached_property
    def _bodies(self) -> list[tuple[int, float, ca.SX, ca.SX]]:
        """(joint id, mass, world centre of mass, world rotational inertia) per body."""
        out = []
        for jid in range(1, self.robot.model.njoints):
            inertia = self.robot.model.inertias[jid]
            if inertia.mass <= 0:
                continue
            pose = self._oMi[jid]
            c = pose.p + pose.R @ ca.DM(inertia.lever)
            Iw = pose.R @ ca.DM(inertia.inertia) @ pose.R.T
            out.append((jid, float(inertia.mass), c, Iw))
        return out

    @cached_property
    def com_positions(self) -> list[ca.SX]:
        return [c for _, _, c, _ in self._bodies]

    @cached_property
    def mass_matrix(self) -> ca.SX:
        """M_ij = S_i^T I_c(deeper of i, j) S_j for joints on one branch (0 across branches):
        S_i the world twist of joint i's motion at the world origin ([a_i; o_i x a_i] revolute,
        [0; a_i] prismatic: axis a_i, joint origin o_i), I_c(i) the spatial inertia of the
        bodies joint i carries, about the world origin (composite rigid bodies)."""
        model, n = self.robot.model, self.robot.n
        # per joint: mass, first moment sum m c and rotational inertia about the origin it carries
        composite = {jid: (ca.SX(0), ca.SX.zeros(3), ca.SX.zeros(3, 3)) for jid in range(model.njoints)}
        for jid, m_b, c, Iw in self._bodies:
            body = (ca.SX(m_b), m_b * c, Iw + m_b * (ca.dot(c, c) * ca.SX.eye(3) - c @ c.T))
            for s in model.supports[jid]:
                m_s, h_s, I_s = composite[s]
                composite[s] = (m_s + body[0], h_s + body[1], I_s + body[2])
        twist: dict[int, tuple[ca.SX, ca.SX]] = {}
        for j in self.robot.joints:
            a = self._axis[j.pin_id]
            twist[j.pin_id] = ((ca.SX.zeros(3), a) if j.kind == "prismatic"
                               else (a, ca.cross(self._oMi[j.pin_id].p, a)))
        joint_of = {j.pin_id: j.idx_v for j in self.robot.joints}
        M = ca.SX.zeros(n, n)  # symmetric by construction
        for ji in self.robot.joints:
            mass, h, I_o = composite[ji.pin_id]
            w_i, v_i = twist[ji.pin_id]
            # I_c S_i as a wrench [moment; force] at the origin, paired with S_j below
            moment = I_o @ w_i + ca.cross(h, v_i)
            force = mass * v_i + ca.cross(w_i, h)
            for s in model.supports[ji.pin_id]:
                if s in joint_of:  # joint s carries joint i: M_si = S_s^T I_c(i) S_i
                    w_j, v_j = twist[s]
                    M[ji.idx_v, joint_of[s]] = M[joint_of[s], ji.idx_v] = ca.dot(w_j, moment) + ca.dot(v_j, force)
        return M

    @cached_property
    def potential_energy(self) -> ca.SX:
        g = ca.DM(self.robot.model.gravity.linear)
        V = ca.SX(0)
        for _, mass, c, _ in self._bodies:
            V -= mass * ca.dot(g, c)
        return V

    @cached_property
    def gravity(self) -> ca.SX:
        return ca.gradient(self.potential_energy, self.q)

    def payload_gravity(self, mass: float, frame: str | None = None) -> ca.SX:
        """Joint torque holding a point mass [kg] at the frame origin: -p J_v^T g."""
        g = ca.DM(self.robot.model.gravity.linear)
        return -mass * ca.jacobian(self.frame_pose(frame).p, self.q).T @ g

    # ---- user coordinates ---------------------------------------------------
    def user(self, frame: str | None = None) -> UserQuantities:
        return UserQuantities(self, frame)

    # ---- numeric functions --------------------------------------------------
    @cached_property
    def functions(self) -> dict[str, ca.Function]:
        """Compiled numeric functions of q (for tests and reporting)."""
        pose = self.frame_pose()
        return {
            "pose": ca.Function("pose", [self.q], [pose.R, pose.p]),
            "jacobian": ca.Function("jacobian", [self.q], [self.frame_jacobian()]),
            "M": ca.Function("M", [self.q], [self.mass_matrix]),
            "G": ca.Function("G", [self.q], [self.gravity]),
        }


class UserQuantities:
    """Kinematic and dynamic quantities in the user's coordinates theta (q = S theta).

    Expressions are still functions of the model coordinates q (the NLP's
    variables); derivatives with respect to theta use d/dtheta = S^T d/dq.
    """

    def __init__(self, sym: SymbolicModel, frame: str | None = None) -> None:
        self.sym = sym
        self.frame = frame
        self.q = sym.q
        self.S = ca.DM(sym.robot.S)
        self.S_inv = ca.DM(sym.robot.S_inv)

    @cached_property
    def theta(self) -> ca.SX:
        return self.S_inv @ self.q

    def grad(self, expr: ca.SX) -> ca.SX:
        """dL/dtheta = S^T dL/dq."""
        return self.S.T @ ca.gradient(expr, self.q)

    def jac(self, expr: ca.SX) -> ca.SX:
        """d expr / d theta = (d expr / d q) S."""
        return ca.jacobian(expr, self.q) @ self.S

    @cached_property
    def frame_jacobian(self) -> ca.SX:
        return self.sym.frame_jacobian(self.frame) @ self.S

    @cached_property
    def M(self) -> ca.SX:
        return self.S.T @ self.sym.mass_matrix @ self.S

    @cached_property
    def G(self) -> ca.SX:
        return self.S.T @ self.sym.gravity
