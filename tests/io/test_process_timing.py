"""Process timing: TCP speed, angular speed and acceleration limits, a feed and a target
duration, each re-checked from the written plan file (the task frame's velocity and
acceleration recomputed with Pinocchio from the file's q, qd, qdd)."""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.io.planfile import read_plan
from planner.task.load import load_problem
from tests.helpers import ROOT

ROBOTS = ROOT / "problems" / "robots"
TASKS = {"panda": ROBOTS / "panda_pose_line_gravity.yaml", "xarm7": ROBOTS / "xarm7_circle_gravity.yaml"}


def _plan(tmp_path, robot: str, path: dict | None = None, **timing) -> tuple[int, str, dict]:
    d = yaml.safe_load(TASKS[robot].read_text())
    d.pop("output")
    d["path"]["samples"] = 100
    d["path"].update(path or {})
    d["path"] = {k: v for k, v in d["path"].items() if v is not None}
    d["timing"] = {**copy.deepcopy(d["timing"]), **timing}
    task = tmp_path / f"{robot}.yaml"
    task.write_text(yaml.safe_dump(d))
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(tmp_path / f"{robot}.h5")])
    return res.exit_code, res.output, d


def _frame_motion(tmp_path, robot: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t, and the task frame's speed, angular speed and acceleration norms, from the plan file."""
    plan = read_plan(tmp_path / f"{robot}.h5")
    pr = load_problem(tmp_path / f"{robot}.yaml")
    model, data, fid = pr.robot.model, pr.robot.model.createData(), pr.robot.frame_id()
    q, qd, qdd = plan["trajectory/q"], plan["trajectory/qd"], plan["trajectory/qdd"]
    v, w, a = [], [], []
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for k in range(len(q)):
        pin.forwardKinematics(model, data, pr.robot.pin_q(q[k]), qd[k], qdd[k])
        twist = pin.getFrameVelocity(model, data, fid, world)
        v.append(np.linalg.norm(twist.linear))
        w.append(np.linalg.norm(twist.angular))
        a.append(np.linalg.norm(pin.getFrameClassicalAcceleration(model, data, fid, world).linear))
    return plan["trajectory/t"], np.array(v), np.array(w), np.array(a)


@pytest.mark.parametrize("robot", ["panda", "xarm7"])
def test_tcp_speed_and_acceleration_limits_hold_on_the_written_trajectory(tmp_path, robot):
    code, out, _ = _plan(tmp_path, robot, tcp_speed=0.15, tcp_acceleration=0.8)
    assert code == 0, out
    t, v, _, a = _frame_motion(tmp_path, robot)
    assert v.max() <= 0.15 * 1.005 and a.max() <= 0.8 * 1.005
    assert v.max() >= 0.15 * 0.99  # the speed limit binds: the law is time-optimal under it
    np.testing.assert_allclose(read_plan(tmp_path / f"{robot}.h5")["trajectory/tcp_speed"], v, atol=1e-9)


def test_an_angular_speed_limit_holds(tmp_path):
    """The Panda's line with only the tool axis prescribed (r = 2): the gravity optimum turns the
    tool about its axis, and the angular speed limit (deg/s, the file's unit) binds."""
    axis_only = {"orientation": "axis", "direction": [0, 0, -1], "rpy": None}
    code, out, _ = _plan(tmp_path, "panda", axis_only, tcp_angular_speed=5.0)
    assert code == 0, out
    _, _, w, _ = _frame_motion(tmp_path, "panda")
    assert np.radians(5.0) * 0.99 <= w.max() <= np.radians(5.0) * 1.005


@pytest.mark.parametrize("robot", ["panda", "xarm7"])
def test_the_feed_is_held_wherever_no_other_limit_binds(tmp_path, robot):
    feed = 0.05
    code, out, _ = _plan(tmp_path, robot, feed=feed)
    assert code == 0, out
    t, v, _, _ = _frame_motion(tmp_path, robot)
    plan = read_plan(tmp_path / f"{robot}.h5")
    (note,) = [n for n in plan.notes if n["kind"] == "feed_slowed"]
    slow = v < feed * 0.99
    named = np.zeros(len(t), bool)
    for (start, end), limit in note["data"]["stretches"]:
        named |= (t >= start - 1e-9) & (t <= end + 1e-9)
        assert limit in ("velocity", "acceleration", "torque")
    assert not (slow & ~named).any()  # slower than the feed only where the note says a limit binds
    assert np.abs(v[~slow] - feed).max() <= 0.01 * feed and v.max() <= feed * 1.005
    assert note["data"]["held"] > 0.9


def test_a_target_duration_is_met_on_the_same_path(tmp_path):
    code, out, _ = _plan(tmp_path, "panda")
    assert code == 0, out
    fast = read_plan(tmp_path / "panda.h5")
    code, out, _ = _plan(tmp_path, "panda", duration=3.0)
    assert code == 0, out
    slow = read_plan(tmp_path / "panda.h5")
    assert abs(slow["trajectory/t"][-1] - 3.0) <= 1e-3
    np.testing.assert_allclose(slow["path/q"], fast["path/q"], atol=1e-12)  # the plan itself is unchanged
    assert [n["kind"] for n in slow.notes if n["kind"] == "duration"] == ["duration"]
    use = {k: slow.group_attrs["trajectory"][f"usage_{k}"] for k in ("velocity", "acceleration", "torque")}
    assert max(use.values()) <= 1.0 + 1e-3


@pytest.mark.parametrize("timing, code, words", [
    ({"tcp_speed": 0}, 2, "timing.tcp_speed"),
    ({"tcp_speed": -1}, 2, "timing.tcp_speed"),
    ({"tcp_acceleration": 0}, 2, "timing.tcp_acceleration"),
    ({"feed": -0.1}, 2, "timing.feed"),
    ({"feed": 0.2, "tcp_speed": 0.1}, 2, "timing.feed"),
    ({"feed": 0.1, "duration": 5}, 2, "timing.duration"),
    ({"duration": 0.1}, 1, "timing.duration"),
    ({"method": "path", "feed": 0.1}, 2, "timing.feed"),
], ids=["zero speed", "negative speed", "zero acceleration", "negative feed", "feed above the speed limit",
        "feed and duration", "duration too short", "feed without toppra"])
def test_bad_process_timing_names_the_field(tmp_path, timing, code, words):
    got, out, _ = _plan(tmp_path, "panda", **timing)
    assert got == code and words in out, out
    assert "Traceback" not in out


@pytest.mark.parametrize("robot", ["panda", "xarm7"])
def test_a_jerk_limited_law_keeps_the_path_and_every_limit(tmp_path, robot):
    """timing.jerk_limit: from the written trajectory, the jerk by finite differences of qdd is
    within 1.05 x the limit, the law starts and ends at rest with zero acceleration, the joints
    stay on the planned path (each sample projected on the path's spline), and the joint limits
    hold; the jerk-limited law is slower than the time-optimal one."""
    from planner.numerics.spline import natural_cubic_spline

    code, out, _ = _plan(tmp_path, robot)
    assert code == 0, out
    optimal = read_plan(tmp_path / f"{robot}.h5")["trajectory/t"][-1]
    jerk_limit = 40.0
    code, out, _ = _plan(tmp_path, robot, jerk_limit=[jerk_limit] * 7)
    assert code == 0, out
    plan = read_plan(tmp_path / f"{robot}.h5")
    t, q, qd, qdd = (plan[f"trajectory/{k}"] for k in ("t", "q", "qd", "qdd"))
    fd = np.diff(qdd, axis=0) / np.diff(t)[:, None]
    assert np.abs(fd).max() <= 1.05 * jerk_limit
    assert np.abs(plan["trajectory/jerk"]).max() <= (1 + 1e-3) * jerk_limit
    assert np.abs(qdd[[0, -1]]).max() < 1e-3 and np.abs(qd[[0, -1]]).max() < 1e-9
    assert t[-1] > optimal
    path = natural_cubic_spline(plan["path/s"], plan["path/q"])
    grid = np.linspace(plan["path/s"][0], plan["path/s"][-1], 4001)
    P, x, last = path(grid), np.zeros(len(q)), 0  # nearest grid point, moving forward along s (closed paths)
    for k in range(len(q)):
        ahead = slice(max(last - 5, 0), min(last + 400, len(grid)))
        last = ahead.start + int(np.argmin(((P[ahead] - q[k]) ** 2).sum(axis=1)))
        x[k] = grid[last]
    for _ in range(30):  # Newton's projection of every sample on the path: min_s |q(s) - q_k|^2
        e, d1, d2 = path(x) - q, path(x, 1), path(x, 2)
        x = np.clip(x - (e * d1).sum(axis=1) / ((d1 * d1).sum(axis=1) + (e * d2).sum(axis=1)), grid[0], grid[-1])
    assert np.linalg.norm(path(x) - q, axis=1).max() <= 1e-6
    lim = {k: plan[f"trajectory/{k}_limit"] for k in ("velocity", "acceleration")}
    assert (np.abs(qd) / lim["velocity"]).max() <= 1 + 1e-3 and (np.abs(qdd) / lim["acceleration"]).max() <= 1 + 1e-3
    header = (tmp_path / "x.csv")
    assert CliRunner().invoke(cli, ["export", str(tmp_path / f"{robot}.h5"), "-o", str(header)]).exit_code == 0
    assert header.read_text().splitlines()[0].endswith(",".join(f"jerk.{j}" for j in plan.attrs["joint_names"]))


def test_a_jerk_limit_of_the_wrong_length_names_the_field(tmp_path):
    code, out, _ = _plan(tmp_path, "panda", jerk_limit=[40.0] * 6)
    assert code == 2 and "timing.jerk_limit" in out, out
