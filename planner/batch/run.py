"""Batch comparison of criteria (`redplan batch`).

Every task is planned as written and once per listed criterion (the criterion
replacing the task's top-priority additional tasks); every plan is scored on
every listed criterion (integral over the path time and maximum) plus its
execution metrics. Jobs run in a local process pool or on a Dask cluster and
give identical summaries either way: each job's row is computed by the job
itself and stored inside its plan file, so

- a job's output is complete exactly when its plan file exists (atomic write),
- a rerun skips every job whose file carries the same content hash (task text,
  criterion, parameters, redplan version and a digest of its source), and
  rebuilds the summary from the stored rows,
- an interrupted or partly failed batch loses no finished result.

Wall-clock times vary run to run, so they go to `timings.csv`, not to the
summaries.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import hashlib
import io
import json
import logging
import os
import re
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from planner import tolerances
from planner.api import load_problem, plan_and_time
from planner.batch.folder import check_batch_folder, folder_lock
from planner.criteria import CATALOGUE, make_criterion
from planner.errors import (
    InputError,
    MissingExtraError,
    NotApplicableError,
    PlannerError,
    UnknownNameError,
    shown,
)
from planner.io.destination import check_destination, replace_text, written
from planner.io.exporters import EXPORTERS, export_plan
from planner.io.hdf5 import write_plan
from planner.io.planfile import redplan_version
from planner.task.schema import TaskEntry, read_task_text
from planner.task.yamlsafe import load_yaml

log = logging.getLogger(__name__)

AS_WRITTEN = "as_written"
SUMMARY_FIELDS = ["job", "task", "criterion", "status", "error", "samples", "duration_s", "peak_torque_ratio",
                  "worst_task_error", "worst_residual", "fallback_samples", "solver_iterations"]
FLOAT_FMT = "{:.9g}"


@dataclass(frozen=True)
class Job:
    task: str  # path of the task file
    criterion: str | None  # None: the task as written
    params: dict[str, Any]
    output: str
    scored: tuple[str, ...]
    score_params: dict[str, dict[str, Any]]
    key: str  # content hash
    label: str = ""  # the task's distinct name in this batch (default: the file's stem)
    export: str | None = None  # an export format written next to the plan (planner.io.exporters)

    @property
    def name(self) -> str:
        return Path(self.output).stem


@dataclass
class BatchReport:
    rows: list[dict[str, Any]]
    planned: int = 0
    skipped: int = 0
    failed: int = 0
    not_applicable: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)


def expand_tasks(paths: Iterable[str | Path]) -> list[Path]:
    """The task files of `paths` (files, and the YAML files of folders), each once: the same file
    given twice, or by two paths, is planned once."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(p.glob("*.yaml")) + sorted(p.glob("*.yml")))
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{str(p)!r} is neither a task file nor a folder", field="TASK")
    if not out:
        raise InputError("no task files given", field="TASK")
    unique: dict[Path, Path] = {}
    for p in out:
        unique.setdefault(p.resolve(), p)
    return list(unique.values())


def _version() -> str:
    """The redplan version and a digest of the library's source: a plan made by other code is
    planned again, whatever the version number says."""
    return f"{redplan_version()}+{source_digest()}"


@functools.cache
def source_digest() -> str:
    """sha256 (first 16 hex digits) of every module of the installed `planner` package."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def make_jobs(tasks: Sequence[Path], criteria: Sequence[str], out_dir: Path,
              criteria_params: dict[str, dict[str, Any]] | None = None) -> list[Job]:
    """One job per task as written plus one per (task, criterion)."""
    criteria_params = criteria_params or {}
    for c in criteria:
        if c not in CATALOGUE:
            raise UnknownNameError("criterion", c, list(CATALOGUE), field="--criteria")
    scored = tuple(criteria) if criteria else tuple(CATALOGUE)
    score_params = {c: dict(criteria_params.get(c, {})) for c in scored}
    jobs = []
    for t, label in zip(tasks, task_labels(tasks), strict=True):
        try:
            text = read_task_text(Path(t))
        except InputError:
            text = ""  # the job itself reports the unreadable file; the others go on
        for crit in [None, *criteria]:
            params = dict(criteria_params.get(crit, {})) if crit else {}
            blob = json.dumps({"task": text, "criterion": crit, "params": params, "scored": scored,
                               "score_params": score_params, "version": _version()}, sort_keys=True, default=str)
            key = hashlib.sha256(blob.encode()).hexdigest()
            name = f"{label}__{crit or AS_WRITTEN}"
            jobs.append(Job(str(t), crit, params, str(out_dir / f"{name}.h5"), scored, score_params, key, label))
    return jobs


def task_labels(tasks: Sequence[Path]) -> list[str]:
    """A distinct name per task file: its stem, prefixed by its folders where stems repeat."""
    paths = [Path(t).resolve() for t in tasks]
    depth = 0
    while True:
        labels = ["-".join([*p.parent.parts[len(p.parent.parts) - depth:], p.stem]) if depth else p.stem
                  for p in paths]
        if len(set(labels)) == len(set(paths)) or depth > max(len(p.parts) for p in paths):
            return labels
        depth += 1


def _override(job: Job):
    """Task-file transform: the job's criterion replaces the top-priority tasks."""
    def apply(task):
        if job.criterion is None:
            return task
        top = min(e.priority for e in task.redundancy.tasks)
        rest = [e for e in task.redundancy.tasks if e.priority != top]
        entry = TaskEntry(criterion=job.criterion, priority=top, **job.params)
        return task.model_copy(update={"redundancy": task.redundancy.model_copy(update={"tasks": [entry, *rest]})})

    return apply


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return FLOAT_FMT.format(v)
    return v


def score(problem, Q: np.ndarray, scored: Sequence[str], score_params: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Integral over path time and maximum of every scored criterion along Q."""
    t = problem.samples.t
    row: dict[str, Any] = {}
    for name in scored:
        try:
            params = dict(score_params.get(name, {}))
            cls = CATALOGUE[name]
            for p in cls.params:  # file units, like a task file
                if p.angle and params.get(p.name) is not None:
                    params[p.name] = (np.asarray(params[p.name], float) * problem.angle_scale).tolist()
            vals = make_criterion(name, params).bind(problem.ctx).values(Q)
        except PlannerError:
            row[f"{name}_int"], row[f"{name}_max"] = "", ""
            continue
        integral = float(np.trapezoid(vals, t)) if len(t) > 1 else float(vals[0])
        row[f"{name}_int"], row[f"{name}_max"] = integral, float(vals.max())
    return row


def run_job(job: Job) -> dict[str, Any]:
    """Plan one job (in whatever process) and return its summary row; never raises."""
    import logging as _logging

    _logging.getLogger("toppra").setLevel(_logging.WARNING)
    base = {"job": job.name, "task": job.label or Path(job.task).stem, "criterion": job.criterion or AS_WRITTEN}
    t0 = time.perf_counter()
    try:
        problem = load_problem(job.task, overrides=_override(job))
        result, timed = plan_and_time(problem)
        row = {
            **base, "status": result.status.value, "error": "", "samples": len(result.Q),
            "duration_s": timed.duration if timed else 0.0,
            "peak_torque_ratio": timed.peak_torque_ratio if timed else "",
            "worst_task_error": result.worst_task_error, "worst_residual": result.worst_residual,
            "fallback_samples": len(result.fallback), "solver_iterations": result.iterations,
            **score(result.problem, result.Q, job.scored, job.score_params),
        }
        row = {k: _fmt(v) for k, v in row.items()}
        write_plan(job.output, result, timed, extra_attrs={"batch_key": job.key, "batch_row": json.dumps(row)})
        if job.export and timed is not None:
            export_plan(job.output, export_destination(Path(job.output), job.export), format=job.export)
    except NotApplicableError as exc:
        row = {**base, "status": "n/a", "error": str(exc)}
    except PlannerError as exc:
        row = {**base, "status": "error", "error": str(exc)}
    except Exception as exc:  # a bug in one job must not stop the batch
        row = {**base, "status": "error", "error": f"internal error {type(exc).__name__}: {exc}"}
    row["_time"] = time.perf_counter() - t0
    return row


def export_destination(plan: Path, fmt: str) -> Path:
    """Where a batch writes a plan's export: next to it, the format's suffix (a bag: a folder)."""
    suffix = EXPORTERS[fmt].suffix
    return plan.with_suffix(suffix) if suffix else plan.with_name(f"{plan.stem}_bag")


def finished_row(job: Job) -> dict[str, Any] | None:
    """The stored row of a complete plan file with the same content hash, else None."""
    p = Path(job.output)
    if not p.is_file():
        return None
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("batch_key") != job.key:
                return None
            return json.loads(f.attrs["batch_row"])
    except (OSError, KeyError, ValueError):
        return None


_SCHEDULER = re.compile(r"^((tcp|tls|ws|wss|ucx)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$")
SCHEDULER_PROBE_S = 5.0  # s: a scheduler's port must accept a connection within this


def check_scheduler(address: str) -> None:
    """A Dask scheduler address: [protocol://]host:port of another process (not inproc://)."""
    if not _SCHEDULER.match(address):
        raise InputError(f"expected a Dask scheduler address such as tcp://host:8786, got {shown(address)}",
                         field="--scheduler")


def _probe_scheduler(address: str) -> None:
    """The scheduler's port accepts a TCP connection within SCHEDULER_PROBE_S (an unroutable or
    closed address fails here at once, not in Dask's connection retries)."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=SCHEDULER_PROBE_S):
            pass
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler {shown(address)}: {exc}", field="--scheduler") from None


def _execute(jobs: list[Job], workers: int, scheduler: str | None,
             progress: Callable[[int, int, int], None] | None) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    failed = 0

    def done(row: dict[str, Any]) -> None:
        nonlocal failed
        rows.append(row)
        failed += row.get("status") == "error"
        if progress:
            progress(len(rows), failed, len(jobs))

    if not jobs:
        return rows
    if scheduler:
        check_scheduler(scheduler)
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError as exc:
            raise MissingExtraError("dask[distributed]", "dask", "--scheduler") from exc
        if scheduler.split("://", 1)[0] in ("tcp", scheduler):
            _probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout="10s")
        except Exception as exc:  # noqa: BLE001 - a port that speaks another protocol fails in any way
            raise InputError(f"cannot reach the Dask scheduler {shown(scheduler)} (is it one?): "
                             f"{type(exc).__name__}: {shown(str(exc))}", field="--scheduler") from None
        with client:
            futures = client.map(run_job, jobs, pure=False)
            for fut in dask_completed(futures):
                try:
                    done(fut.result())
                except Exception as exc:  # a worker died for good
                    done({"job": "?", "status": "error", "error": f"worker failed: {exc}"})
        return rows
    if workers <= 1:
        for job in jobs:
            done(run_job(job))
        return rows
    with ProcessPoolExecutor(max_workers=workers, initializer=_exit_with_parent, initargs=(os.getpid(),)) as pool:
        futs = {pool.submit(run_job, j): j for j in jobs}
        for fut in as_completed(futs):
            job = futs[fut]
            try:
                done(fut.result())
            except BrokenProcessPool as exc:
                done({"job": job.name, "task": job.label, "criterion": job.criterion or AS_WRITTEN,
                      "status": "error", "error": f"worker process died: {exc}"})
    return rows


def _exit_with_parent(parent: int) -> None:
    """Pool worker initializer: end this worker when the batch process is gone (even SIGKILLed)."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def run_batch(tasks: Sequence[str | Path], criteria: Sequence[str], out_dir: str | Path, *, workers: int = 0,
              scheduler: str | None = None, criteria_file: str | Path | None = None,
              progress: Callable[[int, int, int], None] | None = None, export: str | None = None) -> BatchReport:
    """Plan every task as written and under every criterion (see the module's docstring);
    `export`: an export format (planner.io.exporters) written next to every plan."""
    out_dir = Path(out_dir)
    if scheduler:
        check_scheduler(scheduler)
    if export is not None and export not in EXPORTERS:
        raise UnknownNameError("export format", export, list(EXPORTERS), field="--export")
    check_destination(out_dir / "summary.csv", kind="file", field="--output")
    check_batch_folder(out_dir)
    with folder_lock(out_dir):
        return _run_batch(tasks, criteria, out_dir, workers=workers, scheduler=scheduler,
                          criteria_file=criteria_file, progress=progress, export=export)


def _run_batch(tasks: Sequence[str | Path], criteria: Sequence[str], out_dir: Path, *, workers: int,
               scheduler: str | None, criteria_file: str | Path | None,
               progress: Callable[[int, int, int], None] | None, export: str | None) -> BatchReport:
    params: dict[str, dict[str, Any]] = {}
    if criteria_file:
        try:
            params = load_yaml(read_task_text(Path(criteria_file)), source="--criteria-file") or {}
        except OSError as exc:
            raise InputError(f"cannot read criteria file: {exc}", field="--criteria-file") from None
        if not isinstance(params, dict) or not all(isinstance(v, dict) for v in params.values()):
            raise InputError("expected a mapping criterion -> {parameter: value}", field="--criteria-file")
        for name in params:
            if name not in CATALOGUE:
                raise UnknownNameError("criterion", str(name), list(CATALOGUE), field="--criteria-file")
    jobs = [dataclasses.replace(j, export=export)
            for j in make_jobs(expand_tasks(tasks), list(criteria), out_dir, params)]
    report = BatchReport(rows=[])
    todo = []
    for j in jobs:
        row = finished_row(j)
        if row is None:
            todo.append(j)
        else:
            report.rows.append(row)
            report.skipped += 1
            target = export_destination(Path(j.output), export) if export else None
            if target is not None and not target.exists() and row.get("status") not in ("error", "n/a"):
                export_plan(j.output, target, format=export)  # a plan finished before the export was asked
    if workers < 0:
        raise InputError(f"must be 0 (one per core) or a positive number, got {workers}", field="--workers")
    cores = os.cpu_count() or 1
    workers = max(1, min(workers or cores, cores, len(todo)))  # bounded by the jobs and the cores
    new_rows = _execute(todo, workers, scheduler, progress)
    report.planned = sum(1 for r in new_rows if r.get("status") not in ("error", "n/a"))
    report.rows.extend(new_rows)
    report.failed = sum(1 for r in report.rows if r.get("status") == "error")
    report.not_applicable = sum(1 for r in report.rows if r.get("status") == "n/a")
    report.timings = {r["job"]: float(r.pop("_time")) for r in report.rows if "_time" in r}
    order = {j.name: i for i, j in enumerate(jobs)}
    report.rows.sort(key=lambda r: order.get(r.get("job", ""), len(order)))
    scored = jobs[0].scored if jobs else ()
    report.files = write_summaries(report, out_dir, scored)
    return report


# ---------------------------------------------------------------------------
# summaries
# ---------------------------------------------------------------------------

def _columns(scored: Sequence[str]) -> list[str]:
    return SUMMARY_FIELDS + [f"{c}_{k}" for c in scored for k in ("int", "max")]


def write_summaries(report: BatchReport, out_dir: Path, scored: Sequence[str]) -> dict[str, Path]:
    cols = _columns(scored)
    csv_path = out_dir / "summary.csv"
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\r\n")
    w.writeheader()
    for r in report.rows:
        w.writerow({c: r.get(c, "") for c in cols})
    replace_text(csv_path, buf.getvalue())
    md = out_dir / "summary.md"
    replace_text(md, _markdown(report.rows, scored))
    timings = out_dir / "timings.csv"
    tbuf = io.StringIO()
    tw = csv.writer(tbuf, lineterminator="\r\n")
    tw.writerow(["job", "wall_time_s"])
    for k, v in sorted(report.timings.items()):
        tw.writerow([k, f"{v:.3f}"])
    replace_text(timings, tbuf.getvalue())
    files = {"csv": csv_path, "md": md, "timings": timings}
    png = out_dir / "summary.png"
    if _heatmap(report.rows, scored, png):
        files["png"] = png
    return files


def _sense(name: str) -> str:
    return CATALOGUE[name].default_sense


def _best_marks(rows: list[dict[str, Any]], scored: Sequence[str]) -> set[tuple[str, str]]:
    """(job, column) pairs that are best among the plans of the same task."""
    marks: set[tuple[str, str]] = set()
    by_task: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r.get("status") not in ("error", "n/a"):
            by_task.setdefault(r["task"], []).append(r)
    for group in by_task.values():
        for c in scored:
            col = f"{c}_int"
            vals = [(float(r[col]), r["job"]) for r in group if r.get(col) not in ("", None)]
            if not vals:
                continue
            best = max(v for v, _ in vals) if _sense(c) == "max" else min(v for v, _ in vals)
            tol = tolerances.BEST_IN_COLUMN_RTOL * max(abs(best), tolerances.TINY)
            marks.update((j, col) for v, j in vals if abs(v - best) <= tol)
        for col in ("duration_s", "peak_torque_ratio"):  # both: lower is better
            vals = [(float(r[col]), r["job"]) for r in group if r.get(col) not in ("", None)]
            if vals:
                best = min(v for v, _ in vals)
                marks.update((j, col) for v, j in vals if v == best)
    return marks


def _markdown(rows: list[dict[str, Any]], scored: Sequence[str]) -> str:
    marks = _best_marks(rows, scored)
    head = ["task", "optimised for", "status", "duration [s]", "peak torque", "task error", "residual",
            *[f"{c} (int)" for c in scored]]
    keys = ["task", "criterion", "status", "duration_s", "peak_torque_ratio", "worst_task_error", "worst_residual",
            *[f"{c}_int" for c in scored]]
    lines = ["# Batch summary", "",
             "Each row is one plan; `optimised for` is the criterion that replaced the task's top priority "
             "(`as_written`: the task file itself). Criterion columns are integrals over the path time; "
             "**bold** marks the best plan of the same task for that column (max for maximised criteria). "
             "Errors and criteria that do not apply are listed below the table.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes = []
    for r in rows:
        if r.get("status") in ("error", "n/a"):
            notes.append(f"- `{r.get('job')}`: {r.get('status')}: {r.get('error')}")
            continue
        cells = []
        for k in keys:
            v = r.get(k, "")
            if isinstance(v, str) and v and k not in ("task", "criterion", "status"):
                with contextlib.suppress(ValueError):
                    v = f"{float(v):.4g}"
            cells.append(f"**{v}**" if (r["job"], k) in marks else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    if notes:
        lines += ["", "## Errors and criteria that do not apply", "", *notes]
    return "\n".join(lines) + "\n"


def _normalised(group: list[dict[str, Any]], scored: Sequence[str]) -> np.ndarray:
    """One task's plans (rows) scored on every criterion (columns), per column 0 = the best
    plan of the task, 1 = the worst (sense-aware); NaN where a score is missing."""
    M = np.full((len(group), len(scored)), np.nan)
    for i, r in enumerate(group):
        for j, c in enumerate(scored):
            v = r.get(f"{c}_int", "")
            if v not in ("", None):
                M[i, j] = float(v)
    N = np.full_like(M, np.nan)
    for j, c in enumerate(scored):
        col = M[:, j]
        fin = np.isfinite(col)
        if not fin.any():
            continue
        lo, hi = col[fin].min(), col[fin].max()
        span = hi - lo if hi > lo else 1.0
        N[fin, j] = (col[fin] - lo) / span if _sense(c) != "max" else (hi - col[fin]) / span
        # an infinite score (a criterion singular on the plan) is the worst or best end of the scale
        N[np.isinf(col), j] = (np.sign(col[np.isinf(col)]) > 0) == (_sense(c) != "max")
    return N


def _heatmap(rows: list[dict[str, Any]], scored: Sequence[str], out: Path) -> bool:
    """Every task's plans in one image: a block of rows per task, normalised per task."""
    ok = [r for r in rows if r.get("status") not in ("error", "n/a")]
    if not ok or not scored:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in ok))
    groups = [[r for r in ok if r["task"] == task] for task in tasks]
    N = np.vstack([_normalised(g, scored) for g in groups])
    labels = [f"{r['task']}: {r['criterion']}" for g in groups for r in g]
    fig, ax = plt.subplots(figsize=(max(6.0, 3.5 + 0.9 * len(scored)), 1.5 + 0.22 * len(ok)), layout="constrained")
    ax.imshow(N, cmap="RdYlGn_r", vmin=0, vmax=1, aspect="auto", interpolation="nearest")
    for edge in np.cumsum([len(g) for g in groups])[:-1]:
        ax.axhline(edge - 0.5, color="white", linewidth=2.5)
    ax.set_xticks(range(len(scored)), scored, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_title("criterion optimised (rows) scored on (columns), per task: green = best", fontsize=8)
    try:
        with written(out, "--output") as tmp:
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
    return True


def report_dict(report: BatchReport) -> dict[str, Any]:
    d = asdict(report)
    d["files"] = {k: str(v) for k, v in report.files.items()}
    return d
