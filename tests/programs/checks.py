"""What every program's plan must meet, measured on its plan file with independent means:
Pinocchio's kinematics and dynamics on the exported samples, closed forms of the segments'
lines, coal (through the task's collision scene) on the exported trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from planner.io.planfile import PlanFile, program_table
from planner.task.load import load_program
from planner.task.program import Program

TASK = 1e-9
VERIFY = 1e-3  # the time law's verification tolerance on its limits
BETWEEN = 5e-3  # m: the trajectory may pass this much inside the margin between samples


def line_targets(program: Program, plan: PlanFile) -> dict[str, tuple[np.ndarray, float]]:
    """Per Cartesian row: the closed-form positions of its samples and its blend radius (into the
    next row): a line's samples at s = j / (n - 1), an approach or retreat along -direction."""
    task = program.task
    out: dict[str, tuple[np.ndarray, float]] = {}
    for row in program_table(plan):
        if row["kind"] == "joint":
            continue
        seg = task.program[row["segment"]]
        p = seg.path
        start, end = (np.array(p.point), np.array(p.point)) if p.point is not None else \
            (np.array(p.line.start), np.array(p.line.end))
        d = _tool_axis(p, len(start))
        n = row["path_last"] - row["path_first"] + 1
        u = np.linspace(0, 1, n)[:, None]
        if row["kind"] == "path":
            out[row["name"]] = (start + u * (end - start), seg.blend)
        elif row["kind"] == "approach":
            far = start - seg.approach * d
            out[row["name"]] = (far + u * (start - far), 0.0)
        else:
            far = end - seg.retreat * d
            out[row["name"]] = (end + u * (far - end), 0.0)
    return out


def _tool_axis(p, size: int) -> np.ndarray:
    """The target direction of the task frame's z axis: `direction`, or R_d's z column from `rpy`."""
    if p.direction is not None:
        return np.array(p.direction)
    if p.rpy is not None:
        return pin.rpy.rpyToMatrix(*np.radians(p.rpy))[:, 2]
    return np.zeros(size)


def check_program_plan(task_file: Path, plan: PlanFile) -> dict[str, float]:
    """Assert the issue's conditions on a program's plan; returns the measured numbers."""
    program = load_program(task_file)
    robot = program.first.robot
    rows = program_table(plan)
    Qp, Q = plan["path/q"], plan["trajectory/q"]
    targets = line_targets(program, plan)
    worst = 0.0
    for k, row in enumerate(rows):
        if row["kind"] == "joint":
            continue
        want, rho = targets[row["name"]]
        prev = rows[k - 1] if k else None
        corner_in = (targets[prev["name"]][0][-1], targets[prev["name"]][1]) if prev and prev["kind"] == "path" \
            and targets[prev["name"]][1] > 0 else None
        for j, i in enumerate(range(row["path_first"], row["path_last"] + 1)):
            M = robot.frame_placement(Qp[i])
            got = M.translation[: len(want[j])]  # a planar task's x, y
            near = [(c, r) for c, r in ((want[-1], rho), corner_in or (None, 0.0)) if c is not None and r > 0
                    and np.linalg.norm(want[j] - c) < r]
            if near:  # inside a blend: within its radius of the corner
                assert np.linalg.norm(got - near[0][0]) <= near[0][1] + TASK, (row["name"], j)
            else:
                worst = max(worst, float(np.linalg.norm(got - want[j])))
            path = program.task.program[row["segment"]].path
            if path.direction is not None or path.rpy is not None:
                assert np.linalg.norm(M.rotation[:, 2] - _tool_axis(path, 3)) <= 1e-8 or near
    assert worst <= TASK, worst
    _check_joins(plan, rows)
    _check_limits(program, plan)
    clearance = _check_clearance(program, Q)
    return {"task_error": worst, "clearance": clearance}


def _check_joins(plan: PlanFile, rows: list[dict]) -> None:
    """Every row's trajectory ends at its last path sample (at rest) and the next row starts there."""
    Qp, Q, qd = plan["path/q"], plan["trajectory/q"], plan["trajectory/qd"]
    dt = np.diff(plan["trajectory/t"])
    steps = np.abs(np.diff(Q, axis=0)).max(axis=1)
    assert np.all(steps <= np.abs(qd).max() * dt * 1.01 + 1e-12)  # continuous: no jump between samples
    timed = [r for r in rows if r["trajectory_first"] >= 0]  # a point is where its neighbours meet
    for a, b in zip(timed[:-1], timed[1:], strict=True):
        assert b["trajectory_first"] == a["trajectory_last"] + 1
        if a["kind"] != "joint" and a["path_last"] >= 0:
            blended = b["kind"] == "path" and a["kind"] == "path" and b["path_first"] == a["path_last"]
            if not blended:
                assert np.abs(Q[a["trajectory_last"]] - Qp[a["path_last"]]).max() <= TASK
                assert np.abs(qd[a["trajectory_last"]]).max() <= 1e-9  # at rest at the join


def _check_limits(program: Program, plan: PlanFile) -> None:
    """Joint positions, velocities, accelerations and torques (Pinocchio's rnea plus the model's
    viscous friction, from the exported samples) within their limits."""
    pr = program.first
    robot = pr.robot
    d = plan.data
    Q, qd, qdd = d["trajectory/q"], d["trajectory/qd"], d["trajectory/qdd"]
    assert np.all(robot.lower - 1e-9 <= Q) and np.all(robot.upper + 1e-9 >= Q)
    assert np.all(np.abs(qd) <= d["trajectory/velocity_limit"] * (1 + VERIFY))
    assert np.all(np.abs(qdd) <= d["trajectory/acceleration_limit"] * (1 + VERIFY))
    model = robot.model
    data = model.createData()
    tau = np.array([pin.rnea(model, data, robot.pin_q(q), v, a) for q, v, a in zip(Q, qd, qdd, strict=True)])
    tau += robot.viscous_friction * qd
    limit = d["trajectory/torque_limit"]
    assert np.all(np.abs(tau) <= limit * (1 + VERIFY))


def _check_clearance(program: Program, Q: np.ndarray) -> float:
    scene = program.first.scene
    if scene is None:
        return float("inf")
    c = float(scene.clearance(Q, remembered=False).distance.min())
    assert c >= program.first.margin - BETWEEN, c
    return c


def tcp_speed(program: Program, plan: PlanFile) -> np.ndarray:
    """|v| of the task frame at every trajectory sample, Pinocchio's frame Jacobian times qd."""
    robot = program.first.robot
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(robot.frame)
    out = []
    for q, v in zip(plan["trajectory/q"], plan["trajectory/qd"], strict=True):
        J = pin.computeFrameJacobian(model, data, robot.pin_q(q), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        out.append(np.linalg.norm(J[:3, : len(v)] @ v))
    return np.array(out)
