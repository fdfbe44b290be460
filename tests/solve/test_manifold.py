"""The traced self-motion curve (`planner.solve.manifold`) against the planar 3R arm's closed form."""

from __future__ import annotations

import numpy as np
import pytest

from planner.model.sources import PLANAR_LINK_LENGTH as L
from planner.planning import planner_for
from planner.solve.initial import StartBatch
from planner.solve.manifold import STEP, is_one_dimensional, trace, turn_distance
from tests.helpers import planar_task, problem_from


def _closed_form(x: np.ndarray, elbow: int) -> np.ndarray:
    """Every configuration (absolute link angles, the user's theta) putting the tip of the equal-link 3R arm at x,
    link 3 at 2000 angles phi, one elbow sign: the wrist w = x - L e(phi) reached by links 1, 2
    at alpha +- beta, alpha the direction of w, cos beta = |w| / 2L."""
    phi = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
    w = x[None] - L * np.c_[np.cos(phi), np.sin(phi)]
    r = np.linalg.norm(w, axis=1)
    ok = r <= 2 * L
    alpha, beta = np.arctan2(w[:, 1], w[:, 0]), np.arccos(np.clip(r / (2 * L), -1, 1))
    return np.c_[alpha + elbow * beta, alpha - elbow * beta, phi][ok]


def _traced(x):
    pr = problem_from(planar_task(path={"coordinates": ["x", "y"], "point": list(x)}))
    solver = planner_for(pr).solver
    batch = StartBatch(solver, pr.params[0])
    seed = pr.robot.q_from_theta(_closed_form(np.asarray(x), +1)[0])
    (tr,) = trace(solver.form, batch.constraint_rows, seed[None], pr.params[0], batch.hd)
    return pr, solver.form, tr


@pytest.mark.parametrize("x, loops", [((0.5, 0.2), 2), ((1.5, 0.5), 1)])
def test_the_trace_follows_the_whole_curve_through_its_seed(x, loops):
    """Near the base every wrist point is reachable: the elbow signs are two separate loops, the
    trace covers its own and none of the other. Farther out the elbow straightens at some phi and
    the signs join into one loop: the trace covers both."""
    pr, form, tr = _traced(x)
    assert is_one_dimensional(form)
    assert tr.closed
    e_pos, _ = pr.task_errors(tr.nodes, np.zeros(len(tr.nodes), dtype=int))
    assert e_pos.max() < 1e-10
    steps = [turn_distance(form, tr.nodes[i + 1][None], tr.nodes[i])[0] for i in range(len(tr.nodes) - 1)]
    assert np.allclose(steps, STEP, rtol=1e-2)
    for elbow in (+1, -1):
        configurations = pr.robot.q_from_theta(_closed_form(np.asarray(x), elbow))
        near = np.array([turn_distance(form, tr.nodes, q).min() for q in configurations])
        if elbow == 1 or loops == 1:
            assert near.max() <= 0.51 * STEP  # every configuration of the curve within half a step of a node
        else:
            assert near.min() > 0.1  # the other loop is not the traced one


def test_the_arc_through_the_seed_stops_at_the_first_rejected_node_either_way():
    """On a closed trace the arc wraps round past the last node; on an open one it ends at the
    trace's ends; the seed itself is always on it (the plan's own configuration)."""
    from planner.solve.manifold import Trace

    nodes = np.zeros((8, 2))
    keep = np.array([1, 1, 0, 1, 1, 1, 0, 1], dtype=bool)
    closed = Trace(nodes, True, 0)
    assert np.flatnonzero(closed.arc(keep)).tolist() == [0, 1, 7]
    open_ = Trace(nodes, False, 4)
    assert np.flatnonzero(open_.arc(keep)).tolist() == [3, 4, 5]
    assert np.flatnonzero(Trace(nodes, False, 0).arc(keep)).tolist() == [0, 1]
    assert np.flatnonzero(closed.arc(np.ones(8, dtype=bool))).tolist() == list(range(8))
    assert np.flatnonzero(Trace(nodes, True, 2).arc(keep)).tolist() == [0, 1, 2, 3, 4, 5, 7]


@pytest.mark.parametrize("x", [(0.5, 0.2), (1.5, 0.5)])
def test_the_sweep_covers_both_elbow_loops_of_the_closed_form(x):
    """The global search's sweep (`sweep_manifold`: every joint fixed at 120 values, compiled
    Newton rounds) at one sample: every node on the path, and every closed-form configuration of
    either elbow sign within two grid steps of a node (2-norm over the joints; the union of the
    joints' sweeps fills in where one joint turns)."""
    from planner.solve.globalsearch import sweep_manifold

    pr = problem_from(planar_task(path={"coordinates": ["x", "y"], "point": list(x)}))
    form = planner_for(pr).formulation
    (nodes,) = sweep_manifold(form, grid=120, seeds=4)
    e_pos, _ = pr.task_errors(nodes, np.zeros(len(nodes), dtype=int))
    assert e_pos.max() < 1e-10
    grid_step = 2 * np.pi / 120
    for elbow in (+1, -1):
        configurations = pr.robot.q_from_theta(_closed_form(np.asarray(x), elbow))
        near = np.array([turn_distance(form, nodes, q).min() for q in configurations])
        assert near.max() <= 2 * grid_step, (elbow, near.max())
