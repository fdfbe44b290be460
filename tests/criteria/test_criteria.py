"""Criteria catalogue: closed forms, Pinocchio numerics, gradients, parameter checks."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from planner.criteria import CATALOGUE, make_criterion
from planner.criteria.base import make_context
from planner.errors import CriterionParameterError
from planner.model.taskspace import TaskSpaceSpec
from planner.solve.conditions import StationarityModel, cofactor_signs, cofactor_vector
from tests.conftest import random_q

XY = TaskSpaceSpec(("x", "y"))
XYZ = TaskSpaceSpec(("x", "y", "z"))


def _planar_ctx(robot, th0=(0.3, 0.2, 0.1)):
    return make_context(robot, XY, robot.q_from_theta(np.array(th0)))


def _phi_fn(ctx, crit):
    b = crit.bind(ctx)
    sm = StationarityModel(ctx.sym.q, ca.SX.sym("p", 0), ctx.robot.S, b.expr,
                           ctx.task.residual(ca.SX.sym("p", 2)), ctx.task.jacobian, ca.SX(0, 1))
    return ca.Function("phi", [ctx.sym.q], [sm.phi_cofactor(), cofactor_vector(ctx.J)])


def test_cofactor_planar_absolute(planar3r_abs):
    ctx = _planar_ctx(planar3r_abs)
    f = ca.Function("N", [ctx.sym.q], [cofactor_vector(ctx.J)])
    for th in np.random.default_rng(1).uniform(-3, 3, (30, 3)):
        N = np.array(f(planar3r_abs.q_from_theta(th))).ravel()
        t1, t2, t3 = th
        np.testing.assert_allclose(N, [np.sin(t3 - t2), np.sin(t1 - t3), np.sin(t2 - t1)], atol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4, 7])
def test_numeric_cofactor_signs_match_the_symbolic_cofactor_vector(n):
    """The report orients the null direction by sign(z . N) from det([A; z^T]) in numpy."""
    A_sym = ca.SX.sym("A", n - 1, n)
    f = ca.Function("N", [A_sym], [cofactor_vector(A_sym)])
    rng = np.random.default_rng(n)
    A = rng.normal(size=(50, n - 1, n))
    z = rng.normal(size=(50, n))
    ref = np.sign([float(np.dot(z[i], np.array(f(A[i])).ravel())) for i in range(50)])
    np.testing.assert_array_equal(cofactor_signs(A, z), ref)
    assert (ref > 0).any() and (ref < 0).any()


def test_planar_closed_forms(planar3r_abs):
    ctx = _planar_ctx(planar3r_abs)
    mech = make_criterion("mechanical_advantage", {"force_direction": [0, 1], "weights": [1, 0, 0]})
    grav = make_criterion("gravity", {"weights": [0, 0, 1]})
    comp = make_criterion("compliance", {"stiffness": [0.1] * 3, "entry": [2, 2]})
    d = np.radians([5, 1, 1])
    sens = make_criterion("sensitivity", {"joint_errors": d, "weights": [0, 1]})
    f_mech, f_grav = _phi_fn(ctx, mech), _phi_fn(ctx, grav)
    b_mech, b_grav, b_comp, b_sens = (c.bind(ctx) for c in (mech, grav, comp, sens))
    assert comp.sense == "track"
    g = 9.81
    ratios_mech, ratios_grav = [], []
    for th in np.random.default_rng(2).uniform(-3, 3, (40, 3)):
        q = planar3r_abs.q_from_theta(th)
        t1, t2, t3 = th
        assert b_mech.value(q) == pytest.approx(np.cos(t1) ** 2, abs=1e-12)  # tau_1 = cos th1
        assert b_grav.value(q) == pytest.approx((5 * g * np.cos(t3)) ** 2, rel=1e-12, abs=1e-9)
        assert b_comp.value(q) == pytest.approx(10 * (np.cos(t1) ** 2 + np.cos(t2) ** 2 + np.cos(t3) ** 2))
        dy = d[0] * np.cos(t1) + d[1] * np.cos(t2) + d[2] * np.cos(t3)
        assert b_sens.value(q) == pytest.approx(dy**2, abs=1e-15)
        ratios_mech.append(float(f_mech(q)[0]) / (np.sin(t3 - t2) * np.sin(2 * t1)))
        ratios_grav.append(float(f_grav(q)[0]) / (np.sin(t2 - t1) * np.sin(2 * t3)))
    # Phi proportional to the patent's expressions: the same constant at every configuration
    np.testing.assert_allclose(ratios_mech, ratios_mech[0], rtol=1e-9)
    np.testing.assert_allclose(ratios_grav, ratios_grav[0], rtol=1e-9)


def _all_bound(ctx):
    out = []
    for name, cls in CATALOGUE.items():
        try:
            out.append(cls().bind(ctx))
        except CriterionParameterError:
            # planar arms have no finite limits; no environment, no clearance (tests/model/test_spheres.py)
            assert name in ("joint_limits", "clearance")
    return out


@pytest.mark.parametrize("which", ["planar3r", "panda"])
def test_gradients_match_finite_differences(which, planar3r_abs, panda):
    robot = planar3r_abs if which == "planar3r" else panda
    spec = XY if which == "planar3r" else TaskSpaceSpec(("x", "y", "z"), "full")
    rng = np.random.default_rng(11)
    ctx = make_context(robot, spec, random_q(robot, rng)[0])
    bound = _all_bound(ctx)
    assert len(bound) >= len(CATALOGUE) - 2
    for b in bound:
        for q in random_q(robot, rng, 5):
            g = b.gradient(q)
            h = 1e-6
            fd = np.array([(b.value(q + h * e) - b.value(q - h * e)) / (2 * h) for e in np.eye(robot.n)])
            scale = max(np.abs(fd).max(), 1e-8)
            noise = 1e-8 * max(1.0, abs(b.value(q)))  # rounding of the difference quotient
            assert np.abs(g - fd).max() <= 1e-5 * scale + noise, b.name


def test_dynamic_criteria_against_pinocchio(panda):
    rng = np.random.default_rng(4)
    ctx = make_context(panda, XYZ, random_q(panda, rng)[0])
    data = panda.model.createData()
    fid = panda.frame_id()
    W = rng.uniform(0.5, 2, panda.n)
    b = {
        "gravity": make_criterion("gravity", {"weights": W}).bind(ctx),
        "payload": make_criterion("payload_gravity", {"mass": 2.5}).bind(ctx),
        "coupling": make_criterion("inertia_coupling").bind(ctx),
        "inertia": make_criterion("joint_inertia", {"joint": "panda_joint2"}).bind(ctx),
        "ee_spec": make_criterion("ee_mass", {"variant": "spectral"}).bind(ctx),
        "ee_trace": make_criterion("ee_mass", {"variant": "trace"}).bind(ctx),
        "impact": make_criterion("impact", {"normal": [0, 0, 2], "restitution": 0.5,
                                            "approach_velocity": [0, 0, -0.3]}).bind(ctx),
        "manip": make_criterion("manipulability").bind(ctx),
        "comp": make_criterion("compliance", {"stiffness": [100.0] * 7}).bind(ctx),
    }
    for q in random_q(panda, rng, 20):
        pq = panda.pin_q(q)
        G = pin.computeGeneralizedGravity(panda.model, data, pq)
        M = pin.crba(panda.model, data, pq)
        M = np.triu(M) + np.triu(M, 1).T
        J = pin.computeFrameJacobian(panda.model, data, pq, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        assert b["gravity"].value(q) == pytest.approx(G @ np.diag(W) @ G, rel=1e-10)
        tau_p = -2.5 * J.T @ panda.model.gravity.linear
        assert b["payload"].value(q) == pytest.approx(tau_p @ tau_p, rel=1e-10)
        assert b["coupling"].value(q) == pytest.approx(np.sum(M**2) - np.sum(np.diag(M) ** 2), rel=1e-10)
        assert b["inertia"].value(q) == pytest.approx(M[1, 1], rel=1e-10)
        Linv = J @ np.linalg.solve(M, J.T)
        s1 = np.linalg.svd(J, compute_uv=False)[0]
        assert b["ee_spec"].value(q) == pytest.approx(s1 / np.linalg.eigvalsh(Linv)[0], rel=1e-8)
        assert b["ee_trace"].value(q) == pytest.approx(
            np.sqrt(np.trace(J @ J.T)) * np.trace(np.linalg.inv(Linv)), rel=1e-8)
        assert b["impact"].value(q) == pytest.approx(1.5 * 0.3 / Linv[2, 2], rel=1e-10)
        assert b["manip"].value(q) == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-8)
        C = J @ J.T / 100.0
        assert b["comp"].value(q) == pytest.approx(np.sum(C**2), rel=1e-10)


def test_planar_classification_min_and_max(planar3r_abs):
    """At a fixed tip point, gravity on link 3 (cos^2 th3) has its minimum where
    th3 is closest to 90 deg and its maximum where th3 is farthest: classify both."""
    from scipy.optimize import brentq

    ctx = make_context(planar3r_abs, XY, np.zeros(3))
    b = make_criterion("gravity", {"weights": [0, 0, 1]}).bind(ctx)
    p = ca.SX.sym("p", 2)
    sm = StationarityModel(ctx.sym.q, p, planar3r_abs.S, b.expr, ctx.task.residual(p), ctx.task.jacobian,
                           ca.SX(0, 1))
    target = np.array([1.2, 0.4])

    def ik(t3):
        # place link 3 at angle t3, solve links 1-2 (elbow sign +) for the wrist point
        w = target - np.array([np.cos(t3), np.sin(t3)])
        d = np.linalg.norm(w)
        a = np.arctan2(w[1], w[0])
        c = np.arccos(np.clip(d / 2, -1, 1))
        return np.array([a - c, a + c, t3])

    # sweep the self-motion manifold and pick the sampled min and max of L
    t3s = np.linspace(-np.pi, np.pi, 20001)
    ok = [t for t in t3s if np.linalg.norm(target - [np.cos(t), np.sin(t)]) <= 2]
    vals = [b.value(planar3r_abs.q_from_theta(ik(t))) for t in ok]
    th_min, th_max = ik(ok[int(np.argmin(vals))]), ik(ok[int(np.argmax(vals))])
    # refine with the stationarity condition, then classify
    cls = sm.classify(np.array([planar3r_abs.q_from_theta(th_min), planar3r_abs.q_from_theta(th_max)]),
                      np.array([target, target]))
    assert cls == ["min", "max"]
    assert brentq  # scipy available


@pytest.mark.parametrize(
    "name,params,match",
    [
        ("gravity", {"weights": [1, 1]}, "weights"),
        ("compliance", {"stiffness": [1, -1, 1]}, "stiffness"),
        ("impact", {"normal": [0, 0]}, "normal"),
        ("payload_gravity", {"mass": -1}, "mass"),
        ("sensitivity", {"weights": [1, 1, 1]}, "weights"),
        ("ee_mass", {"variant": "nuclear"}, "variant"),
    ],
)
def test_bad_parameters_name_criterion_and_parameter(planar3r_abs, name, params, match):
    ctx = _planar_ctx(planar3r_abs)
    with pytest.raises(CriterionParameterError) as e:
        make_criterion(name, params).bind(ctx)
    assert e.value.criterion == name and match in str(e.value)
