"""Symbolic model against Pinocchio numerics and the patent's closed forms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from planner.model.robots import robot_from_model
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


def _link(name: str, mass: float, com: str, inertia: str) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia.split()
    return (f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0.1 -0.2 0.3"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>')


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str) -> str:
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="0.2 0 -0.1"/><axis xyz="{axis}"/>'
            '<limit lower="-2" upper="2" effort="10" velocity="1"/></joint>')


BRANCHED = "".join([
    '<robot name="branched">',
    _link("base", 3.0, "0 0 0.1", "0.1 0 0 0.1 0 0.1"),
    _link("torso", 2.0, "0.05 0 0.2", "0.05 0.01 0 0.06 0.002 0.04"),
    _link("left", 1.0, "0.1 0.02 0", "0.01 0 0.001 0.02 0 0.015"),
    _link("left_hand", 0.5, "0 0.03 0.01", "0.002 0.0001 0 0.003 0 0.002"),
    _link("right", 1.2, "0 -0.1 0.05", "0.02 0.001 0 0.01 0.001 0.02"),
    _link("right_hand", 0.4, "0.02 0 0", "0.001 0 0 0.002 0 0.001"),
    _joint("waist", "revolute", "base", "torso", "0 0 0.3", "0 0 1"),
    _joint("left_shoulder", "revolute", "torso", "left", "0 0.2 0.4", "0 1 0"),
    _joint("left_slide", "prismatic", "left", "left_hand", "0.3 0 0", "1 0 0"),
    _joint("right_shoulder", "revolute", "torso", "right", "0 -0.2 0.4", "0.6 0 0.8"),
    _joint("right_elbow", "revolute", "right", "right_hand", "0 -0.3 0", "0 0 1"),
    "</robot>",
])


def test_mass_matrix_of_a_branched_tree_matches_pinocchio(tmp_path):
    """Two arms on a turning torso, one with a prismatic joint and an oblique axis: the
    composite-rigid-body entries across the branches are zero, the rest Pinocchio's."""
    path = tmp_path / "branched.urdf"
    path.write_text(BRANCHED)
    # the whole tree (load_robot would lock the branch off the task frame's chain)
    robot = robot_from_model(pin.buildModelFromUrdf(str(path)), name="branched", frame="left_hand")
    f = SymbolicModel(robot).functions
    data = robot.model.createData()
    for q in random_q(robot, np.random.default_rng(8), 30):
        M = pin.crba(robot.model, data, robot.pin_q(q))
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(np.array(f["M"](q)), M, atol=1e-12)
    names = [j.name for j in robot.joints]
    assert M[names.index("left_slide"), names.index("right_elbow")] == 0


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
