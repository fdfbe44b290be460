"""Execution exports of a plan file: a registry of formats.

- `csv`: header `t,q.<joint>...,qd.<joint>...,qdd.<joint>...,tau.<joint>...`, then
  `tcp_speed` and, for a jerk-limited law, `jerk.<joint>...`
  (model joint names), then for a program `segment` (the segment's name), one row per
  `/trajectory` sample, SI units;
- `json`: the same samples plus the plan's metadata (robot, frame, joint names,
  the limits used, status, the source task; a program's table as `program`);
- `ros2-bag`: a ROS 2 bag folder, MCAP storage, written with `rosbags`:
  `/joint_trajectory` (trajectory_msgs/msg/JointTrajectory, one message, header
  stamp 0 — "start on receipt" for a ros2_control trajectory controller — one point
  per sample, time_from_start from 0) and `/joint_states` (sensor_msgs/msg/JointState,
  one message per sample, header stamps t0 + t with t0 the plan's creation time); a
  program's bag also has `/program/segment` (std_msgs/msg/String, the segment's name at
  the time it begins) and the program table as the bag's custom data `redplan.program`.

Every export is written under a temporary name next to its destination and
renamed when complete. An existing destination is replaced only when it is an
earlier redplan export of the same format (or with `force`); never a device, a
folder that is not a bag, or a file of another kind.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import OutputError, UnknownNameError, shown
from planner.io.destination import check_destination, process_alive, written
from planner.io.planfile import PlanFile, program_table, read_plan, redplan_version, segment_names

EXPORT_FORMAT = "redplan-export"  # the JSON export's and the bag's marker
BAG_MARKER = ".redplan-export"  # a file inside an exported bag folder


@dataclass(frozen=True)
class Exporter:
    name: str
    suffix: str  # the destination suffix that selects this format ("" for a folder)
    write: Callable[[PlanFile, Path], None]  # writes the export to a new path
    is_export: Callable[[Path], bool]  # an existing destination is an earlier export of this format


EXPORTERS: dict[str, Exporter] = {}


def register_exporter(exporter: Exporter) -> None:
    EXPORTERS[exporter.name] = exporter


OPTIONAL_COLUMNS = ("tcp_speed",)  # after the joints' columns, where the plan has them


def trajectory_columns(plan: PlanFile) -> tuple[list[str], np.ndarray]:
    """The CSV header and the samples of the plan's timed trajectory: K x (1 + 4 n), then the
    task frame's speed `tcp_speed` where the plan has it."""
    names = list(plan.attrs["joint_names"])
    d = plan.data
    header = ["t"] + [f"{k}.{j}" for k in ("q", "qd", "qdd", "tau") for j in names]
    t = d["trajectory/t"]
    if not len(t):
        raise OutputError(f"{shown(str(plan.path))} has no timed trajectory (timing.method: none); nothing to "
                          "export", field="PLAN")
    extra = [k for k in OPTIONAL_COLUMNS if f"trajectory/{k}" in d]
    jerk = [f"jerk.{j}" for j in names] if "trajectory/jerk" in d else []
    return header + extra + jerk, np.column_stack([t, d["trajectory/q"], d["trajectory/qd"], d["trajectory/qdd"],
                                                   d["trajectory/tau"], *(d[f"trajectory/{k}"] for k in extra),
                                                   *([d["trajectory/jerk"]] if jerk else [])])


# ---- CSV ---------------------------------------------------------------------------------
def _write_csv(plan: PlanFile, out: Path) -> None:
    header, rows = trajectory_columns(plan)
    names = segment_names(plan)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header + (["segment"] if names is not None else []))
    if names is None:
        w.writerows([[repr(float(x)) for x in row] for row in rows])
    else:
        w.writerows([[repr(float(x)) for x in row] + [name] for row, name in zip(rows, names, strict=True)])
    out.write_text(buf.getvalue())


def _is_csv_export(path: Path) -> bool:
    """An earlier CSV export: its header is t, then q., qd., qdd. and tau. of the same joints,
    and its first row as many numbers (a user's file whose header merely starts alike is not)."""
    try:
        with path.open() as f:
            header, row = f.readline().strip().split(","), f.readline().strip().split(",")
    except (OSError, UnicodeDecodeError):
        return False
    if header[-1] == "segment":  # a program's
        header, row = header[:-1], row[:-1]
    jerk = [h for h in header if h.startswith("jerk.")]
    extra = [h for h in OPTIONAL_COLUMNS if h in header]
    n, rest = divmod(len(header) - 1 - len(extra) - len(jerk), 4)
    if header[0] != "t" or n < 1 or rest or len(row) != len(header) or len(jerk) not in (0, n):
        return False
    joints = [h[2:] for h in header[1 : 1 + n]]
    expected = (["t"] + [f"{p}.{j}" for p in ("q", "qd", "qdd", "tau") for j in joints] + extra
                + [f"jerk.{j}" for j in joints if jerk])
    try:
        [float(x) for x in row]
    except ValueError:
        return False
    return header == expected


# ---- JSON --------------------------------------------------------------------------------
def _metadata(plan: PlanFile) -> dict[str, Any]:
    a, ta = plan.attrs, plan.group_attrs.get("trajectory", {})
    d = plan.data
    limits = {k: d[f"trajectory/{k}_limit"].tolist() for k in ("velocity", "acceleration", "torque")
              if f"trajectory/{k}_limit" in d}
    return {"format": EXPORT_FORMAT, "format_version": 1, "redplan_version": redplan_version(),
            "plan": str(plan.path), "name": a.get("name"), "robot": a["robot"], "frame": a["frame"],
            "joint_names": list(a["joint_names"]), "joint_coordinates": a["joint_coordinates"],
            "status": a["status"], "timing": ta.get("method"), "duration": ta.get("duration"),
            "limits": {k: [None if not np.isfinite(v) else v for v in vals] for k, vals in limits.items()},
            "frame_limits": {k[:-6]: v for k, v in ta.items()
                             if k.endswith("_limit") and k.startswith(("tcp_", "feed"))},
            "units": {"t": "s", "q": "rad|m", "qd": "rad/s|m/s", "qdd": "rad/s^2|m/s^2", "tau": "N m|N",
                      "tcp_speed": "m/s", "jerk": "rad/s^3|m/s^3"},
            "task": a.get("task", ""), **({"program": program_table(plan)} if "program/name" in d else {})}


def _write_json(plan: PlanFile, out: Path) -> None:
    header, rows = trajectory_columns(plan)
    n = len(plan.attrs["joint_names"])
    doc = {**_metadata(plan), "trajectory": {
        "t": rows[:, 0].tolist(), "q": rows[:, 1 : 1 + n].tolist(), "qd": rows[:, 1 + n : 1 + 2 * n].tolist(),
        "qdd": rows[:, 1 + 2 * n : 1 + 3 * n].tolist(), "tau": rows[:, 1 + 3 * n : 1 + 4 * n].tolist(),
        **{k: rows[:, 1 + 4 * n + i].tolist() for i, k in enumerate(header[1 + 4 * n:]) if k in OPTIONAL_COLUMNS},
        **({"jerk": rows[:, -n:].tolist()} if header[-1].startswith("jerk.") else {}),
        **({"segment": names.tolist()} if (names := segment_names(plan)) is not None else {})}}
    out.write_text(json.dumps(doc))


def _is_json_export(path: Path) -> bool:
    try:
        with path.open() as f:
            head = f.read(64)
    except (OSError, UnicodeDecodeError):
        return False
    return f'"format": "{EXPORT_FORMAT}"' in head


# ---- ROS 2 bag ---------------------------------------------------------------------------
def _write_bag(plan: PlanFile, out: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    header, rows = trajectory_columns(plan)
    names = list(plan.attrs["joint_names"])
    n = len(names)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    created = _dt.datetime.fromisoformat(str(plan.attrs["created"]))
    t0 = int(created.timestamp()) * 10**9

    def stamp(t: float) -> Any:
        ns = t0 + int(round(t * 1e9))
        return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def duration(t: float) -> Any:
        ns = int(round(t * 1e9))
        return T["builtin_interfaces/msg/Duration"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header_at(t: float) -> Any:
        return T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="")

    first = float(rows[0][0]) if len(rows) else 0.0
    points = [T["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=r[1 : 1 + n], velocities=r[1 + n : 1 + 2 * n], accelerations=r[1 + 2 * n : 1 + 3 * n],
        effort=r[1 + 3 * n :], time_from_start=duration(float(r[0]) - first)) for r in rows]
    # stamp 0: a trajectory controller starts it on receipt (a stamp in the past reads as "started late")
    now = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    traj = T["trajectory_msgs/msg/JointTrajectory"](header=now, joint_names=names, points=points)
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_traj = w.add_connection("/joint_trajectory", traj.__msgtype__, typestore=ts)
        w.write(c_traj, t0, ts.serialize_cdr(traj, traj.__msgtype__))
        c_js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for r in rows:
            t = float(r[0])
            msg = T["sensor_msgs/msg/JointState"](header=header_at(t), name=names, position=r[1 : 1 + n],
                                                   velocity=r[1 + n : 1 + 2 * n], effort=r[1 + 3 * n :])
            w.write(c_js, t0 + int(round(t * 1e9)), ts.serialize_cdr(msg, msg.__msgtype__))
        if "program/name" in plan.data:
            _write_segments(w, ts, plan, t0)
    (out / BAG_MARKER).write_text(json.dumps({"format": EXPORT_FORMAT, "plan": str(plan.path)}))


def _write_segments(w: Any, ts: Any, plan: PlanFile, t0: int) -> None:
    """A program's segments: `/program/segment` at each segment's first sample, and the table."""
    table = program_table(plan)
    w.set_custom_data("redplan.program", json.dumps(table))
    c_seg = w.add_connection("/program/segment", "std_msgs/msg/String", typestore=ts)
    t = plan.data["trajectory/t"]
    for row in table:
        if row["trajectory_first"] >= 0:
            msg = ts.types["std_msgs/msg/String"](data=row["name"])
            w.write(c_seg, t0 + int(round(float(t[row["trajectory_first"]]) * 1e9)),
                    ts.serialize_cdr(msg, msg.__msgtype__))


def _is_bag_export(path: Path) -> bool:
    return path.is_dir() and (path / BAG_MARKER).is_file()


register_exporter(Exporter("csv", ".csv", _write_csv, _is_csv_export))
register_exporter(Exporter("json", ".json", _write_json, _is_json_export))
register_exporter(Exporter("ros2-bag", "", _write_bag, _is_bag_export))


def format_for(out: Path, fmt: str | None) -> Exporter:
    """The exporter named `fmt`, or the one the destination's suffix selects."""
    if fmt is not None:
        if fmt not in EXPORTERS:
            raise UnknownNameError("export format", fmt, list(EXPORTERS), field="--format")
        return EXPORTERS[fmt]
    by_suffix = {e.suffix: e for e in EXPORTERS.values() if e.suffix}
    if out.suffix.lower() in by_suffix:
        return by_suffix[out.suffix.lower()]
    raise OutputError(f"cannot tell the format of {shown(str(out))} from its suffix; give --format "
                      f"({', '.join(EXPORTERS)})", field="--format")


def export_plan(plan_path: str | Path, out: str | Path, *, format: str | None = None, force: bool = False) -> Path:
    """Export the plan file at `plan_path` to `out`; returns `out`."""
    out = Path(out)
    exporter = format_for(out, format)
    plan = read_plan(plan_path)
    if exporter.suffix:
        check_destination(out, kind="file", protect=[Path(plan_path)], field="--output")
        if out.exists() and not force and not exporter.is_export(out):
            raise OutputError(f"{shown(str(out))} exists and is not an earlier {exporter.name} export; it is not "
                              "replaced (delete it, choose another name, or pass --force)", field="--output")
        with written(out, "--output") as tmp:
            exporter.write(plan, tmp)
        return out
    return _export_folder(exporter, plan, out, force)


def _export_folder(exporter: Exporter, plan: PlanFile, out: Path, force: bool) -> Path:
    replaceable = out.is_dir() and (exporter.is_export(out) or (force and not any(out.iterdir())))
    if (out.exists() or out.is_symlink()) and not replaceable:
        raise OutputError(f"{shown(str(out))} exists and is not an earlier {exporter.name} export; it is not "
                          "replaced", field="--output")
    if not out.exists():
        check_destination(out, kind="file", field="--output")  # system paths, writable parent
    remove_stale_work(out)
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", dir=out.parent))
    except OSError as exc:
        raise OutputError(f"cannot write to {shown(str(out.parent))}: {exc.strerror}", field="--output") from None
    try:
        exporter.write(plan, work / "bag")
        _swap_in(work / "bag", out)
    except OSError as exc:  # a full disk, a file size limit: the earlier export stays
        raise OutputError(f"cannot write {shown(str(out))}: {exc.strerror or exc}", field="--output") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def _swap_in(new: Path, out: Path) -> None:
    """Put the finished folder `new` at `out`, the earlier export there removed after the swap."""
    if not out.exists():
        new.rename(out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.old.", dir=out.parent))
    out.rename(old / "bag")
    new.rename(out)
    shutil.rmtree(old)


def remove_stale_work(out: Path) -> list[Path]:
    """The hidden work folders of earlier exports to `out` whose process is gone (killed with
    SIGKILL, say): removed, so that they do not pile up next to the destination."""
    removed = []
    for d in out.parent.glob(f".{out.name}.*"):
        pid = d.name[len(out.name) + 2:].split(".", 1)[0]
        if not d.is_dir() or d.is_symlink() or not pid.isdigit() or process_alive(int(pid)):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed
