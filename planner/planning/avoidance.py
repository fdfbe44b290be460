"""The clearance constraint of a plan among obstacles, and the start that keeps the margin.

The rows: a planar arm's link capsules against sphere, capsule and cylinder
obstacles (exact); a URDF robot's conservative sphere cover
(`planner.model.spheres`) against every obstacle shape and between its own links,
for the pairs that come near along the plan. One smooth minimum of them per
configuration (`CLEARANCE_SOFTNESS`: at most their minimum, so that it >= 0 keeps
every row >= 0, and one constraint per configuration instead of one per row keeps
the NLPs' linear algebra small) is the `Clearance` constraint
(`planner.solve.constraints`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.model.collision import CoverRows
from planner.model.spheres import CLEARANCE_SOFTNESS, smooth_min
from planner.planning.planner import Planner


class ClearanceFunctionKey(NamedTuple):
    rows: Any  # None for a planar arm's capsules, else the `CoverRows`


def row_function(planner: Planner, rows: CoverRows | None) -> ca.Function | None:
    """q -> clearance rows (>= 0: the margin kept, plus `tolerances.CLEARANCE_KEPT`): a planar
    arm's link capsules (rows None), or a URDF robot's cover `rows`."""
    pr = planner.problem
    scene, sym = pr.scene, pr.sym
    assert scene is not None
    if rows is not None:
        return scene.cover_function(sym.joint_poses, sym.q, rows, pr.margin + tolerances.CLEARANCE_KEPT)
    return scene.symbolic(sym, pr.margin + tolerances.CLEARANCE_KEPT)


def clearance_function(planner: Planner, rows: CoverRows | None) -> ca.Function | None:
    """q -> the smooth minimum of the clearance rows, built once per rows."""

    def build() -> ca.Function | None:
        f = row_function(planner, rows)
        if f is None:
            return None
        q = ca.SX.sym("q", f.size1_in(0))
        return ca.Function("clearance", [q], [smooth_min(f(q), CLEARANCE_SOFTNESS)])

    return planner.formulation.built(ClearanceFunctionKey(rows), build)


def relaxed(planner: Planner, rows: CoverRows, held: np.ndarray) -> CoverRows:
    """`rows` relaxed to their values at the held configurations (rows of `held`) where those
    are negative: a held sample keeps its cover values, so the NLP stays feasible there.
    Obstacle rows only where the task gives its start: an optimal start may move (it is
    solved again on the constraint), and a relaxed obstacle row would let the cover, larger
    than the link, sit at that value along the whole path, the link itself closer than the
    margin elsewhere."""
    if not len(rows) or not len(held):
        return rows
    f = row_function(planner, rows)
    assert f is not None
    values = np.asarray(f.map(len(held))(held.T)).min(axis=1) + tolerances.CLEARANCE_KEPT
    if planner.problem.q_start is None:
        values[: len(rows.obstacle)] = np.inf
    return rows.relax(values)


def holding(planner: Planner, pairs: list[str], held: np.ndarray) -> list[str]:
    """The obstacles, or link pairs ("a against b"), nearest at the held samples."""
    scene = planner.problem.scene
    assert scene is not None
    obstacle_names = {o.name for o in scene.specs}
    return sorted({b if b in obstacle_names else f"{a} against {b}"
                   for a, b in (pairs[k].split("|") for k in held.tolist())})


def constrained_start(planner: Planner, q0: np.ndarray) -> np.ndarray | None:
    """The top level's optimum at s_0 with the clearance rows >= 0, from q0 (None: Ipopt failed)."""
    pr, form = planner.problem, planner.formulation
    assert pr.scene is not None
    rows = None
    if pr.robot.source is not None:
        # rows of pairs that keep the margin at q0 relaxed to their cover values there: only the
        # colliding pairs must move
        rows = pr.scene.cover_rows(q0[None], pr.margin)
        if len(rows):
            exact = pr.scene.pair_distances(q0)
            f = row_function(planner, rows)
            assert f is not None
            values = np.asarray(f(q0)).ravel() + tolerances.CLEARANCE_KEPT
            kept = np.array([exact[p] >= pr.margin for p in pr.scene.row_pairs(rows)])
            rows = rows.relax(np.where(kept, values, 0.0))
    function = clearance_function(planner, rows)
    if function is None:
        return None
    x = form.q
    p0 = ca.DM(pr.params[0])
    hd = ca.DM(pr.levels[0].h_target)
    c = ca.Function("c", [form.q, form.p, form.hd], [form.constraints])(x, p0, hd)
    clear = function(x)
    lo, hi = pr.robot.bounds.nlp_box()
    solver = ca.nlpsol("clear_start", "ipopt", {"x": x, "f": form.top_cost(x, p0), "g": ca.vertcat(c, clear)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": tolerances.CLEAR_START_IPOPT, "ipopt.max_iter": 300})
    nc = int(c.shape[0])
    sol = solver(x0=q0, lbx=lo, ubx=hi, lbg=np.zeros(nc + clear.shape[0]),
                 ubg=np.concatenate([np.zeros(nc), np.full(clear.shape[0], np.inf)]))
    if not solver.stats()["success"]:
        return None
    out = np.array(sol["x"]).ravel()
    e_pos, e_rot = pr.task_errors(out[None], slice(0, 1))
    return out if max(e_pos[0], e_rot[0]) <= tolerances.START_ON_PATH else None
