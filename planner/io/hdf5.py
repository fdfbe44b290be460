"""Writing the HDF5 plan file (a contract; read back by `planner.io.planfile`).

Writing goes to a temporary file in the destination folder, renamed over the
destination only when complete (`planner.io.destination`): a failed or
interrupted run never leaves a half-written plan and never destroys the
previous one.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from planner.diagnostics import PlanResult
from planner.io.destination import check_destination, written
from planner.io.planfile import DIGEST_ATTR, FORMAT, FORMAT_VERSION, content_digest, redplan_version
from planner.io.report import evaluate_catalogue, link_points, task_values
from planner.model.robots import Robot
from planner.solve.constraints import ToleranceBounds
from planner.timing import TimedTrajectory


def _ds(group: h5py.Group, name: str, data: Any, unit: str, **attrs: Any) -> None:
    """A dataset with its unit; numeric ones carry HDF5's Fletcher-32 checksum, which h5py
    verifies on every read (a flipped byte is a read error, not a wrong number)."""
    arr = np.asarray(data)
    checked = arr.dtype.kind in "biuf" and arr.size > 0
    d = group.create_dataset(name, data=data, fletcher32=checked)
    d.attrs["unit"] = unit
    for k, v in attrs.items():
        d.attrs[k] = v


def write_plan(path: str | Path, result: PlanResult, timed: TimedTrajectory | None,
               extra_attrs: dict[str, Any] | None = None, *, force: bool = False) -> Path:
    """Write the plan atomically; returns the final path. `extra_attrs` go on the root.
    An existing file at `path` must be a plan unless `force` (`planner.io.destination`)."""
    path = check_destination(path, kind="plan", force=force)
    # built in memory, then written in one go: a full disk or a file size limit is one clean
    # OSError on a plain write, never a half-written HDF5 file
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        _write_root(f, result, extra_attrs or {})
        _write_path(f, result)
        _write_trajectory(f, result, timed)
        _write_solver(f, result)
        _write_notes(f, result, timed)
        f.attrs[DIGEST_ATTR] = content_digest(f)
    with written(path) as tmp, tmp.open("wb") as out:
        out.write(buffer.getbuffer())
    return path


def _write_root(f: h5py.File, result: PlanResult, extra_attrs: dict[str, Any]) -> None:
    pr = result.problem
    robot = pr.robot
    a = f.attrs
    a["format"] = FORMAT
    a["format_version"] = FORMAT_VERSION
    a["redplan_version"] = redplan_version()
    a["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    a["name"] = pr.name
    a["robot"] = robot.name
    a["frame"] = robot.frame
    a["joint_names"] = np.array(robot.joint_names, dtype=object)
    a["joint_coordinates"] = robot.coordinates
    a["task"] = pr.text
    a["robot_sha256"] = robot.sha256 or ""
    a["robot_file"] = str(robot.source.resolve()) if robot.source is not None else ""
    a["task_dir"] = str(pr.base_dir.resolve())  # where the task's relative files resolve
    a["status"] = result.status.value
    a["messages"] = np.array(result.messages or [""], dtype=object)
    for k, v in extra_attrs.items():
        a[k] = v


def _write_path(f: h5py.File, result: PlanResult) -> None:
    pr = result.problem
    robot = pr.robot
    Q = result.Q
    y, y_d = task_values(pr, Q)
    crit = evaluate_catalogue(pr, Q)
    units = _joint_units(robot)
    g = f.create_group("path")
    if result.clearance is not None and result.clearance_pair is not None:
        _ds(g, "clearance", result.clearance, "m", description="smallest distance over the checked pairs, "
            "measured on the collision geometry")
        _ds(g, "clearance_pair", np.array(result.clearance_pair, dtype=h5py.string_dtype()), "-")
        held = np.zeros(len(Q), dtype=bool)
        held[result.held_by_obstacle] = True
        _ds(g, "held_by_obstacle", held, "-", description="a clearance constraint holds the optimum "
            "(the obstacle is clearance_pair's second name)")
    _write_tolerance(g, result)
    if result.cyclic_error is not None:  # a closed path, model coordinates
        g.attrs["cyclic_error"] = result.cyclic_error
    _ds(g, "s", pr.samples.s, "-")
    _ds(g, "t", pr.samples.t, "s")
    _ds(g, "q", Q, "rad", joint_units=units)
    _ds(g, "theta", result.theta, "rad", joint_units=units)
    rows = "orientation rows: log3(R_d(s_0)^T R) for full, perpendicular axis components for axis"
    _ds(g, "y_desired", y_d, "SI", labels=pr.taskspace.spec.labels, units=pr.taskspace.spec.units,
        description=rows)
    _ds(g, "y", y, "SI", labels=pr.taskspace.spec.labels, units=pr.taskspace.spec.units, description=rows)
    _ds(g, "task_error", result.task_error, "m|rad")
    top = pr.levels[0]
    phi = np.hstack([result.tracking_error, result.residual])
    labels = [f"{t.bound.name}-target" for t in top.directs] + [
        f"stationarity{i + 1}" for i in range(result.residual.shape[1])]
    _ds(g, "phi", phi.reshape(len(Q), -1), "criterion units", labels=labels,
        description="top level: tracked h - h_d, then Z^T dL/dtheta (Z orthonormal null-space basis)")
    _ds(g, "phi_relative", result.residual_rel, "-")
    _ds(g, "sample_class", np.array(result.sample_class, dtype=h5py.string_dtype()), "-")
    _ds(g, "active_limits", result.active_limits.astype(np.int8), "-")
    _ds(g, "link_points", link_points(pr, Q), "m", description="joint origins and task frame, world")
    cg = g.create_group("criteria")
    for name, series in crit.items():
        _ds(cg, name, series.values, series.unit, sense=series.sense)


def _write_tolerance(g: h5py.Group, result: PlanResult) -> None:
    """/path/deviation, /path/tolerance_active and the region in /path's attributes."""
    pr = result.problem
    region = pr.taskspace.spec.tolerance
    if region is None or pr.taskspace.region is None:
        return
    s = pr.samples
    dev = pr.taskspace.deviation(result.Q, s.positions, s.rotations, s.directions)
    units = ["rad" if c in ("about_axis", "cone") else "m" for c in region.components]
    _ds(g, "deviation", dev, "SI", labels=region.components, units=units,
        description="each tolerated component's deviation from the target (position offsets in the "
        f"{region.frame}'s axes, the ball's radius, the twist about the task axis, the cone's swing angle)")
    bounds = ToleranceBounds(pr)
    _ds(g, "tolerance_active", np.array(bounds.held(result.Q), dtype=h5py.string_dtype()), "-",
        description="the region's bounds active at each sample, joined by |")
    g.attrs["tolerance_frame"] = region.frame
    g.attrs["tolerance_components"] = region.components
    lower, upper = region.limits()
    g.attrs["tolerance_lower"] = lower
    g.attrs["tolerance_upper"] = upper


def _write_trajectory(f: h5py.File, result: PlanResult, tr: TimedTrajectory | None) -> None:
    robot = result.problem.robot
    units = _joint_units(robot)
    tg = f.create_group("trajectory")
    n = robot.n
    empty = np.zeros((0, n))
    _ds(tg, "t", tr.t if tr else np.zeros(0), "s")
    _ds(tg, "q", tr.q if tr else empty, "rad", joint_units=units)
    _ds(tg, "qd", tr.qd if tr else empty, "rad/s")
    _ds(tg, "qdd", tr.qdd if tr else empty, "rad/s^2")
    _ds(tg, "tau", tr.tau if tr else empty, "N m")
    scene = result.problem.scene
    if scene is not None and tr is not None:
        clearance = tr.clearance if tr.clearance is not None else scene.clearance(tr.q).distance
        _ds(tg, "clearance", clearance, "m")
    if tr is not None and tr.tcp_speed is not None:
        _ds(tg, "tcp_speed", tr.tcp_speed, "m/s")
    if tr is not None and tr.jerk is not None and tr.limits.jerk is not None:
        _ds(tg, "jerk", tr.jerk, "rad/s^3")
        _ds(tg, "jerk_limit", tr.limits.jerk, "rad/s^3")
    tg.attrs["method"] = tr.method if tr else "none"
    tg.attrs["duration"] = tr.duration if tr else 0.0
    if tr:
        for kind, value in tr.limits.frame:
            tg.attrs[f"{kind}_limit"] = value
        for k, v in tr.usage.items():
            tg.attrs[f"usage_{k}"] = v
        _ds(tg, "velocity_limit", tr.limits.velocity, "rad/s")
        _ds(tg, "acceleration_limit", tr.limits.acceleration, "rad/s^2")
        _ds(tg, "torque_limit", tr.limits.torque, "N m")
        _ds(tg, "grid_s", tr.grid_s, "-")
        _ds(tg, "grid_sd", tr.grid_sd, "1/s")
        tg.attrs["messages"] = np.array(tr.messages or [""], dtype=object)


def _write_solver(f: h5py.File, result: PlanResult) -> None:
    sg = f.create_group("solver")
    sg.attrs["status"] = result.solver_status
    sg.attrs["plan_status"] = result.status.value
    sg.attrs["iterations"] = result.iterations
    sg.attrs["form"] = result.form
    sg.attrs["method"] = result.method
    for k, v in result.times.as_dict().items():
        sg.attrs[f"time_{k}"] = v
    sg.attrs["worst_task_error"] = result.worst_task_error
    sg.attrs["worst_residual"] = result.worst_residual
    _ds(sg, "fallback_samples", np.array(result.fallback, dtype=np.int64), "-")
    _ds(sg, "switched_samples", np.array(result.switched, dtype=np.int64), "-")
    _ds(sg, "level_integrals", np.asarray(result.level_integrals, dtype=float), "-")


def _write_notes(f: h5py.File, result: PlanResult, timed: TimedTrajectory | None) -> None:
    """`/notes`: one JSON object per note, the plan's then the time law's (kind, samples, data,
    text; `planner.diagnostics.NOTE_DATA` names each kind's data)."""
    notes = [*result.notes, *(timed.notes if timed else [])]
    records = [json.dumps(n.record(), allow_nan=False) for n in notes]
    d = f.create_dataset("notes", data=np.array(records, dtype=h5py.string_dtype()), shape=(len(records),))
    d.attrs["unit"] = "-"
    d.attrs["description"] = "one JSON object per note: kind, samples, data, text"


def _joint_units(robot: Robot) -> list[str]:
    return ["m" if j.kind == "prismatic" else "rad" for j in robot.joints]
