"""Environments (issue 16): obstacles validated, clearance measured with coal on
the collision geometry, planar arms planned around spheres (the optimum held by the obstacle
where it is active), and no plan that comes closer than the margin leaves redplan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.model.collision import CollisionScene, obstacle
from planner.model.sources import load_robot
from tests.helpers import PATENT


def _task(obstacles, margin=0.02) -> dict:
    d = yaml.safe_load((PATENT / "case_3_2_gravity.yaml").read_text())
    d.pop("output")
    d["path"]["samples"] = 60
    d["environment"] = {"margin": margin, "obstacles": obstacles}
    return d


def invoke(tmp_path: Path, d: dict, *args) -> tuple[int, str]:
    task = tmp_path / "t.yaml"
    task.write_text(yaml.safe_dump(d))
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(tmp_path / "p.h5"), *map(str, args)])
    out = res.output + (res.stderr if res.stderr_bytes is not None else "")
    assert "Traceback" not in out, out
    return res.exit_code, out


def _segment_distance(p, a, b) -> float:
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def test_planar_clearance_is_the_closed_form_capsule_to_sphere_distance():
    robot = load_robot("planar3r", coordinates="absolute")
    ball = obstacle({"name": "ball", "shape": "sphere", "center": [0.4, 1.6], "radius": 0.2}, 1.0, Path("."),
                    "environment.obstacles[0]")
    scene = CollisionScene(robot, [ball], self_collision=False, link_radius=0.05)
    rng = np.random.default_rng(0)
    for _ in range(20):
        th = rng.uniform(-np.pi, np.pi, 3)
        q = robot.q_from_theta(th)
        joints = np.vstack([[0, 0], np.cumsum(np.column_stack([np.cos(th), np.sin(th)]), axis=0)])
        c = np.array([0.4, 1.6])
        expected = min(_segment_distance(c, joints[i], joints[i + 1]) for i in range(3)) - 0.05 - 0.2
        got = scene.clearance(q[None])
        if expected > 1e-3:  # coal's distance is exact for separated convex shapes
            assert got.distance[0] == pytest.approx(expected, abs=1e-9)
            assert got.pair[0].endswith("|ball")


@pytest.mark.parametrize("self_collision", [False, True])
def test_the_lower_bounds_are_at_most_coals_clearance_and_keeps_answers_as_it_does(self_collision):
    """A planar arm among every planar shape: `lower_bounds` never exceeds coal's clearance (where
    it does not penetrate), and `keeps` gives `clearance(Q) >= margin` at every configuration."""
    robot = load_robot("planar4r", coordinates="absolute")
    specs = [{"name": "ball", "shape": "sphere", "center": [0.4, 1.6], "radius": 0.2},
             {"name": "crate", "shape": "box", "center": [-1.0, 0.5, 0.0], "size": [0.3, 0.6, 0.2], "rpy": [0, 0, 20]},
             {"name": "rod", "shape": "capsule", "start": [1.2, -1.0], "end": [1.6, 0.2], "radius": 0.15},
             {"name": "pipe", "shape": "cylinder", "start": [-0.5, -1.5, -0.1], "end": [0.5, -1.2, 0.1],
              "radius": 0.1}]
    obstacles = [obstacle(s, 1.0, Path("."), f"environment.obstacles[{i}]") for i, s in enumerate(specs)]
    scene = CollisionScene(robot, obstacles, self_collision=self_collision, link_radius=0.05)
    Q = np.random.default_rng(3).uniform(-np.pi, np.pi, size=(400, robot.n))
    exact = scene.clearance(Q, remembered=False).distance
    lower = scene.lower_bounds(Q)
    clear = exact > 0
    assert clear.sum() > 100 and (~clear).sum() > 20
    assert np.all(lower[clear] <= exact[clear] + 1e-9)
    assert np.median(exact[clear] - lower[clear]) < 0.05  # a bound that decides most rows
    for margin in (0.0, 0.02, 0.1):
        np.testing.assert_array_equal(scene.keeps(Q, margin), exact >= margin)


def test_a_plan_clear_of_its_obstacles_records_its_clearance(tmp_path):
    code, text = invoke(tmp_path, _task([{"name": "ball", "shape": "sphere", "center": [-1.0, 1.5], "radius": 0.2}]))
    assert code == 0, text
    from planner.io.planfile import read_plan as read

    p = read(tmp_path / "p.h5")
    assert p["path/clearance"].min() >= 0.02 and len(p["path/clearance_pair"]) == len(p["path/t"])
    assert p["trajectory/clearance"].min() >= 0.02 - 0.005
    res = CliRunner().invoke(cli, ["inspect", str(tmp_path / "p.h5")])
    assert "smallest clearance" in res.output


def test_a_plan_through_an_obstacle_is_exit_1_naming_the_link_and_the_obstacle(tmp_path):
    post = {"name": "post", "shape": "capsule", "start": [1.2, -1.5], "end": [1.2, -0.9], "radius": 0.1}
    code, text = invoke(tmp_path, _task([post]))
    assert code == 1 and "post" in text and "link" in text and "sample" in text
    assert not (tmp_path / "p.h5").exists()


def test_a_start_inside_an_obstacle_is_exit_1(tmp_path):
    code, text = invoke(tmp_path, _task([{"name": "ball", "shape": "sphere", "center": [0.3, 0.3], "radius": 0.1}]))
    assert code == 1 and "initial configuration penetrates ball with link1" in text


@pytest.mark.parametrize("obstacles,field", [
    ([{"name": "b", "shape": "sphere", "center": [0, 1], "radius": -1}], "environment.obstacles[0].radius"),
    ([{"name": "b", "shape": "sphere", "center": [0, 1]}], "environment.obstacles[0]"),
    ([{"name": "b", "shape": "box", "center": [0, 1, 0], "size": [1, 1]}], "environment.obstacles[0]"),
    ([{"name": "b", "shape": "cone", "center": [0, 1]}], "environment.obstacles[0].shape"),
    ([{"name": "b", "shape": "sphere", "center": [0, 1], "radius": 1}] * 2, "environment.obstacles"),
    ([{"name": "m", "shape": "mesh", "file": "nothere.stl"}], "environment.obstacles[0].file"),
])
def test_malformed_obstacles_are_exit_2_naming_the_field(tmp_path, obstacles, field):
    code, text = invoke(tmp_path, _task(obstacles))
    assert code == 2 and field in text, text


def test_self_collision_pairs_leave_out_adjacent_links_and_the_srdf_ones():
    robot = load_robot("panda")
    with_srdf = CollisionScene(robot, [], self_collision=True)
    names = with_srdf.names
    links = {n.rsplit("_", 1)[0] for n in names}
    assert "panda_link0" in links
    pairs = {tuple(sorted((names[i].rsplit("_", 1)[0], names[j].rsplit("_", 1)[0]))) for i, j in with_srdf.pairs}
    assert ("panda_link0", "panda_link1") not in pairs  # adjacent
    assert 0 < len(pairs) < len(links) * (len(links) - 1) // 2


def test_the_viewer_page_draws_the_obstacles(tmp_path):
    import base64
    import re

    code, text = invoke(tmp_path, _task([{"name": "ball", "shape": "sphere", "center": [-1.0, 1.5], "radius": 0.2}]))
    assert code == 0, text
    res = CliRunner().invoke(cli, ["view", str(tmp_path / "p.h5"), "-o", str(tmp_path / "p.html")])
    assert res.exit_code == 0, res.output
    blobs = [base64.b64decode(b) for b in re.findall(r"atob\('([^']+)'\)", (tmp_path / "p.html").read_text())]
    assert any(b"obstacle_ball" in b for b in blobs)


def _tangent(robot, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Unit self-motion direction at q: the null space of the tip's planar position Jacobian
    (central differences of Pinocchio's frame placement)."""
    J = np.column_stack([(robot.frame_placement(q + eps * e).translation[:2]
                          - robot.frame_placement(q - eps * e).translation[:2]) / (2 * eps) for e in np.eye(3)])
    return np.linalg.svd(J)[2][-1]


def test_a_planar_plan_goes_around_a_post_and_the_post_holds_its_optimum(tmp_path):
    # the unconstrained plan sweeps link 1 through this post (min clearance -0.15 m); on the
    # start's branch (`search: branch`: no global search, which would find a way around that
    # the post does not hold)
    post = {"name": "post", "shape": "sphere", "center": [-0.2, -0.4], "radius": 0.1}
    d = _task([post])
    d["redundancy"]["search"] = "branch"
    code, text = invoke(tmp_path, d)
    assert code == 0, text
    from planner.api import load_problem
    from planner.io.planfile import read_plan as read
    from planner.planning import planner_for

    p = read(tmp_path / "p.h5")
    assert p["path/clearance"].min() >= 0.02 - 1e-9
    assert p["trajectory/clearance"].min() >= 0.02 - 0.005  # the timed spline between samples
    assert p["path/task_error"].max() < 1e-9
    assert "post holds the optimum" in text and "compares it with the global branch search" in text
    # at the samples the obstacle holds, the criterion would fall only by moving towards it:
    # along the self-motion direction, dL and d(clearance) have the same sign (KKT, mu > 0)
    pr = load_problem(tmp_path / "t.yaml")
    form = planner_for(pr).formulation
    Q, scene = p["path/q"], pr.scene
    held = np.flatnonzero(p["path/held_by_obstacle"])
    assert held.size >= 3 and np.all(np.abs(p["path/clearance"][held] - 0.02) < 1e-3)
    h = 1e-5
    agree = 0
    for k in held:
        t = _tangent(pr.robot, Q[k])
        qa, qb = Q[k] + h * t, Q[k] - h * t
        dL = float(form.top_cost(qa, pr.params[k])) - float(form.top_cost(qb, pr.params[k]))
        dd = scene.clearance(np.array([qa, qb])).distance @ [1.0, -1.0]
        agree += dL * dd > 0
    assert agree >= 0.8 * held.size, (agree, held.size)


def test_the_patent_arm_beside_a_post_is_the_per_sample_constrained_optimum_where_the_post_holds_it(tmp_path):
    """problems/obstacles/case_3_1_post.yaml (60 samples): the obstacle-free optimum keeps link 1
    upright, into the post; the plan keeps the margin, and where the post holds it, its criterion
    is within 1 % of the per-sample optimum under every exact capsule row (Ipopt from the
    obstacle-free plan's configuration, inside the post)."""
    from planner.planning import plan, planner_for
    from planner.studies.e2e_references import ExactPolisher, PolishKey
    from planner.task.load import load_problem

    d = yaml.safe_load((PATENT.parent / "obstacles" / "case_3_1_post.yaml").read_text())
    d.pop("output")
    d["path"]["samples"] = 60
    code, text = invoke(tmp_path, d)
    assert code == 0, text
    from planner.io.planfile import read_plan as read

    p = read(tmp_path / "p.h5")
    assert any(n["kind"] == "obstacle_held" for n in p.notes)
    # keeping clear costs 6 %: the global search plans it too and finds the same plan to 0.1 %
    (detour,) = [n["data"] for n in p.notes if n["kind"] == "obstacle_detour"]
    assert 0.05 < detour["rise"] < 0.07 and abs(detour["global"] - detour["local"]) <= 1e-3 * detour["local"]
    assert p["path/clearance"].min() >= 0.02 - 1e-9 and p["path/task_error"].max() < 1e-9
    free = plan(load_problem(tmp_path / "t.yaml", overrides=lambda t: t.model_copy(update={"environment": None})))
    pr = load_problem(tmp_path / "t.yaml")
    assert pr.scene is not None and pr.scene.clearance(free.Q).distance.min() < 0  # it penetrates
    form = planner_for(pr).formulation
    polish = form.built(PolishKey(pr.margin), lambda: ExactPolisher.of(form))
    lbx, ubx = pr.robot.bounds.nlp_box()
    held = np.flatnonzero(p["path/held_by_obstacle"])
    assert held.size >= 10
    for k in held:
        sol = polish.solver(x0=free.Q[k], p=pr.params[k], lbx=lbx, ubx=ubx, lbg=polish.lbg, ubg=polish.ubg)
        assert polish.solver.stats()["success"]
        best = float(form.top_cost(np.array(sol["x"]).ravel(), pr.params[k]))
        got = float(form.top_cost(p["path/q"][k], pr.params[k]))
        assert best <= got <= 1.01 * best, (k, got, best)


def test_a_local_plan_that_follows_a_post_at_a_high_cost_gives_way_to_the_global_search():
    """Case 3.2 with its post, local search from the patent's start: the post holds link 1 along
    its branch and the summed criterion rises 21 % over the obstacle-free plan, so the global
    branch search plans the task too; its plan, more than 5 % cheaper in the same scales, is
    the plan (the one the task with `search: global` gets), and the note gives both sums."""
    from planner.diagnostics import NoteKind
    from planner.planning import plan, planner_for
    from planner.task.load import load_problem

    local = load_problem(PATENT.parent / "obstacles" / "case_3_2_post.yaml")
    r = plan(local)
    (note,) = r.notes_of(NoteKind.OBSTACLE_DETOUR)
    assert 0.15 < note.data["rise"] < 0.3 and note.data["taken"] == "global"
    assert r.notes_of(NoteKind.GLOBAL_SEARCH)
    assert r.times.compared > 0  # the local plan's time, not the start's or the branch's
    g = plan(load_problem(PATENT.parent / "obstacles" / "case_3_2_post_global.yaml"))
    assert not g.notes_of(NoteKind.OBSTACLE_DETOUR)
    np.testing.assert_allclose(r.Q, g.Q, atol=1e-9)
    form = planner_for(local).formulation
    assert note.data["global"] == pytest.approx(float(np.sum(form.top_costs(r.Q, local.params))), rel=1e-12)
    assert note.data["global"] < (1 - 0.05) * note.data["local"]
    assert r.clearance is not None and r.clearance.min() >= local.margin - 1e-9


def test_a_post_the_tip_circles_cannot_be_avoided_and_is_exit_1(tmp_path):
    # the tip's path winds around (0.7, 0.3): the chain from the fixed base must cross it
    code, text = invoke(tmp_path, _task([{"name": "post", "shape": "sphere", "center": [0.7, 0.3], "radius": 0.1}]))
    assert code == 1 and "no collision-free continuous branch" in text
    assert not (tmp_path / "p.h5").exists()


def test_the_figure_draws_a_planar_arms_obstacles_and_its_clearance(tmp_path):
    obstacles = [{"name": "ball", "shape": "sphere", "center": [-1.0, 1.5], "radius": 0.2},
                 {"name": "rod", "shape": "capsule", "start": [-1.5, -1.0], "end": [-1.0, -1.5], "radius": 0.05},
                 {"name": "crate", "shape": "box", "center": [-1.5, 0.0], "size": [0.2, 0.4, 0.2], "rpy": [0, 0, 90]}]
    code, text = invoke(tmp_path, _task(obstacles), "--plot", tmp_path / "p.png")
    assert code == 0, text
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planner.io.figures import draw_obstacles
    from planner.io.planfile import read_plan as read

    fig, ax = plt.subplots()
    assert draw_obstacles(ax, read(tmp_path / "p.h5"), plt) == 3
    crate = [p for p in ax.patches if p.get_label() == "obstacle crate"][0].get_xy()
    # rotated a quarter turn about z: 0.4 m along x, 0.2 m along y
    assert np.ptp(crate[:, 0]) == pytest.approx(0.4) and np.ptp(crate[:, 1]) == pytest.approx(0.2)
    plt.close(fig)
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_a_trajectory_that_cuts_into_the_margin_between_samples_is_planned_again_with_more_samples(tmp_path,
                                                                                                   monkeypatch):
    """The timed trajectory's clearance is checked too: where it passes more than 5 mm inside the
    margin, the path is planned again with twice the samples (a note says so); where it still
    does after two refinements, nothing is written and the command exits 1."""
    import planner.api as api
    from planner.diagnostics import NoteKind
    from planner.timing import trajectory_dip

    post = {"name": "post", "shape": "sphere", "center": [-0.2, -0.4], "radius": 0.1}
    task = tmp_path / "t.yaml"
    task.write_text(yaml.safe_dump(_task([post])))
    calls = []

    def first_dips(result, timed):  # the first trajectory "dips"; the refined one is measured
        calls.append(len(result.Q))
        return (0.001, 1.0) if len(calls) == 1 else trajectory_dip(result, timed)

    monkeypatch.setattr(api, "trajectory_dip", first_dips)
    out = api.run(task, output=tmp_path / "p.h5")
    assert calls[:2] == [60, 119] and len(out.result.Q) == 119
    (note,) = out.result.notes_of(NoteKind.REFINED)
    assert note.data["samples"] == 119 and note.data["clearance"] == 0.001
    assert out.timed.clearance.min() >= 0.02 - 0.005

    monkeypatch.setattr(api, "trajectory_dip", lambda result, timed: (0.001, 1.0))
    code, text = invoke(tmp_path, _task([post]), "--force")
    assert code == 1 and "between path samples" in text and "237 samples" in text


def test_a_planar_plan_goes_around_a_box(tmp_path):
    """Boxes and meshes: the rows are the spheres covering the link capsules against the shape."""
    crate = {"name": "crate", "shape": "box", "center": [-0.2, -0.4], "size": [0.2, 0.2, 0.2], "rpy": [0, 0, 20]}
    d = _task([crate])
    d["redundancy"]["search"] = "branch"  # the crate holds the start's branch (the global search goes around)
    code, text = invoke(tmp_path, d)
    assert code == 0, text
    from planner.io.planfile import read_plan as read

    p = read(tmp_path / "p.h5")
    assert p["path/clearance"].min() >= 0.02 - 1e-9
    assert p["trajectory/clearance"].min() >= 0.02 - 0.005
    assert "crate holds the optimum" in text


def test_a_path_through_an_obstacle_is_exit_1_saying_so(tmp_path):
    """The tip's own path passes inside the obstacle (its circle comes within 5 cm of the ball's
    centre): no configuration can keep the margin, and the message says that, not that no branch
    was found near the plan."""
    code, text = invoke(tmp_path, _task([{"name": "ball", "shape": "sphere", "center": [0.482, -0.196],
                                          "radius": 0.12}]))
    assert code == 1 and "the path itself passes" in text and "ball" in text
    assert not (tmp_path / "p.h5").exists()


def test_a_link_fixed_to_a_prescribed_frame_in_an_obstacle_fails_at_once(tmp_path):
    """The Panda's line with a post standing on it: the hand and fingers, fixed to the task frame
    whose whole pose the path prescribes, pass through the post. No configuration can help, and
    planning says so before it searches (it had searched branches and windows for minutes)."""
    import yaml
    from click.testing import CliRunner

    from cli.main import cli
    from tests.helpers import ROOT

    d = yaml.safe_load((ROOT / "problems" / "robots" / "panda_pose_line_post.yaml").read_text())
    d.pop("output")
    d["environment"]["obstacles"] = [{"name": "post", "shape": "cylinder", "start": [0.45, 0.0, 0.0],
                                      "end": [0.45, 0.0, 1.0], "radius": 0.03}]
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(d))
    res = CliRunner().invoke(cli, ["plan", str(tmp_path / "t.yaml"), "-o", str(tmp_path / "p.h5")])
    assert res.exit_code == 1, res.output
    assert "the path itself brings panda_" in res.output and "fixed to the task frame" in res.output
    assert "|post" not in res.output and "of post" in res.output and not (tmp_path / "p.h5").exists()
