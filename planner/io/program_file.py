"""Writing a program's plan file: the plan file's layout (`planner.io.hdf5`) for the whole job.

- `/path`: the runs' path samples one after the other (every dataset of a single plan's
  `/path`, concatenated); `t` is the path's own time, each run continuing where the one before
  it ended, and `s` that time scaled to [0, 1];
- `/trajectory`: the program's one trajectory, joint moves included;
- `/solver`: the runs' iterations and stage times summed, their worst errors, their fallback
  and switched samples (counted among the program's path samples);
- `/notes`: the runs' notes (samples counted the same way), the joint moves', the time law's;
- `/program`: one row per segment (generated approaches and retreats too): `name`, `kind`
  (path | approach | retreat | joint), `segment` (its position in the task file's program),
  `path_first` / `path_last` (-1 for a joint move), `trajectory_first` / `trajectory_last`.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from planner.diagnostics import PlanStatus
from planner.io.destination import check_destination, written
from planner.io.hdf5 import _ds, _write_path, _write_root, _write_solver, _write_trajectory
from planner.io.planfile import DIGEST_ATTR, content_digest
from planner.planning.program import ProgramPlan
from planner.timing import TimedTrajectory


def write_program(path: str | Path, planned: ProgramPlan, timed: TimedTrajectory | None, which: np.ndarray | None,
                  *, force: bool = False) -> Path:
    """Write the program's plan atomically (as `planner.io.hdf5.write_plan`); returns its path."""
    path = check_destination(path, kind="plan", force=force)
    first = planned.results[0]
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        _write_root(f, first, {})
        status = planned.status
        f.attrs["name"] = planned.program.name
        f.attrs["status"] = status.value
        notes = [*planned.notes, *(timed.notes if timed else [])]
        f.attrs["messages"] = np.array([n.text for n in notes] or [""], dtype=object)
        _write_runs(f, planned)
        _write_trajectory(f, first, timed)
        _write_solver_all(f, planned, status)
        records = [json.dumps(n.record(), allow_nan=False) for n in notes]
        d = f.create_dataset("notes", data=np.array(records, dtype=h5py.string_dtype()), shape=(len(records),))
        d.attrs["unit"] = "-"
        d.attrs["description"] = "one JSON object per note: kind, samples, data, text"
        _write_table(f, planned, which)
        f.attrs[DIGEST_ATTR] = content_digest(f)
    with written(path) as tmp, tmp.open("wb") as out:
        out.write(buffer.getbuffer())
    return path


def _write_runs(f: h5py.File, planned: ProgramPlan) -> None:
    scratch = []
    for result in planned.results:
        h = h5py.File(io.BytesIO(), "w")
        _write_path(h, result)
        scratch.append(h)
    g = f.create_group("path")
    _merge([h["path"] for h in scratch], g)
    t = _program_time([r.problem.samples.t for r in planned.results])
    for name, data, unit in (("t", t, "s"), ("s", (t - t[0]) / max(t[-1] - t[0], 1.0), "-")):
        del g[name]
        _ds(g, name, data, unit)
    for h in scratch:
        h.close()


def _merge(groups: list[h5py.Group], dst: h5py.Group) -> None:
    """Every dataset of `groups` (the same layout) concatenated along its first axis into `dst`."""
    for k, v in groups[0].attrs.items():
        dst.attrs[k] = v
    for key, obj in groups[0].items():
        if isinstance(obj, h5py.Group):
            _merge([g[key] for g in groups], dst.create_group(key))
            continue
        data = np.concatenate([g[key][()] for g in groups], axis=0)
        attrs = {k: v for k, v in obj.attrs.items() if k != "unit"}
        _ds(dst, key, data, str(obj.attrs.get("unit", "")), **attrs)


def _program_time(times: list[np.ndarray]) -> np.ndarray:
    """The runs' path times one after the other: each run begins one of its own steps after the
    one before it ends."""
    out = [times[0]]
    for t in times[1:]:
        step = t[1] - t[0] if len(t) > 1 else 1.0
        out.append(t - t[0] + out[-1][-1] + step)
    return np.concatenate(out)


def _write_solver_all(f: h5py.File, planned: ProgramPlan, status: PlanStatus) -> None:
    results = planned.results
    _write_solver(f, results[0])
    sg = f["solver"]
    sg.attrs["plan_status"] = status.value
    sg.attrs["iterations"] = sum(r.iterations for r in results)
    sg.attrs["worst_task_error"] = max(r.worst_task_error for r in results)
    sg.attrs["worst_residual"] = max(r.worst_residual for r in results)
    for k in results[0].times.as_dict():
        sg.attrs[f"time_{k}"] = sum(r.times.as_dict()[k] for r in results)
    offsets = planned.offsets
    for name, attr in (("fallback_samples", "fallback"), ("switched_samples", "switched")):
        data = np.concatenate([np.asarray(getattr(r, attr), dtype=np.int64) + off
                               for r, off in zip(results, offsets, strict=True)])
        del sg[name]
        _ds(sg, name, data, "-")


def _write_table(f: h5py.File, planned: ProgramPlan, which: np.ndarray | None) -> None:
    g = f.create_group("program")
    rows = planned.rows
    first: list[int] = []
    last: list[int] = []
    for i in range(len(rows)):
        at = np.flatnonzero(which == i) if which is not None else np.zeros(0, dtype=np.int64)
        first.append(int(at[0]) if at.size else -1)
        last.append(int(at[-1]) if at.size else -1)
    text = h5py.string_dtype()
    cols: dict[str, Any] = {
        "name": np.array([r.name for r in rows], dtype=text), "kind": np.array([r.kind for r in rows], dtype=text),
        "segment": np.array([r.index for r in rows], dtype=np.int64),
        "path_first": np.array([r.path_first for r in rows], dtype=np.int64),
        "path_last": np.array([r.path_last for r in rows], dtype=np.int64),
        "trajectory_first": np.array(first, dtype=np.int64), "trajectory_last": np.array(last, dtype=np.int64)}
    for name, data in cols.items():
        _ds(g, name, data, "-")
    g.attrs["description"] = ("one row per segment: name, kind (path | approach | retreat | joint), its position "
                              "in the task's program, first and last path sample (-1: a joint move), first and "
                              "last trajectory sample (-1: no trajectory)")
