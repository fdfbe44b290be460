"""Samples held by a clearance constraint, solved on the exact distance: the witness-point
gradient against finite differences of coal's distances, the clearance kept at the margin,
the KKT sign by independent numerics, and the criterion against an exact-geometry
per-sample optimiser (scipy's SLSQP on coal's distances)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml

from planner.api import load_problem
from planner.diagnostics import NoteKind
from planner.model.witness import pair_distance, pair_index
from planner.planning import plan, planner_for
from planner.studies.exact_reference import exact_reference
from tests.helpers import ROOT

POST_TASK = ROOT / "problems" / "robots" / "panda_pose_line_post.yaml"


@pytest.fixture(scope="module")
def post_plan(tmp_path_factory):
    d = yaml.safe_load(POST_TASK.read_text())
    d.pop("output", None)
    d["path"]["samples"] = 100
    task = tmp_path_factory.mktemp("exact") / "t.yaml"
    task.write_text(yaml.safe_dump(d))
    return plan(load_problem(task))


def _coal(scene, q: np.ndarray, pair: int) -> float:
    robot = scene.robot
    pin.updateGeometryPlacements(robot.model, scene.data, scene.geom, scene.gdata, robot.pin_q(q))
    return pin.computeDistance(scene.geom, scene.gdata, pair).min_distance


def _fd(scene, q: np.ndarray, pair: int, h: float = 1e-6) -> np.ndarray:
    return np.array([(_coal(scene, q + h * e, pair) - _coal(scene, q - h * e, pair)) / (2 * h)
                     for e in np.eye(len(q))])


def test_the_witness_gradient_is_the_finite_difference_of_coals_distance(post_plan):
    """At every tenth sample of the plan and at random configurations near it, for the nearest
    link-post pair and a self-collision pair: dd/dq by the witness points equals central
    differences of coal's distance (1e-6 rad) to 1e-4 of its size."""
    scene = post_plan.problem.scene
    rng = np.random.default_rng(0)
    checked = 0
    for k in range(0, len(post_plan.Q), 10):
        q = post_plan.Q[k] + rng.normal(scale=0.02, size=post_plan.Q.shape[1])
        dist = scene.pair_distances(q)
        for pair in sorted(dist, key=dist.__getitem__)[:2]:
            m = scene.pairs.index(pair)
            got = pair_distance(scene, q, m)
            assert got.distance == pytest.approx(_coal(scene, q, m), abs=1e-12)
            ref = _fd(scene, q, m)
            assert np.abs(got.gradient - ref).max() <= 1e-4 * max(np.abs(ref).max(), 1e-3)
            checked += 1
    assert checked >= 20


def test_held_samples_keep_the_margin_exactly_and_the_multiplier_pushes_away(post_plan):
    """Every held sample keeps the margin to within 1e-5 m on the link itself (not the cover's
    slack); its stationarity along the one free direction t holds with the clearance's
    multiplier nu = (dL/dq . t) / (dd/dq . t) >= 0 (the obstacle pushes the criterion's
    descent back), dd/dq by finite differences."""
    r = post_plan
    pr = r.problem
    scene = pr.scene
    (note,) = r.notes_of(NoteKind.EXACT_CLEARANCE)
    assert note.data["polished"] == len(r.held_by_obstacle) > 10
    assert note.data["slack_before"] > 1e-3 and note.data["slack_after"] <= 1e-5
    c = scene.clearance(r.Q[r.held_by_obstacle], remembered=False)
    assert c.distance.min() >= pr.margin - 1e-9 and c.distance.max() <= pr.margin + 1e-5
    form = planner_for(pr).formulation
    import casadi as ca

    grad_L = ca.Function("g", [form.q, form.p], [ca.gradient(form.top_cost(form.q, form.p), form.q)])
    jac_e = ca.Function("J", [form.q, form.p], [ca.jacobian(form.e, form.q)])
    for k, pair in zip(r.held_by_obstacle, c.pair, strict=True):
        q, p = r.Q[k], pr.params[k]
        C = np.asarray(jac_e(q, p))
        t = np.linalg.svd(C)[2][-1]  # the null direction of the task rows
        dd = _fd(scene, q, pair_index(scene, pair))
        nu = float(np.asarray(grad_L(q, p)).ravel() @ t) / float(dd @ t)
        assert nu >= -1e-6 * max(1.0, abs(nu))


def test_the_criterion_is_the_exact_geometry_per_sample_optimum(post_plan):
    """Summed over the samples, the top cost is within 0.02 % of SLSQP's per-sample optimum on
    coal's distances started from the plan (and, held samples polished, not above it by more
    than what the 1 um spare over the margin costs)."""
    ref = exact_reference(post_plan)
    assert ref.failed == 0
    assert ref.plan_total <= ref.total * (1 + 2e-4)


def test_without_the_polish_the_cover_slack_costs_criterion(post_plan, monkeypatch):
    """The same task planned with the step `exact` left out keeps the cover's slack (over 1 mm
    at some held sample) and a higher summed cost than the plan with it: the test above could
    fail."""
    import planner.planning.pipeline as pipeline

    monkeypatch.setitem(pipeline.PIPELINES, "path",
                        tuple(s for s in pipeline.PIPELINES["path"] if s != "exact"))
    pr = load_problem(POST_TASK, samples=100)
    r = plan(pr)
    c = pr.scene.clearance(r.Q[r.held_by_obstacle], remembered=False).distance
    assert c.max() > pr.margin + 1e-3
    assert exact_reference(r).plan_total > exact_reference(post_plan).plan_total * (1 + 5e-4)
