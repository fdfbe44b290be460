"""Timing and the HDF5 plan file (issue 5): limits re-checked from the file itself."""

from __future__ import annotations

import h5py
import numpy as np
import pinocchio as pin
import pytest

from planner.api import run
from planner.errors import TimingError
from planner.io.hdf5 import write_plan
from planner.io.planfile import read_plan
from planner.model.sources import load_robot
from planner.planning import plan
from planner.timing import time_plan
from tests.helpers import PATENT, ROOT, planar_task, problem_from

RTOL = 1e-3


def _recheck(path, robot, payload=0.0):
    """Recompute tau with Pinocchio from the file's q, qd, qdd (+ friction): max use ratios."""
    p = read_plan(path)
    q, qd, qdd, tau = (p[f"trajectory/{k}"] for k in ("q", "qd", "qdd", "tau"))
    t = p["trajectory/t"]
    assert np.all(np.diff(t) > 0)
    model = robot.model.copy()
    if payload:
        f = model.frames[robot.frame_id()]
        model.appendBodyToJoint(f.parentJoint, pin.Inertia(payload, np.zeros(3), np.zeros((3, 3))), f.placement)
    data = model.createData()
    tau_ref = np.array([pin.rnea(model, data, robot.pin_q(a), b, c) + robot.viscous_friction * b
                        for a, b, c in zip(q, qd, qdd, strict=True)])
    np.testing.assert_allclose(tau, tau_ref, atol=1e-8 * max(1.0, np.abs(tau_ref).max()))
    # qd is the derivative of q (central differences on the exported samples)
    dt = np.diff(t)
    fd = (q[2:] - q[:-2]) / (t[2:] - t[:-2])[:, None]
    assert np.abs(fd - qd[1:-1]).max() <= 0.05 * max(np.abs(qd).max(), 1e-9) + 2 * dt.max() * np.abs(qdd).max()
    lim = {k: p[f"trajectory/{k}_limit"] for k in ("velocity", "acceleration", "torque")}
    return {
        "velocity": np.max(np.abs(qd) / lim["velocity"]),
        "acceleration": np.max(np.abs(qdd) / lim["acceleration"]),
        "torque": np.max(np.abs(tau_ref) / lim["torque"]),
    }


@pytest.mark.parametrize("task", [PATENT / "case_3_2_gravity.yaml",
                                  ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"])
def test_exported_trajectory_respects_limits_and_is_time_optimal(tmp_path, task):
    out = run(task, output=tmp_path / "plan.h5")
    use = _recheck(out.output, out.result.problem.robot)
    assert max(use.values()) <= 1 + RTOL, use
    assert max(use.values()) >= 0.99, use  # some limit is active: time-optimal, not merely feasible


def test_friction_is_in_the_verified_torque(tmp_path):
    out = run(PATENT / "case_3_2_gravity.yaml", output=tmp_path / "p.h5")
    p = read_plan(out.output)
    qd = p["trajectory/qd"]
    assert np.abs(30 * qd).max() > 10  # friction matters on this arm: tens of N m


def test_torque_limit_too_small_for_gravity(tmp_path):
    d = planar_task(
        path={"coordinates": ["x", "y"], "time": [0, 2], "samples": 40,
              "line": {"start": [2.0, 0.5], "end": [2.0, -0.5]}},
        timing={"velocity_limit": [2, 2, 2], "acceleration_limit": [10, 10, 10], "torque_limit": [50, 50, 50]},
    )
    r = plan(problem_from(d))
    with pytest.raises(TimingError) as e:
        time_plan(r)
    assert e.value.sample is not None and e.value.joint in ("q1", "q2", "q3")
    assert "gravity" in str(e.value)


def test_round_trip_and_plain_h5py(tmp_path):
    out = run(PATENT / "case_3_2_gravity.yaml", output=tmp_path / "p.h5", samples=60)
    p = read_plan(out.output)
    r = out.result
    np.testing.assert_array_equal(p["path/q"], r.Q)
    np.testing.assert_array_equal(p["path/t"], r.problem.samples.t)
    np.testing.assert_array_equal(p["trajectory/q"], out.timed.q)
    with h5py.File(out.output, "r") as f:
        assert f.attrs["format"] == "redplan-plan" and f.attrs["format_version"] == 1
        for k in ("redplan_version", "created", "robot", "frame", "joint_names", "joint_coordinates",
                  "task", "robot_sha256", "status"):
            assert k in f.attrs
        for name, unit in [("path/s", "-"), ("path/t", "s"), ("path/q", "rad"), ("path/theta", "rad"),
                           ("trajectory/t", "s"), ("trajectory/qd", "rad/s"), ("trajectory/tau", "N m")]:
            assert f[name].attrs["unit"] == unit
        for name in ("path/y_desired", "path/y", "path/task_error", "path/phi", "path/sample_class",
                     "trajectory/qdd", "solver"):
            assert name in f
        assert f["path/y"].shape == (60, 2) and f["path/phi"].shape[0] == 60
        assert "gravity" in f["path/criteria"] and "impact" in f["path/criteria"]
        assert f["path/criteria/impact"].attrs["unit"] == "N s"
        assert "status" in f["solver"].attrs and "time_solve" in f["solver"].attrs


def test_failed_run_leaves_earlier_file_untouched(tmp_path):
    good = tmp_path / "p.h5"
    run(PATENT / "case_3_3_inertia.yaml", output=good, samples=40)
    before = good.read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_text((PATENT / "case_3_3_inertia.yaml").read_text().replace(
        "torque_limit: [600, 600, 600]", "torque_limit: [1, 1, 1]"))
    with pytest.raises(TimingError):
        run(bad, output=good, samples=40)
    assert good.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir() if x.name.startswith(".")] == []


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    from planner.io import hdf5 as export

    out = run(PATENT / "case_3_3_inertia.yaml", output=tmp_path / "a.h5", samples=30)

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(export, "link_points", boom)
    with pytest.raises(KeyboardInterrupt):
        write_plan(tmp_path / "b.h5", out.result, out.timed)
    assert not (tmp_path / "b.h5").exists()
    assert [x.name for x in tmp_path.iterdir()] == ["a.h5"]


def test_path_timing_keeps_time_law_and_reports_violations(tmp_path):
    task = (PATENT / "case_3_3_inertia.yaml").read_text().replace("method: toppra", "method: path").replace(
        "velocity_limit: [2, 2, 2]", "velocity_limit: [0.1, 0.1, 0.1]")
    f = tmp_path / "t.yaml"
    f.write_text(task)
    out = run(f, output=tmp_path / "p.h5", samples=50)
    tm = out.timed
    assert tm.method == "path" and tm.duration == pytest.approx(4 * np.pi)
    from planner.diagnostics import NoteKind

    (note,) = [n for n in tm.notes if n.kind is NoteKind.TIMING_LIMITS and n.data["limit"] == "velocity"]
    assert note.data["ratio"] > 1


@pytest.mark.parametrize("task", [PATENT / "case_3_2_gravity.yaml",
                                  ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"])
def test_figure_for_planar_and_spatial(tmp_path, task):
    out = run(task, output=tmp_path / "p.h5", plot=tmp_path / "p.png", samples=40)
    assert out.figure.exists() and out.figure.stat().st_size > 20_000
    assert out.figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_panda_payload_enters_the_torques(tmp_path):
    task = (ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml").read_text().replace(
        "  method: toppra", "  method: toppra\n  payload: 2.0")
    f = tmp_path / "t.yaml"
    f.write_text(task)
    out = run(f, output=tmp_path / "p.h5", samples=40)
    use = _recheck(out.output, load_robot("panda"), payload=2.0)
    assert max(use.values()) <= 1 + RTOL


def test_toppra_needs_acceleration_limits_the_urdf_lacks(tmp_path):
    task = (ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml").read_text().replace(
        "  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]\n", "")
    f = tmp_path / "t.yaml"
    f.write_text(task)
    from planner.errors import InputError

    with pytest.raises(InputError) as e:
        run(f, output=tmp_path / "p.h5", samples=20)
    assert e.value.field == "timing.acceleration_limit"
    assert not (tmp_path / "p.h5").exists()


def test_urdf_limits_are_the_defaults(tmp_path):
    out = run(ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", output=tmp_path / "p.h5", samples=30)
    lim = out.timed.limits
    np.testing.assert_allclose(lim.velocity, load_robot("panda").velocity_limit)
    np.testing.assert_allclose(lim.torque, [87, 87, 87, 87, 12, 12, 12])


def test_the_timed_trajectory_never_passes_a_joint_limit():
    """Talos's left arm: a joint limit holds the optimum over the path's end, and the cubic
    spline through those samples overshoots the limit between them by about 1e-4 rad. The
    written trajectory holds the joint at its limit there (and says so)."""
    from planner.api import plan_and_time
    from planner.diagnostics import NoteKind
    from planner.task.load import load_problem
    from tests.helpers import ROOT

    pr = load_problem(ROOT / "problems" / "robots" / "talos_manipulability.yaml")
    _, tm = plan_and_time(pr)
    assert pr.robot.bounds.contains(tm.q, 0.0).all()
    (note,) = [n for n in tm.notes if n.kind is NoteKind.HELD_AT_LIMIT]
    assert 1e-6 < note.data["largest"] < 1e-3 and note.data["joints"] == ["arm_left_2_joint"]
    i = pr.robot.joint_index("arm_left_2_joint")
    at = np.isclose(tm.q[:, i], pr.robot.upper[i], atol=1e-12) | np.isclose(tm.q[:, i], pr.robot.lower[i], atol=1e-12)
    assert (at & (tm.qd[:, i] == 0.0) & (tm.qdd[:, i] == 0.0)).sum() >= note.data["samples"]


@pytest.mark.parametrize("samples", [5000, 20000])
def test_case_3_2_is_timed_at_any_sample_count(tmp_path, samples):
    """The gravity plan of case 3.2 has corners where the arm leaves and rejoins th3 = 90 deg. A
    corner inside one interval of TOPP-RA's grid breaks its constant path acceleration: the
    verified trajectory used 3-21x its acceleration limit, and scaling the limits down ended in
    an uncontrollable instance at 20,000 samples. The grid is refined where the trajectory breaks
    a limit, and the law keeps the task's limits (checked again from the written file)."""
    from click.testing import CliRunner

    from cli.main import cli

    out = tmp_path / "p.h5"
    res = CliRunner().invoke(cli, ["plan", str(PATENT / "case_3_2_gravity.yaml"), "-o", str(out),
                                    "--samples", str(samples)])
    assert res.exit_code == 0, res.output
    assert "refined there" in res.output and "tightened limits" not in res.output
    use = _recheck(out, load_robot("planar3r"))
    assert max(use.values()) <= 1 + RTOL
    assert read_plan(out)["trajectory/t"][-1] < 5.0  # the time-optimal law (7.0 s with scaled limits)


def test_refined_grid_adds_the_samples_where_a_limit_broke():
    from planner.timing import refined_grid

    grid = np.linspace(0.0, 1.0, 11)
    s = np.linspace(0.0, 1.0, 101)
    sd = np.ones(11)  # t = s
    finer = refined_grid(grid, sd, s, np.array([0.55]), cap=1000)
    added = np.setdiff1d(finer, grid)
    np.testing.assert_allclose(added, s[41:70][~np.isin(s[41:70], grid)])  # intervals 4, 5, 6
    assert refined_grid(grid, sd, s, np.array([0.55]), cap=20) is None  # over the cap
    fine = np.union1d(grid, s)
    assert len(refined_grid(fine, np.ones(len(fine)), s, np.array([0.555]), cap=1000)) == len(fine) + 3


def test_case_3_2_at_5000_samples_is_timed():
    """TOPP-RA's sets came out empty on the default grid of 1,500 points by rounding (not on 1,499
    or 1,501): the grid of one point more is tried before the law is declared infeasible."""
    from planner.api import plan_and_time
    from planner.task.load import load_problem
    from tests.helpers import PATENT

    pr = load_problem(PATENT / "case_3_2_gravity.yaml", samples=5000)
    r, tm = plan_and_time(pr)
    assert tm is not None and tm.duration > 0 and max(tm.usage.values()) <= 1 + 1e-3
