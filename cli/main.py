"""The `redplan` command line. Thin: parse, call the library, map errors.

Exit codes: 0 success; 1 planning failed; 2 bad input (task file, arguments,
output destination); 3 internal error (a bug: please report it, --debug shows
the traceback).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
from collections.abc import Callable, Iterator
from functools import wraps
from pathlib import Path
from typing import Any

import click
import numpy as np

from planner.errors import MESSAGE_CHARS, InputError, InterruptedRun, PlannerError, escape_controls

log = logging.getLogger("redplan")


class State:
    verbose = False
    quiet = False
    debug = False


def _configure_logging(verbose: bool, quiet: bool) -> None:
    level = logging.DEBUG if verbose else (logging.ERROR if quiet else logging.WARNING)
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    if sys.stderr.isatty():
        from rich.logging import RichHandler

        handler: logging.Handler = RichHandler(show_path=False, show_time=False)
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    for noisy in ("toppra", "matplotlib", "distributed", "asyncio", "h5py"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


def _safe(text: str) -> str:
    """Text from task files and plan files, fit for a terminal: escaped controls, bounded length."""
    text = escape_controls(text)
    return text if len(text) <= MESSAGE_CHARS else f"{text[:MESSAGE_CHARS]}... ({len(text)} characters)"


def _fail(code: int, message: str) -> None:
    click.echo(f"error: {_safe(message)}", err=True)
    sys.exit(code)


def _terminate(signum: int, _frame: Any) -> None:
    raise InterruptedRun(f"stopped by signal {signal.Signals(signum).name}")


def handle_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Map library errors to exit codes; tracebacks only with --debug."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with contextlib.suppress(ValueError):  # not the main thread (tests)
            signal.signal(signal.SIGINT, signal.default_int_handler)  # `cli.entry` ends imports at once
        try:
            return fn(*args, **kwargs)
        except (click.exceptions.Exit, click.ClickException, SystemExit):
            raise
        except InputError as exc:
            if State.debug:
                raise
            _fail(2, str(exc))
        except (KeyboardInterrupt, InterruptedRun):
            _fail(130, "interrupted; no file was written or replaced")
        except PlannerError as exc:
            if State.debug:
                raise
            _fail(1, f"planning failed: {exc}")
        except RecursionError:
            _fail(2, "the input is nested too deeply")
        except Exception as exc:  # a bug, not a user mistake
            if State.debug:
                raise
            _fail(3, f"internal error {type(exc).__name__}: {exc} (run with --debug for the traceback)")

    return wrapper


@contextlib.contextmanager
def progress_bar(enabled: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    """A rich progress bar on a terminal; nothing otherwise."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=True) as prog:
        tasks: dict[str, Any] = {}

        def update(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = prog.add_task(stage, total=total)
            prog.update(tasks[stage], completed=done, total=total)

        yield update


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--verbose", "-v", is_flag=True, help="Show solver output and debug logs.")
@click.option("--quiet", "-q", is_flag=True, help="Print errors only.")
@click.option("--debug", is_flag=True, help="Show tracebacks of errors.")
@click.version_option(package_name="redplan")
def cli(verbose: bool, quiet: bool, debug: bool) -> None:
    """redplan: offline configuration-control motion planning for redundant arms.

    Describe a task in YAML (robot, end-effector path, what the spare degrees of
    freedom should achieve) and run `redplan plan task.yaml`.
    """
    State.verbose, State.quiet, State.debug = verbose, quiet, debug
    _configure_logging(verbose, quiet)
    with contextlib.suppress(ValueError):  # not the main thread (tests): keep the default
        signal.signal(signal.SIGTERM, _terminate)


def _echo(text: str) -> None:
    if not State.quiet:
        click.echo(_safe(text))


@cli.command()
@click.argument("task", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), help="Plan file (.h5); default: the task's output.")
@click.option("--plot", type=click.Path(path_type=Path), help="Also write the standard figure (PNG).")
@click.option("--samples", type=int, help="Override path.samples.")
@click.option("--force", is_flag=True, help="Replace an existing output file that is not a redplan plan.")
@handle_errors
def plan(task: Path, output: Path | None, plot: Path | None, samples: int | None, force: bool) -> None:
    """Plan one task file and write the plan to HDF5.

    An existing output file is replaced only when it is a redplan plan (or with
    --force); the task file, folders, devices, pipes and sockets never are.

    Example: redplan plan problems/patent/case_3_2_gravity.yaml -o out.h5 --plot out.png
    """
    from planner.api import run
    from planner.task.load import holds_program

    if holds_program(task):
        _plan_program(task, output, plot, samples, force)
        return
    with _compile_in_background(deferred=True), progress_bar(not State.quiet) as prog:
        out = run(task, output=output, samples=samples, plot=plot, progress=prog, verbose=State.verbose,
                  force=force)
    r, tm = out.result, out.timed
    lines = [
        f"plan {r.problem.name}: {r.status} (solver {r.solver_status}, {r.iterations} iterations, "
        f"{r.times.total:.2f} s)",
        f"  samples {len(r.Q)}, worst task error {r.worst_task_error:.2e} m|rad, "
        f"worst residual {r.worst_residual:.2e} (relative)",
    ]
    if r.cyclic_error is not None:
        lines.append(f"  closed path: cyclic error |q_N - q_0| = {r.cyclic_error:.3g} rad")
    if tm is not None:
        lines.append(f"  trajectory {tm.duration:.3f} s ({tm.method}), peak torque ratio {tm.peak_torque_ratio:.3f}, "
                     f"velocity {tm.usage['velocity']:.3f}, acceleration {tm.usage['acceleration']:.3f}"
                     + "".join(f", {k} {tm.usage[k]:.3f}" for k, _ in tm.limits.frame if k in tm.usage)
                     + (f", jerk {tm.usage['jerk']:.3f}" if "jerk" in tm.usage else ""))
    for m in r.messages + (tm.messages if tm else []):
        lines.append(f"  note: {m}")
    lines.append(f"  written {out.output}")
    if out.figure:
        lines.append(f"  figure {out.figure}")
    _echo("\n".join(lines))


def _plan_program(task: Path, output: Path | None, plot: Path | None, samples: int | None, force: bool) -> None:
    from cli.program_text import program_lines
    from planner.program_api import run_program
    from planner.task.load import load_program

    program = load_program(task, samples=samples)
    with _compile_in_background(deferred=True), progress_bar(not State.quiet) as prog:
        out = run_program(task, program, output=output, plot=plot, progress=prog, verbose=State.verbose,
                          force=force)
    for line in program_lines(out):
        _echo(line)


@cli.command()
@click.argument("task", type=click.Path(path_type=Path))
@handle_errors
def check(task: Path) -> None:
    """Validate a task file without planning.

    Example: redplan check problems/patent/case_3_2_gravity.yaml
    """
    from planner.task.check import check as check_task

    rep = check_task(task)
    pr = rep.problem
    levels = "; ".join(f"priority {lv.priority}: {', '.join(lv.names)}" for lv in pr.levels)
    spec = pr.taskspace.spec
    rows = f"exact rows {spec.exact_labels}, tolerated {spec.tolerance.components}" if spec.tolerant and \
        spec.tolerance is not None else f"task rows {spec.labels}"
    if rep.program is not None:
        pg = rep.program
        parts = [f"{p.name} ({p.kind}, {p.last - p.first + 1} samples)" for run in pg.runs for p in run.pieces]
        moves = sum(1 for seg in pg.task.program or [] if seg.move is not None)
        _echo(f"ok: program {pg.name}: robot {pr.robot.name} (n = {pr.n}), {rows} (m = {pr.m}, r = {pr.r}); "
              f"{len(pg.runs)} runs, {moves} joint moves; {levels}\n  Cartesian segments: " + ", ".join(parts)
              + "\n" + "\n".join(_derived(rep)))
        return
    _echo(f"ok: {pr.name}: robot {pr.robot.name} (n = {pr.n}), {rows} "
          f"(m = {pr.m}, r = {pr.r}), {pr.samples.N} samples; {levels}\n" + "\n".join(_derived(rep)))


def _derived(rep: Any) -> list[str]:
    """What `check` derived: the chain, the locks, the limits and their sources, the geometry."""
    robot = rep.problem.robot
    sources = robot.limit_sources or ("file",) * robot.n
    lines = [f"  frame {robot.frame}; planned joints {', '.join(robot.joint_names)}",
             "  locked: " + (", ".join(f"{k} = {v:.6g}" for k, v in robot.locked.items()) or "none"),
             "  coupled (mimic): " + (", ".join(f"{c.follower} = {c.multiplier:.6g} {c.leader} + {c.offset:.6g}"
                                               for c in robot.couplings) or "none"),
             "  position limits [SI]: " + ", ".join(
                 f"{j.name} [{lo:.6g}, {hi:.6g}] ({src if np.isfinite(lo) else 'none'})" for j, lo, hi, src in
                 zip(robot.joints, robot.lower, robot.upper, sources, strict=True))]
    if rep.timing is not None:
        for what, v in (("velocity", rep.timing.velocity), ("acceleration", rep.timing.acceleration),
                        ("torque", rep.timing.torque)):
            lines.append(f"  {what} limits [SI]: " + ", ".join(f"{x:.6g}" if np.isfinite(x) else "none" for x in v))
    if robot.massless_links:
        lines.append(f"  links without mass: {', '.join(robot.massless_links)}")
    lines.append("  collision geometry: " + ("; ".join(f"{k}: {', '.join(v)}" for k, v in rep.geometry.items())
                                            or "none"))
    return lines


@cli.command()
@click.argument("plan_file", metavar="PLAN.h5", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object (for scripts).")
@handle_errors
def inspect(plan_file: Path, as_json: bool) -> None:
    """Print the summary of a plan file.

    Example: redplan inspect results/patent/case_3_2_gravity.h5
    """
    import json

    from planner.io.planfile import read_plan
    from planner.io.summary import plan_summary

    summary = plan_summary(read_plan(plan_file))
    if as_json:
        click.echo(json.dumps(summary, indent=1))
        return
    _echo(_summary_text(plan_file, summary))


def _summary_text(plan_file: Path, m: dict[str, Any]) -> str:
    s, tr, nan = m["solver"], m["trajectory"], float("nan")
    use = tr["usage"]
    lines = [
        f"{plan_file}: {m['name']} ({m['format']} v{m['format_version']}, redplan {m['redplan_version']}, "
        f"{m['created']})",
        f"  robot {m['robot']}, frame {m['frame']}, joints {', '.join(m['joint_names'])} ({m['joint_coordinates']})",
        f"  status {m['status']}; solver {s['status']} in {s['iterations']} iterations, "
        f"{s['times'].get('total', nan):.3f} s; form {s['form']}, method {s['method']}",
        f"  samples {m['samples']}, worst task error {_num(s['worst_task_error']):.2e}, "
        f"worst residual {_num(s['worst_residual']):.2e}, fallback samples {len(m['fallback_samples'])}",
        "  cyclic error |q_N - q_0|: " + ("n/a (path not closed)" if m["cyclic_error"] is None
                                         else f"{m['cyclic_error']:.3g} rad"),
        "  smallest clearance: " + _clearance(m["clearance"]),
        "  tolerance: " + _tolerance(m["tolerance"]),
        "  sample classes: " + ", ".join(f"{c} {n}" for c, n in m["sample_classes"].items()),
        f"  trajectory: {tr['method']}, duration {tr['duration']:.3f} s, {tr['samples']} samples"
        + (f", peak use velocity {use['velocity']:.3f} acceleration {use['acceleration']:.3f} "
           f"torque {use['torque']:.3f}" if "torque" in use else "")
        + (f" jerk {use['jerk']:.3f}" if "jerk" in use else "")
        + (f", peak TCP speed {tr['peak_tcp_speed']:.4g} m/s" if tr.get("peak_tcp_speed") is not None else "")
        + "".join(f", {k} {v:.4g} (use {use.get(k, nan):.3f})" for k, v in tr.get("frame_limits", {}).items()),
        "  criteria (start -> end, integral):",
    ]
    if m.get("program"):
        at = lines.index("  criteria (start -> end, integral):")
        lines[at:at] = ["  program:"] + [_segment_line(r) for r in m["program"]]
    for name, c in m["criteria"].items():
        lines.append(f"    {name:22s} {c['start']:12.6g} -> {c['end']:12.6g}   sum {c['sum']:.6g} [{c['unit']}]")
    if m["notes"]:
        lines.append("  notes:")
        lines += [f"    {n['kind']}: {n['text']}" for n in m["notes"]]
    return "\n".join(lines)


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _segment_line(r: dict[str, Any]) -> str:
    where = f"path samples {r['path_first']}-{r['path_last']}" if r["path_first"] >= 0 else "joint space"
    when = f", t {r['t_first']:.3f}-{r['t_last']:.3f} s" if r.get("t_first") is not None else ""
    return f"    {r['name']} ({r['kind']}): {where}{when}"


def _tolerance(t: dict[str, Any] | None) -> str:
    if t is None:
        return "n/a (every task row exact)"
    parts = [f"{name} {c['largest']:.4g} at sample {c['sample']} (bounds [{c['lower']:.4g}, {c['upper']:.4g}])"
             for name, c in t["components"].items()]
    return f"largest deviation used (SI): {'; '.join(parts)}; a bound holds {t['held_samples']} samples"


def _clearance(c: dict[str, Any] | None) -> str:
    if c is None:
        return "n/a (no environment)"
    along = f"; {c['trajectory']:.4g} m along the trajectory" if c["trajectory"] is not None else ""
    return f"{c['smallest']:.4g} m at sample {c['sample']} ({c['pair']}){along}"


@cli.command()
@click.argument("plan_file", metavar="PLAN.h5", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="Figure file (PNG).")
@handle_errors
def plot(plan_file: Path, output: Path) -> None:
    """Draw the standard figure of a plan file.

    Example: redplan plot results/patent/case_3_2_gravity.h5 -o fig.png
    """
    from planner.io.destination import check_destination
    from planner.io.figures import plot_plan
    from planner.io.planfile import read_plan

    p = read_plan(plan_file)
    check_destination(output, kind="figure", field="--output")
    _echo(f"figure {plot_plan(p, output, field='--output')}")


@cli.command()
@click.argument("plan_file", metavar="PLAN.h5", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Destination: .csv, .json, or a folder for a ROS 2 bag.")
@click.option("--format", "fmt", help="csv, json or ros2-bag (default: from the suffix).")
@click.option("--force", is_flag=True, help="Replace an existing file that is not an earlier export.")
@handle_errors
def export(plan_file: Path, output: Path, fmt: str | None, force: bool) -> None:
    """Export a plan's timed trajectory for execution.

    Example: redplan export results/patent/case_3_2_gravity.h5 -o out/case_3_2.csv
    """
    from planner.io.exporters import export_plan

    _echo(f"written {export_plan(plan_file, output, format=fmt, force=force)}")


@cli.command()
@click.argument("plan_file", metavar="PLAN.h5", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path),
              help="The page (.html); default: next to the plan file.")
@click.option("--force", is_flag=True, help="Replace an existing file that is not an earlier page.")
@handle_errors
def view(plan_file: Path, output: Path | None, force: bool) -> None:
    """Write a self-contained 3-D page of a plan: the robot, its path and the animated
    trajectory (play/pause, time slider), which opens from disk with no network.

    Example: redplan view results/patent/case_3_2_gravity.h5 -o out/case_3_2.html
    """
    from planner.io.viewer import view_plan

    _echo(f"written {view_plan(plan_file, output or plan_file.with_suffix('.html'), force=force)}")


@cli.command()
@handle_errors
def schema() -> None:
    """Print the task file's JSON Schema (editors validate YAML task files with it).

    Example: redplan schema > redplan-task.schema.json
    """
    import json

    from planner.task.schema import task_schema

    click.echo(json.dumps(task_schema(), indent=1))


@cli.command()
@handle_errors
def criteria() -> None:
    """List the criteria with their parameters, units and sense.

    Example: redplan criteria
    """
    from planner.criteria import CATALOGUE

    lines = []
    for name, cls in CATALOGUE.items():
        senses = "/".join(cls.senses)
        lines.append(f"{name}  [{cls.unit}]  sense {cls.default_sense} ({senses})")
        lines.append(f"    {cls.summary}: {cls.formula}")
        for p in cls.params:
            ln = {"n": "per joint", "m": "per task row", "scalar": "number", "entry": "[i, j]",
                  "joint": "name or index", "choice": "|".join(p.choices), "names": "list of names"}[p.length]
            dflt = "" if p.default is None else f", default {p.default}"
            lines.append(f"    - {p.name} ({ln}, {p.unit}{dflt}): {p.doc}")
    _echo("\n".join(lines))


@cli.command()
@handle_errors
def robots() -> None:
    """List the robots redplan can load, with joints and default frames.

    Example: redplan robots
    """
    from planner.errors import MissingExtraError
    from planner.model.sources import ERD_ROBOTS, load_robot

    r = load_robot("planar3r")
    lines = [f"planar3r        n = {r.n}  frame {r.frame}  (built in; planarNr for N links)"]
    for name in ERD_ROBOTS:
        try:
            rb = load_robot(name)
        except MissingExtraError as exc:
            lines.append(f"{name:15s} (not installed: {exc})")
            continue
        locked = f", locked {', '.join(rb.locked)}" if rb.locked else ""
        lines.append(f"{name:15s} n = {rb.n}  frame {rb.frame}{locked}")
    lines.append("any URDF file: robot.model: path/to/robot.urdf")
    _echo("\n".join(lines))


@cli.command()
@click.argument("tasks", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--criteria", "criteria_list", default="", help="Comma-separated criteria to plan for and score on.")
@click.option("--criteria-file", type=click.Path(path_type=Path), help="YAML: criterion -> {parameter: value}.")
@click.option("-o", "--output", "out_dir", type=click.Path(path_type=Path), default=Path("batch"),
              show_default=True, help="Output folder.")
@click.option("--workers", type=int, default=0, help="Local worker processes (default: number of cores).")
@click.option("--scheduler", help="Dask scheduler address (tcp://host:port): run on that cluster.")
@click.option("--export", "export_format", help="Also export every plan: csv, json or ros2-bag (next to the plan).")
@handle_errors
def batch(tasks: tuple[Path, ...], criteria_list: str, criteria_file: Path | None, out_dir: Path, workers: int,
          scheduler: str | None, export_format: str | None) -> None:
    """Plan every task (file or folder) as written and under every listed criterion,
    and score every plan on every criterion. Writes DIR/summary.csv, summary.md,
    summary.png and one plan file per job; a rerun skips finished jobs.

    Example: redplan batch problems/patent --criteria gravity,compliance,impact -o out/batch
    """
    from planner.batch.run import run_batch

    crits = [c.strip() for c in criteria_list.split(",") if c.strip()]
    bar = None
    with _compile_in_background(), progress_bar(not State.quiet) as prog:
        if prog is not None:
            def bar(done: int, failed: int, total: int) -> None:
                prog(f"jobs ({failed} failed)", done, total)
        rep = run_batch(list(tasks), crits, out_dir, workers=workers, scheduler=scheduler,
                        criteria_file=criteria_file, progress=bar, export=export_format)
    _echo(f"batch: {len(rep.rows)} jobs: planned {rep.planned}, skipped {rep.skipped} (unchanged), "
          f"failed {rep.failed}, not applicable {rep.not_applicable}\n"
          + "\n".join(f"  {k}: {v}" for k, v in rep.files.items()))
    for r in rep.rows:
        if r.get("status") == "error":
            click.echo(f"error: job {r.get('job')}: {r.get('error')}", err=True)
    if rep.failed:
        sys.exit(1)


@cli.command()
@click.option("--problems", type=click.Path(path_type=Path), default=Path("problems"), show_default=True,
              help="Folder with patent/ and robots/ task files.")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=Path("results"), show_default=True)
@click.option("--only", multiple=True, help="Only these problems (file stems); repeatable.")
@click.option("--no-batch", is_flag=True, help="Skip the criteria batches.")
@click.option("--workers", type=int, default=0, help="Batch worker processes (default: number of cores).")
@handle_errors
def results(problems: Path, output: Path, only: tuple[str, ...], no_batch: bool, workers: int) -> None:
    """Regenerate results/: every problem's plan and figure, the criteria batches and
    results/README.md.

    Example: redplan results
    """
    from planner.studies.results import regenerate

    path = regenerate(problems, output, only=list(only) or None, batch=not no_batch, workers=workers,
                      progress=(lambda s: log.info("results: %s", s)))
    _echo(f"written {path}")


@cli.command()
@click.option("--quick", is_flag=True, help="A small subset (under two minutes), one repeat.")
@click.option("--repeats", type=int, help="Repeats per measurement (default 3, quick 1).")
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="Write the report as JSON.")
@click.option("--markdown", "md_path", type=click.Path(path_type=Path), help="Write the report as markdown.")
@click.option("--dp-grid", type=click.IntRange(min=36), default=3600, show_default=True,
              help="th1 grid of the planar dynamic-programming reference.")
@click.option("--end-to-end", is_flag=True, help="Also time what users run: robot problems as written, per stage, "
                                                 "and whole commands with a warm and an empty cache.")
@click.option("--timing", is_flag=True, help="Also time each process-timing mode (TCP limits, feed, duration, "
                                             "jerk limit) against plain TOPP-RA on the Panda and xArm7 tasks.")
@click.option("--tolerance", is_flag=True, help="Also plan the tolerance tasks against their exact twins and "
                                                "against sampling the region (several minutes).")
@click.option("--program", is_flag=True, help="Also plan the weld job as one program against its seams alone.")
@handle_errors
def bench(quick: bool, repeats: int | None, json_path: Path | None, md_path: Path | None, dp_grid: int,
          end_to_end: bool, timing: bool, tolerance: bool, program: bool) -> None:
    """Benchmark redplan against gradient projection, per-sample SLSQP and a
    dynamic-programming reference on the same problems, in one process.

    Example: redplan bench --quick --markdown out/bench.md
    """
    from planner.studies.bench import markdown, run_bench, write_outputs

    rep = run_bench(quick=quick, repeats=repeats, dp_grid=dp_grid, progress=lambda s: log.info("bench: %s", s))
    if end_to_end:
        from planner.studies.endtoend import run_end_to_end

        rep["end_to_end"] = run_end_to_end(progress=lambda s: log.info("bench: %s", s))
    if timing:
        from planner.studies.timing_modes import run_timing_modes

        rep["timing_modes"] = run_timing_modes(repeats or 3, progress=lambda s: log.info("bench: %s", s))
    if tolerance:
        from planner.studies.tolerance_bench import run_tolerance_bench

        rep["tolerance"] = run_tolerance_bench(repeats or 3, progress=lambda s: log.info("bench: %s", s))
    if program:
        from planner.studies.program_bench import run_program_bench

        rep["program"] = run_program_bench(repeats or 3, progress=lambda s: log.info("bench: %s", s))
    files = write_outputs(rep, json_path, md_path)
    if not files:
        _echo(markdown(rep))
    else:
        _echo("\n".join(f"written {f}" for f in files))


def _compile_in_background(*, deferred: bool = False) -> contextlib.AbstractContextManager[None]:
    """A new problem's functions compile for the next run while this one runs them in CasADi's
    virtual machine (same results): a first plan does not wait for the compiler, not even at
    exit (the compilers finish in their own processes). `deferred` (`plan`: one process): their
    code is generated and compiled only once the command's work is done, by a detached child,
    so the first plan shares the cores with neither. Not for `bench` and `results`, which time
    and regenerate with compiled code."""
    from planner.numerics.codegen import compile_in_background

    return compile_in_background(wait=False, deferred=deferred)


def main() -> None:
    """The console script. The process ends without Python's interpreter teardown, once the
    command has returned (every command closes its files, pools and clients before it does) and
    output and logging are flushed: collecting casadi's, Pinocchio's and pydantic's modules
    writes nothing and would cost a good part of a short command. An exception that escapes
    the command (a bug) takes Python's ordinary way, with its traceback."""
    try:
        cli(prog_name="redplan")
        code: Any = 0
    except SystemExit as exc:
        code = exc.code
    if not isinstance(code, int):  # None, or a message (exit status 1)
        if code is not None:
            print(code, file=sys.stderr)
        code = 0 if code is None else 1
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
