"""Programs: a task's `program:` planned as one plan (issue: every Cartesian segment exact
outside its blends, blends within their radius, joins without jumps, the trajectory within its
limits and clear of the obstacles; a joint move around an obstacle its straight line cuts)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.errors import InputError
from planner.io.planfile import program_table, read_plan
from planner.planning.joint_move import densified, plan_joint_move
from planner.task.load import load_program
from planner.task.schema import parse_task
from tests.programs.checks import check_program_plan, tcp_speed

ROOT = Path(__file__).resolve().parents[2]
PROGRAMS = ROOT / "problems" / "programs"

PLANAR = {
    "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
    "initial": "optimal",
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"velocity_limit": [2, 2, 2], "acceleration_limit": [10, 10, 10], "torque_limit": [600, 600, 600]},
}


def _line(start, end, samples=40, time=(0, 2)):
    return {"coordinates": ["x", "y"], "time": list(time), "samples": samples, "line": {"start": start, "end": end}}


def _plan(tmp_path: Path, task: dict, name: str = "task") -> tuple[Path, Path]:
    f = tmp_path / f"{name}.yaml"
    f.write_text(yaml.safe_dump(task))
    out = tmp_path / f"{name}.h5"
    res = CliRunner().invoke(cli, ["plan", str(f), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return f, out


# ---- the task file ------------------------------------------------------------------------------------
@pytest.mark.parametrize(("program", "field", "words"), [
    ([{"name": "a", "move": "joint", "to": [0, 0, 0]}], "program", "Cartesian segment"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6]), "to": "optimal"}], "program[0]", "takes no to"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "a", "move": "joint", "to": [0, 0, 0]}],
     "program", "distinct"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6]), "blend": 0.1}], "program[0].blend", "next"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "b", "path": _line([1.2, 0.5], [1.8, 0.5])}],
     "program[1].path", "meet"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "m", "move": "joint"}], "program[1].to",
     "next"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6]), "approach": 0.1}], "program[0]", "tool axis"),
    ([{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "m", "move": "joint", "to": [0, 0]}],
     "program[1].to", "expected 3 angles"),
    ([{"name": "a", "path": {**_line([1.2, 0.6], [1.8, 0.6]), "line": {"start": [1.2]}}}],
     "program[0].path.line", ""),
])
def test_a_bad_program_names_its_field(program, field, words):
    with pytest.raises(InputError) as err:
        load = parse_task({**PLANAR, "program": program})
        from planner.task.program import build_program

        build_program(load)
    assert (err.value.field or "").startswith(field), err.value
    assert words in str(err.value)


def test_path_and_program_exclude_each_other():
    with pytest.raises(InputError, match="not both"):
        parse_task({**PLANAR, "path": _line([1.2, 0.6], [1.8, 0.6]),
                    "program": [{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}]})


def test_the_cli_refuses_a_bad_program_with_exit_2(tmp_path):
    f = tmp_path / "t.yaml"
    f.write_text(yaml.safe_dump({**PLANAR, "program": [{"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6]),
                                                        "blend": 0.1}]}))
    res = CliRunner().invoke(cli, ["plan", str(f), "-o", str(tmp_path / "o.h5")])
    assert res.exit_code == 2 and "program[0].blend" in res.output
    assert not (tmp_path / "o.h5").exists()


# ---- a program of one segment is the single path ----------------------------------------------------
def test_one_segment_program_is_the_single_path_bit_for_bit(tmp_path):
    path = _line([1.2, 0.6], [1.8, -0.6], samples=60, time=(0, 4))
    _, single = _plan(tmp_path, {**PLANAR, "path": path}, "single")
    _, prog = _plan(tmp_path, {**PLANAR, "program": [{"name": "only", "path": path}]}, "program")
    a, b = read_plan(single), read_plan(prog)
    for key in ("path/q", "path/t", "trajectory/t", "trajectory/q", "trajectory/qd", "trajectory/tau"):
        assert np.array_equal(a[key], b[key]), key
    assert program_table(b) == [{"name": "only", "kind": "path", "segment": 0, "path_first": 0, "path_last": 59,
                                 "trajectory_first": 0, "trajectory_last": len(b["trajectory/t"]) - 1}]


# ---- blends -----------------------------------------------------------------------------------------
def test_a_blend_is_tangent_within_its_radius_and_the_path_exact_outside():
    rho = 0.1
    task = parse_task({**PLANAR, "program": [
        {"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6], samples=61), "blend": rho},
        {"name": "b", "path": _line([1.8, 0.6], [1.8, -0.6], samples=121)}]})
    from planner.task.program import build_program

    run = build_program(task).runs[0]
    s = run.problem.samples
    corner = np.array([1.8, 0.6])
    a, b = run.pieces
    assert (a.first, a.last, b.first, b.last) == (0, 60, 60, 180)
    zone = np.arange(a.blend_first, a.blend_last + 1)
    outside = np.setdiff1d(np.arange(s.N), zone)
    # outside: the lines' own samples, in closed form
    exact = np.vstack([np.column_stack([np.linspace(1.2, 1.8, 61), np.full(61, 0.6)]),
                       np.column_stack([np.full(120, 1.8), np.linspace(0.6, -0.6, 121)[1:]])])
    assert np.abs(s.positions[outside] - exact[outside]).max() <= 1e-12
    assert np.all(np.linalg.norm(exact[zone] - corner, axis=1) < rho)  # exactly the samples within rho
    assert np.all(np.linalg.norm(s.positions[zone] - corner, axis=1) <= rho + 1e-12)
    # tangent: the direction of travel turns gradually through the blend (no corner left)
    steps = np.diff(s.positions[zone[0] - 1: zone[-1] + 2], axis=0)
    turn = np.degrees(np.arccos(np.clip(np.sum(steps[1:] * steps[:-1], axis=1)
                                        / np.linalg.norm(steps[1:], axis=1) / np.linalg.norm(steps[:-1], axis=1),
                                        -1, 1)))
    assert turn.max() < 30 and turn.sum() == pytest.approx(90, abs=5)


def test_a_blend_larger_than_its_segment_is_refused():
    task = parse_task({**PLANAR, "program": [
        {"name": "a", "path": _line([1.2, 0.6], [1.3, 0.6]), "blend": 0.2},
        {"name": "b", "path": _line([1.3, 0.6], [1.3, -0.6])}]})
    from planner.task.program import build_program

    with pytest.raises(InputError, match="larger than"):
        build_program(task)


# ---- a joint move around an obstacle ------------------------------------------------------------------
AROUND = {**PLANAR, "environment": {"margin": 0.02, "obstacles": [
    {"name": "post", "shape": "sphere", "center": [1.55, 0.0], "radius": 0.12}]},
    "program": [{"name": "upper", "path": _line([1.3, 0.6], [1.6, 0.6])},
                {"name": "over", "move": "joint", "to": "optimal"},
                {"name": "lower", "path": _line([1.6, -0.6], [1.3, -0.6])}]}


def test_a_joint_move_goes_around_the_obstacle_its_straight_line_cuts(tmp_path):
    f, out = _plan(tmp_path, AROUND)
    plan = read_plan(out)
    program = load_program(f)
    scene = program.first.scene
    row = next(r for r in program_table(plan) if r["name"] == "over")
    Q = plan["trajectory/q"]
    q_a, q_b = Q[row["trajectory_first"]], Q[row["trajectory_last"]]
    straight = densified(np.vstack([q_a, q_b]), 0.005)
    assert scene.clearance(straight, remembered=False).distance.min() < 0  # the straight line penetrates
    moved = Q[row["trajectory_first"]: row["trajectory_last"] + 1]
    assert scene.clearance(moved, remembered=False).distance.min() >= 0.02 - 5e-3
    notes = [n for n in plan.notes if n["kind"] == "joint_move"]
    assert notes and notes[0]["data"]["how"] == "planned"
    check_program_plan(f, plan)


def test_a_clear_straight_line_is_taken_as_it_is():
    program = load_program_from({**AROUND, "environment": {"margin": 0.02, "obstacles": [
        {"name": "far", "shape": "sphere", "center": [-1.5, -1.5], "radius": 0.1}]}})
    pr = program.first
    q_a, q_b = np.array([0.5, 0.2, -0.3]), np.array([-0.4, -0.1, 0.2])
    move = plan_joint_move("m", pr.robot, pr.scene, pr.margin, q_a, q_b, 1.0)
    assert move.how == "straight"
    assert np.allclose(move.Q[0], q_a) and np.allclose(move.Q[-1], q_b)
    assert np.abs(np.diff(move.Q, axis=0)).max() <= 0.01 + 1e-12


def load_program_from(task: dict):
    from planner.task.program import build_program

    return build_program(parse_task(task))


def test_a_move_ompl_cannot_solve_is_exit_1_naming_it(tmp_path):
    walled = copy.deepcopy(AROUND)
    walled["program"][1]["time_budget"] = 1e-4  # far too short for RRT-Connect's first tree
    f = tmp_path / "walled.yaml"
    f.write_text(yaml.safe_dump(walled))
    res = CliRunner().invoke(cli, ["plan", str(f), "-o", str(tmp_path / "w.h5")])
    assert res.exit_code == 1, res.output
    assert "over" in res.output
    assert not (tmp_path / "w.h5").exists()


# ---- the problems -----------------------------------------------------------------------------------------
def _planned_problem(tmp_path_factory, stem: str):
    """The plan file of `problems/programs/<stem>.yaml`, planned by `redplan plan`."""
    out = tmp_path_factory.mktemp(stem) / f"{stem}.h5"
    res = CliRunner().invoke(cli, ["plan", str(PROGRAMS / f"{stem}.yaml"), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return read_plan(out)


@pytest.fixture(scope="module")
def glue(tmp_path_factory):
    return _planned_problem(tmp_path_factory, "panda_glue_bead")


@pytest.mark.robots
def test_the_glue_bead_meets_the_program_conditions(glue):
    check_program_plan(PROGRAMS / "panda_glue_bead.yaml", glue)
    program = load_program(PROGRAMS / "panda_glue_bead.yaml")
    speed = tcp_speed(program, glue)
    rows = program_table(glue)
    for r in rows:
        seg = program.task.program[r["segment"]]
        v = speed[r["trajectory_first"]: r["trajectory_last"] + 1]
        assert v.max() <= seg.speed * (1 + 1e-3), r["name"]
    # the blended corners are passed without stopping
    for corner in (rows[1], rows[2]):
        assert np.linalg.norm(glue["trajectory/qd"][corner["trajectory_last"]]) > 1e-3


@pytest.fixture(scope="module")
def weld(tmp_path_factory):
    return _planned_problem(tmp_path_factory, "panda_weld_job")


@pytest.mark.robots
def test_the_weld_job_meets_the_program_conditions(weld):
    check_program_plan(PROGRAMS / "panda_weld_job.yaml", weld)
    kinds = [r["kind"] for r in program_table(weld)]
    assert kinds.count("joint") == 4 and kinds.count("approach") == 3 and kinds.count("retreat") == 3


@pytest.mark.robots
def test_the_weld_jobs_move_past_the_post_goes_around_it(weld):
    program = load_program(PROGRAMS / "panda_weld_job.yaml")
    scene = program.first.scene
    row = next(r for r in program_table(weld) if r["name"] == "to_seam2")
    Q = weld["trajectory/q"]
    straight = densified(np.vstack([Q[row["trajectory_first"]], Q[row["trajectory_last"]]]), 0.005)
    cut = scene.clearance(straight, remembered=False)
    assert cut.distance.min() < 0
    moved = Q[row["trajectory_first"]: row["trajectory_last"] + 1]
    assert scene.clearance(moved, remembered=False).distance.min() >= program.first.margin - 5e-3


@pytest.mark.robots
def test_a_programs_exports_carry_its_segments(weld, tmp_path):
    res = CliRunner().invoke(cli, ["export", str(weld.path), "-o", str(tmp_path / "w.csv")])
    assert res.exit_code == 0, res.output
    lines = (tmp_path / "w.csv").read_text().splitlines()
    assert lines[0].endswith(",segment")
    names = [line.rsplit(",", 1)[1] for line in lines[1:]]
    assert names[0] == "to_seam1" and names[-1] == "home"
    assert [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n] == [r["name"] for r in program_table(weld)]
    res = CliRunner().invoke(cli, ["inspect", str(weld.path)])
    assert res.exit_code == 0 and "seam2.approach (approach)" in res.output
    res = CliRunner().invoke(cli, ["export", str(weld.path), "-o", str(tmp_path / "bag"), "--format", "ros2-bag"])
    assert res.exit_code == 0, res.output
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "bag") as r:
        assert "/program/segment" in {c.topic for c in r.connections}


# ---- a program's plan file, damaged ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def around_plan(tmp_path_factory):
    _, out = _plan(tmp_path_factory.mktemp("around"), AROUND)
    return out


def _edit(src: Path, dst: Path, edit) -> Path:
    import h5py

    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


@pytest.mark.parametrize(("edit", "words"), [
    (lambda f: f["program/trajectory_last"].__setitem__(0, 10**7), "program/trajectory_first"),
    (lambda f: f["program/path_first"].__setitem__(2, 0), "not in order"),
    (lambda f: f.__delitem__("program/kind"), "lacks kind"),
    (lambda f: f["program/name"].__setitem__(0, "renamed"), "content_sha256"),
], ids=["range beyond the trajectory", "rows out of order", "a column missing", "a name edited"])
def test_a_damaged_program_table_is_exit_2_naming_it(around_plan, tmp_path, edit, words):
    p = _edit(around_plan, tmp_path / "p.h5", edit)
    res = CliRunner().invoke(cli, ["export", str(p), "-o", str(tmp_path / "out.csv")])
    assert res.exit_code == 2 and words in res.output, res.output
    assert "Traceback" not in res.output and not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize(("criterion", "moved"), [("gravity", True), ("posture", False)])
def test_a_run_after_a_joint_move_starts_on_the_turns_nearest_the_move(criterion, moved):
    from planner.planning import plan
    from planner.planning.program import on_nearest_turns

    program = load_program_from({**AROUND, "redundancy": {"tasks": [{"criterion": criterion}]}})
    result = plan(program.runs[1].problem)
    near = result.Q[0] + np.array([2 * np.pi, -4 * np.pi, 0.1])
    out = on_nearest_turns(result, near)
    if moved:  # whole turns on the first two joints, none on the third (0.1 rad is not a turn)
        assert np.allclose(out.Q - result.Q, [2 * np.pi, -4 * np.pi, 0.0], atol=1e-12)
        top = result.problem.levels[0].first
        assert np.allclose(top.values(out.Q), top.values(result.Q), rtol=1e-12)
    else:  # a criterion of the angles themselves: the plan stays as it is
        assert out is result


@pytest.mark.robots
def test_pick_and_place_reaches_its_points_at_rest(tmp_path):
    task = PROGRAMS / "panda_pick_place.yaml"
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(tmp_path / "pp.h5")])
    assert res.exit_code == 0, res.output
    plan = read_plan(tmp_path / "pp.h5")
    check_program_plan(task, plan)
    rows = {r["name"]: r for r in program_table(plan)}
    for point in ("pick", "place"):
        assert rows[point]["path_first"] == rows[point]["path_last"] == rows[f"{point}.approach"]["path_last"]
        k = rows[f"{point}.approach"]["trajectory_last"]
        assert np.abs(plan["trajectory/qd"][k]).max() <= 1e-9


def test_a_programs_page_draws_each_segment_in_its_colour(around_plan, tmp_path):
    res = CliRunner().invoke(cli, ["view", str(around_plan), "-o", str(tmp_path / "p.html")])
    assert res.exit_code == 0, res.output
    import base64
    import re

    page = (tmp_path / "p.html").read_text()
    commands = b"".join(base64.b64decode(m) for m in re.findall(r"atob\('([A-Za-z0-9+/=]+)'\)", page))
    for name in (b"path/00_upper", b"path/01_over", b"path/02_lower"):
        assert name in commands


def test_a_joint_move_to_angles_starts_the_next_run_there():
    to = [60.0, 0.0, -60.0]  # absolute link angles: the tip at (2, 0)
    program = load_program_from({**PLANAR, "program": [
        {"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "m", "move": "joint", "to": to},
        {"name": "b", "path": _line([2.0, 0.0], [1.8, -0.3])}]})
    move = next(p for p in program.parts if not hasattr(p, "pieces"))
    second = program.runs[1].problem
    assert np.allclose(move.to, second.q_start) and np.allclose(second.robot.theta(second.q_start), np.radians(to))
    with pytest.raises(InputError) as err:  # angles off the next segment's first point
        load_program_from({**PLANAR, "program": [
            {"name": "a", "path": _line([1.2, 0.6], [1.8, 0.6])}, {"name": "m", "move": "joint", "to": to},
            {"name": "b", "path": _line([1.9, 0.0], [1.8, -0.3])}]})
    assert err.value.field == "program[1].to"
