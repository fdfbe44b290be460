"""`redplan bench --end-to-end`: what users run, timed (issue 18's targets).

- every problem in problems/robots (`initial: optimal` mostly) and
  problems/obstacles as written, in one process, per stage: load (task file to problem), initial optimum,
  continuation, NLP (build and solve), timing, write;
- whole processes: `redplan check` and `redplan plan` of case 3.2 with a warm
  compile cache and with an empty one, against a bare
  `python -c "import casadi, pinocchio"`;
- a Panda pose line at 1000 and 5000 samples (whole plan, start search
  included, in-process).

The targets are stated next to the measured figures; nothing here asserts them.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planner.io.hdf5 import write_plan
from planner.planning import plan
from planner.task.load import load_problem
from planner.timing import time_plan

ROOT = Path(__file__).resolve().parents[2]


def _stages(task: Path, samples: int | None = None) -> dict[str, float]:
    t0 = time.perf_counter()
    problem = load_problem(task, samples=samples)
    load = time.perf_counter() - t0
    result = plan(problem)
    t0 = time.perf_counter()
    timed = time_plan(result)
    timing = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        write_plan(Path(d) / "p.h5", result, timed)
        write = time.perf_counter() - t0
    s = result.times
    return {"load": load, "initial": s.initial, "continuation": s.continuation, "nlp": s.build + s.solve,
            "report": s.report, "timing": timing, "write": write,
            "total": load + s.total + timing + write}


def _process(args: list[str], env: dict[str, str] | None = None, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(args, cwd=ROOT, env=env, capture_output=True, check=False)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run_end_to_end(progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"problems": {}, "process": {}, "panda": {}}
    tasks = [t for group in ("robots", "obstacles") for t in sorted((ROOT / "problems" / group).glob("*.yaml"))]
    for task in tasks:
        if progress:
            progress(f"end to end: {task.stem}")
        _stages(task)  # builds the problem's functions (compiled code from the cache)
        runs = [_stages(task) for _ in range(2)]
        out["problems"][task.stem] = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    redplan = [sys.executable, "-m", "cli.main"]
    case = str(ROOT / "problems" / "patent" / "case_3_2_gravity.yaml")
    with tempfile.TemporaryDirectory() as d:
        target = str(Path(d) / "p.h5")
        proc = out["process"]
        proc["import casadi, pinocchio"] = _process([sys.executable, "-c", "import casadi, pinocchio"])
        proc["redplan check 3.2"] = _process([*redplan, "check", case])
        proc["redplan plan 3.2 (warm cache)"] = _process([*redplan, "-q", "plan", case, "-o", target])
        cold = {**os.environ, "REDPLAN_CACHE": str(Path(d) / "cold")}
        times = []
        for i in range(2):
            cold["REDPLAN_CACHE"] = str(Path(d) / f"cold{i}")
            times.append(_process([*redplan, "-q", "plan", case, "-o", target], env=cold, repeats=1))
        proc["redplan plan 3.2 (empty cache)"] = statistics.median(times)
    pose = ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"
    for N in (1000, 5000):
        if progress:
            progress(f"end to end: panda pose line N = {N}")
        problem = load_problem(pose, samples=N)
        plan(problem)
        t0 = time.perf_counter()
        r = plan(problem)
        out["panda"][N] = {"total": time.perf_counter() - t0, "initial": r.times.initial}
    return out


def targets(e2e: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for issue 18's targets that this benchmark measures."""
    rows = []
    worst = max((p["initial"] / max(p["total"] - p["initial"] - p["load"], 1e-9), name)
                for name, p in e2e["problems"].items())
    rows.append(("initial: optimal costs at most the rest of the plan on every robot problem",
                 f"worst ratio {worst[0]:.1f} ({worst[1]})", worst[0] <= 1.0))
    proc = e2e["process"]
    base = proc["import casadi, pinocchio"]
    for name, limit in (("redplan plan 3.2 (warm cache)", 4.0), ("redplan check 3.2", 2.0)):
        ratio = proc[name] / base
        rows.append((f"`{name}` at most {limit:g}x a bare import of casadi and pinocchio",
                     f"{proc[name]:.2f} s / {base:.2f} s = {ratio:.1f}x", ratio <= limit))
    cold, warm = proc["redplan plan 3.2 (empty cache)"], proc["redplan plan 3.2 (warm cache)"]
    rows.append(("a first plan on an empty cache at most 2x the warm whole process (case 3.2)",
                 f"{cold:.2f} s / {warm:.2f} s = {cold / warm:.1f}x", cold <= 2 * warm))
    p1, p5 = e2e["panda"][1000]["total"], e2e["panda"][5000]["total"]
    rows.append(("Panda pose line at 1000 samples, whole plan under 0.5 s", f"{p1:.2f} s", p1 < 0.5))
    rows.append(("planning time at most linear from 1000 to 5000 samples", f"{p5 / p1:.1f}x for 5x the samples",
                 p5 / p1 <= 5.0))
    return rows


def markdown(e2e: dict[str, Any]) -> str:
    lines = ["## End to end (what users run)", "",
             "Robot and obstacle problems as written, in one process, after a first plan built their functions "
             "(median of two) [s]:", "",
             "| problem | load | initial optimum | continuation | NLP | report | timing | write | total |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, p in e2e["problems"].items():
        lines.append(f"| {name} | " + " | ".join(f"{p[k]:.3f}" for k in ("load", "initial", "continuation", "nlp",
                                                                          "report", "timing", "write", "total")) + " |")
    lines += ["", "Whole processes [s]:", "", "| command | wall time |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in e2e["process"].items()]
    lines += ["", "Panda pose line, whole plan in-process (start search included) [s]:", "",
              "| samples | total | of which the initial optimum |", "|---|---|---|"]
    lines += [f"| {N} | {v['total']:.3f} | {v['initial']:.3f} |" for N, v in e2e["panda"].items()]
    lines += ["", "Targets (issue 18):", "", "| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t} | {m} | {'yes' if ok else 'no'} |" for t, m, ok in targets(e2e)]
    return "\n".join(lines) + "\n"
