"""Symbolic model against Pinocchio numerics and the patent's closed forms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from planner.model.sources import load_robot
from planner.model.symbolic import SymbolicModel
from tests.conftest import random_q

ROBOTS = ["planar3r", "panda", "ur5", "xarm7", "kinova"]


@pytest.mark.parametrize("name", ROBOTS)
def test_symbolic_matches_pinocchio(name):
    robot = load_robot(name)
    f = SymbolicModel(robot).functions
    data = robot.model.createData()
    fid = robot.frame_id()
    for q in random_q(robot, np.random.default_rng(7), 50):
        pq = robot.pin_q(q)
        pin.framesForwardKinematics(robot.model, data, pq)
        R, p = f["pose"](q)
        np.testing.assert_allclose(np.array(R), data.oMf[fid].rotation, atol=1e-10)
        np.testing.assert_allclose(np.array(p).ravel(), data.oMf[fid].translation, atol=1e-10)
        J = pin.computeFrameJacobian(robot.model, data, pq, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(np.array(f["jacobian"](q)), J, atol=1e-10)
        M = pin.crba(robot.model, data, pq)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(np.array(f["M"](q)), M, atol=1e-10)
        G = pin.computeGeneralizedGravity(robot.model, data, pq)
        np.testing.assert_allclose(np.array(f["G"](q)).ravel(), G, atol=1e-10)


def test_planar_closed_forms(planar3r_abs):
    sym = SymbolicModel(planar3r_abs)
    u = sym.user()
    import casadi as ca

    fM = ca.Function("M", [sym.q], [sym.mass_matrix])
    fG = ca.Function("G", [sym.q], [sym.gravity])
    g = 9.81
    rng = np.random.default_rng(3)
    for th in rng.uniform(-np.pi, np.pi, (50, 3)):
        q = planar3r_abs.q_from_theta(th)
        t1, t2, t3 = th
        M11 = 40 + 30 * np.cos(t2 - t1) + 10 * np.cos(t3 - t2) + 10 * np.cos(t3 - t1)
        assert abs(float(fM(q)[0, 0]) - M11) < 1e-10
        G = np.array(fG(q)).ravel()  # relative-joint torques as functions of absolute angles
        np.testing.assert_allclose(
            G,
            [
                25 * g * np.cos(t1) + 15 * g * np.cos(t2) + 5 * g * np.cos(t3),
                15 * g * np.cos(t2) + 5 * g * np.cos(t3),
                5 * g * np.cos(t3),
            ],
            atol=1e-10,
        )
    q = planar3r_abs.q_from_theta(np.radians([60, -60, 60]))
    assert abs(float(fM(q)[0, 0]) - 30.0) < 1e-10
    assert u.M.shape == (3, 3)


def test_absolute_coordinates_invariants(planar3r, planar3r_abs):
    """Tip pose and end-effector mass matrix do not depend on the joint coordinates."""
    import casadi as ca

    def lam_fn(robot):
        sym = SymbolicModel(robot)
        u = sym.user()
        J = u.frame_jacobian[:2, :]
        return ca.Function("L", [sym.q], [ca.inv(J @ ca.solve(u.M, J.T)), sym.frame_pose().p])

    f_rel, f_abs = lam_fn(planar3r), lam_fn(planar3r_abs)
    for q in np.random.default_rng(5).uniform(-3, 3, (50, 3)):
        L_rel, p_rel = f_rel(q)
        L_abs, p_abs = f_abs(q)  # same physical configuration (q is always the model's)
        np.testing.assert_allclose(np.array(L_abs), np.array(L_rel), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.array(p_abs), np.array(p_rel), atol=1e-12)
    th = planar3r_abs.theta(np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(th, [0.1, 0.3, 0.6])
    np.testing.assert_allclose(planar3r_abs.q_from_theta(th), [0.1, 0.2, 0.3])
