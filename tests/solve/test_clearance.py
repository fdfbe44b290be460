"""The continuation along an active clearance constraint: every sample it holds
is the per-sample constrained optimum Ipopt finds from elsewhere, with a non-negative
multiplier; where the multiplier would turn negative the constraint lets go and the
continuation goes on."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import yaml

from planner import tolerances
from planner.api import load_problem
from planner.diagnostics import NoteKind
from planner.planning import plan, planner_for
from tests.helpers import PATENT, ROOT

ROBOTS = ROOT / "problems" / "robots"


def _planar_post_task() -> dict:
    """Case 3.2 at 60 samples with a post its unconstrained plan sweeps link 1 through, on the
    start's branch (`search: branch`: the global search's plan goes around elsewhere)."""
    d = yaml.safe_load((PATENT / "case_3_2_gravity.yaml").read_text())
    d.pop("output")
    d["path"]["samples"] = 60
    d["redundancy"]["search"] = "branch"
    d["environment"] = {"margin": 0.02,
                        "obstacles": [{"name": "post", "shape": "sphere", "center": [-0.2, -0.4], "radius": 0.1}]}
    return d


def _load(tmp_path, d: dict):
    task = tmp_path / "t.yaml"
    task.write_text(yaml.safe_dump(d))
    return load_problem(task)


def _planar_post(tmp_path):
    return _load(tmp_path, _planar_post_task())


def test_a_followed_sample_is_the_per_sample_constrained_optimum(tmp_path):
    """At the samples the post holds, Ipopt started a tenth of a radian away (on the path) finds
    the same configuration: min L s.t. the task and every capsule-ball distance row >= the margin
    (plus the 1 um the exact polish keeps: `tolerances.EXACT_SPARE`)."""
    pr = _planar_post(tmp_path)
    planner = planner_for(pr)
    r = plan(pr)
    held = np.asarray(r.held_by_obstacle)
    assert held.size >= 5
    assert any(n.data.get("how") == "continuation" for n in r.notes_of(NoteKind.OBSTACLE_HELD))
    form = planner.formulation
    g = pr.scene.symbolic(pr.sym, pr.margin + tolerances.EXACT_SPARE)  # every exact capsule-ball row
    x, p, hd = form.q, ca.SX.sym("p", form.p.shape[0]), form.hd
    c = ca.Function("c", [form.q, form.p, form.hd], [form.constraints])(x, p, hd)
    cost = form.top_cost(x, p)
    solver = ca.nlpsol("ref", "ipopt", {"x": x, "p": ca.vertcat(p, hd), "f": cost, "g": ca.vertcat(c, g(x))},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12})
    nc, ng = int(c.shape[0]), int(g.size1_out(0))
    for k in held[:: max(1, held.size // 6)]:
        sol = solver(x0=r.Q[k] + np.array([0.1, -0.1, 0.1]), p=np.concatenate([pr.params[k], pr.levels[0].h_target]),
                     lbg=np.zeros(nc + ng), ubg=np.concatenate([np.zeros(nc), np.full(ng, np.inf)]))
        assert solver.stats()["success"]
        np.testing.assert_allclose(np.array(sol["x"]).ravel(), r.Q[k], atol=1e-6)
        assert float(np.asarray(sol["lam_g"])[nc:].max()) <= 1e-9  # Ipopt's sign: active lower bounds have lam <= 0


def test_the_constraint_lets_go_and_the_continuation_goes_on():
    """Panda self-collision: link 5 is held 4.5 cm from link 1 from the first samples on (on the
    exact distance from sample 3: the samples before are free optima that keep the margin);
    where the multiplier would turn negative the plan leaves the constraint, and every sample
    after is the continuation's (stationary: the plan is optimal, no sample on the fallback
    list)."""
    pr = load_problem(ROBOTS / "panda_self_collision.yaml")
    r = plan(pr)
    held = np.asarray(r.held_by_obstacle)
    assert held.size >= 5 and 1 <= held[0] <= 3 and held[-1] < len(r.Q) - 10
    assert np.array_equal(held, np.arange(held[0], held[-1] + 1))  # one stretch
    assert r.clearance.min() >= pr.margin - 1e-9
    assert r.status.value == "optimal" and not r.fallback
    assert r.worst_task_error < 1e-9 and pr.robot.bounds.contains(r.Q).all()
    assert any(n.data.get("how") == "continuation" for n in r.notes_of(NoteKind.OBSTACLE_HELD))


@pytest.mark.parametrize(("variant", "samples"), [("minimize", 60), ("priorities", 60), ("minimize", 100)])
def test_priorities_and_direct_minimisation_keep_the_clearance_in_the_whole_path_nlp(tmp_path, variant, samples):
    """Without the one-level stationarity plan's continuation along the constraint, the whole-path
    NLP itself carries the clearance rows: the planar plan through the post goes around it. (At
    100 samples the swept branch around the post had joint steps of twice max_step, and Ipopt's
    warm-start settings then ended in a failed restoration.)"""
    d = _planar_post_task()
    d["path"]["samples"] = samples
    if variant == "minimize":
        d["redundancy"]["method"] = "minimize"
    else:
        d["redundancy"]["tasks"] = [dict(d["redundancy"]["tasks"][0], priority=1),
                                    {"criterion": "posture", "priority": 2}]
    pr = _load(tmp_path, d)
    free = dict(d)
    free.pop("environment")
    assert pr.scene is not None
    assert pr.scene.clearance(plan(_load(tmp_path, free)).Q).distance.min() < 0  # through the post
    r = plan(pr)
    assert r.clearance.min() >= pr.margin - 1e-9
    assert r.worst_task_error < 1e-9 and pr.robot.bounds.contains(r.Q).all()
    assert r.held_by_obstacle
    assert any(n.data.get("how") == "whole-path" for n in r.notes_of(NoteKind.OBSTACLE_HELD))


def test_the_per_sample_optimiser_keeps_the_clearance(tmp_path):
    """Started at the obstacle-free optimum, inside the post, from a clear previous sample, the
    per-sample optimiser returns a configuration that keeps the margin; without the environment
    it returns the optimum inside the post."""
    d = _planar_post_task()
    pr = _load(tmp_path, d)
    free_task = dict(d)
    free_task.pop("environment")
    free = _load(tmp_path, free_task)
    assert pr.scene is not None
    Q_free = plan(free).Q
    k = int(np.argmin(pr.scene.clearance(Q_free).distance))
    Q_clear = plan(pr).Q
    assert pr.scene.clearance(Q_clear[k - 1 : k]).distance[0] >= pr.margin - 1e-9
    opt = planner_for(pr).solver.optimiser
    q, ok = opt.optimise(Q_free[k], pr.params[k], Q_clear[k - 1], 1e-6)
    assert ok and float(opt.clearance(q)) >= -1e-9
    assert pr.scene.clearance(q[None]).distance[0] >= pr.margin - 1e-6
    q_free, ok_free = planner_for(free).solver.optimiser.optimise(Q_free[k], free.params[k], Q_clear[k - 1], 1e-6)
    assert ok_free and pr.scene.clearance(q_free[None]).distance[0] < 0.0


def test_the_global_branch_search_keeps_to_collision_free_nodes(tmp_path, monkeypatch):
    """`redundancy.search: global` among obstacles: the dynamic programme chooses its branch among
    the swept configurations that keep the margin. A ball where the obstacle-free global branch
    puts link 2 at sample 15 (link 3 passes it later): every node chosen keeps the margin."""
    d = yaml.safe_load((PATENT / "case_3_2_gravity.yaml").read_text())
    d.pop("output")
    d["path"]["samples"] = 60
    d["redundancy"]["search"] = "global"
    d["environment"] = {"margin": 0.02, "self_collision": False,
                        "obstacles": [{"name": "ball", "shape": "sphere", "center": [1.36, -0.62], "radius": 0.05}]}
    pr = _load(tmp_path, d)
    assert pr.scene is not None
    import planner.solve.globalsearch as gs

    chosen = []
    dp = gs.dynamic_programming

    def recording(nodes, costs, max_step, wrap, *rest):
        choice = dp(nodes, costs, max_step, wrap, *rest)
        chosen.append(np.array([nodes[k][i] for k, i in enumerate(choice)]))
        return choice

    monkeypatch.setattr(gs, "dynamic_programming", recording)
    gs.global_continuation(planner_for(pr).solver)
    assert pr.scene.clearance(chosen[0]).distance.min() >= pr.margin


def test_an_optimal_start_next_to_an_obstacle_moves_onto_the_constraint(tmp_path):
    """A post the optimal start keeps only 3 mm more than the margin from, while the cover around
    link 4 already breaks it there: the start is solved again on the constraint (sample 0 held)
    rather than the cover's rows relaxed to their values at it, which let the link itself come
    within 7 mm of the post (10 mm margin) further on."""
    d = yaml.safe_load((ROOT / "problems" / "robots" / "panda_pose_line_post.yaml").read_text())
    d.pop("output")
    d["environment"]["obstacles"] = [{"name": "post", "shape": "cylinder", "start": [-0.1, -0.25, 0.0],
                                      "end": [-0.1, -0.25, 1.0], "radius": 0.05}]
    pr = _load(tmp_path, d)
    r = plan(pr)
    assert r.clearance.min() >= pr.margin - 1e-9
    assert 0 in r.held_by_obstacle
    assert r.worst_task_error < 1e-9 and pr.robot.bounds.contains(r.Q).all()


def _planar_fold_task(weights: list[float], environment: bool) -> dict:
    """A 3R arm drawing a small circle near its base: folded, its gravity optimum crosses link 3
    over link 1 (the links of the built-in arms are capsules in one plane)."""
    d = {"name": "planar-fold", "robot": {"model": "planar3r", "frame": "tip"},
         "path": {"coordinates": ["x", "y"], "time": [0, 2 * np.pi], "samples": 60,
                  "expression": {"x": "0.6 + 0.2*cos(t)", "y": "0.2*sin(t)"}},
         "initial": {"optimal": True},
         "redundancy": {"tasks": [{"criterion": "gravity", "weights": weights, "priority": 1}]},
         "timing": {"method": "none"}}
    if environment:
        d["environment"] = {"margin": 0.02, "self_collision": True}
    return d


def test_a_planar_arm_keeps_clear_of_its_own_links(tmp_path):
    """Self-collision rows of a built-in planar arm (spheres covering one link against the other's
    axis) are at most the exact capsule distance less the margin, and they hold the plan off
    its own links where the obstacle-free plan folds link 3 over link 1."""
    free = plan(_load(tmp_path, _planar_fold_task([0, 1, 0], False)))
    pr = _load(tmp_path, _planar_fold_task([0, 1, 0], True))
    assert pr.scene.pairs == [(0, 2)]
    assert pr.scene.clearance(free.Q).distance.min() < 0  # the links cross
    rows = pr.scene.symbolic(pr.sym, pr.margin)
    Q = np.random.default_rng(3).uniform(-np.pi, np.pi, (200, 3))
    exact = pr.scene.clearance(Q).distance
    apart = exact > 0  # coal's penetration depths are estimates
    assert apart.sum() > 100
    assert np.all(np.asarray(rows.map(len(Q))(Q.T)).min(axis=0)[apart] <= exact[apart] - pr.margin + 1e-12)
    r = plan(pr)
    assert r.clearance.min() >= pr.margin
    assert len(r.held_by_obstacle) >= 10 and {r.clearance_pair[k] for k in r.held_by_obstacle} == {"link1|link3"}
    assert r.worst_task_error <= 1e-9


def test_a_costly_detour_keeps_its_local_plan_where_the_global_search_fails(tmp_path, monkeypatch):
    """`search: local`: the post holds the start's branch at a cost, the global search is tried,
    and where it fails (a PlanningError) the local plan stands, the note saying why."""
    import planner.planning.branch as branch
    from planner.diagnostics import NoteKind
    from planner.errors import PlanningError

    def failing(*args, **kwargs):
        raise PlanningError("global search: no continuous branch connects the path's samples")

    monkeypatch.setattr(branch, "global_continuation", failing)
    d = _planar_post_task()
    d["redundancy"]["search"] = "local"
    pr = _load(tmp_path, d)
    r = plan(pr)
    (note,) = r.notes_of(NoteKind.OBSTACLE_DETOUR)
    assert note.data["taken"] == "local" and "no continuous branch" in note.data["reason"]
    assert note.data["global"] is None and note.data["rise"] > 0.05
    assert r.held_by_obstacle and r.clearance.min() >= pr.margin - 1e-9


@pytest.mark.robots
def test_a_branch_that_cannot_keep_the_margin_fails_with_the_evidence(tmp_path):
    """A post across the Panda's forearm for most of the line: the window NLP that keeps the
    margin stops at its wall-time budget, the global branch search finds no way either, and the
    plan ends naming the link, the obstacle, the samples and the budget."""
    from click.testing import CliRunner

    from cli.main import cli
    from planner.solve.transcription import CLEARANCE_NLP_BUDGET

    d = yaml.safe_load((ROBOTS / "panda_pose_line_post.yaml").read_text())
    d.pop("output")
    d["environment"]["obstacles"] = [{"name": "post", "shape": "cylinder", "start": [0.25, 0.12, 0.0],
                                      "end": [0.25, 0.12, 1.0], "radius": 0.1}]
    f = tmp_path / "blocked.yaml"
    f.write_text(yaml.safe_dump(d))
    res = CliRunner().invoke(cli, ["plan", str(f), "-o", str(tmp_path / "b.h5")])
    assert res.exit_code == 1, res.output
    assert "panda_link5_0" in res.output and "post" in res.output and "sample" in res.output
    assert f"stopped at its {CLEARANCE_NLP_BUDGET:g} s budget" in res.output
    assert not (tmp_path / "b.h5").exists()
