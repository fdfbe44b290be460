"""`redplan bench`: redplan against the methods a user would otherwise use.

Every problem is solved in one process by
- redplan (default; `search: global` where r = 1; and, where SLSQP jumps further than the default
  max_step, with max_step = SLSQP's largest step: the same problem SLSQP solves),
- gradient projection (Liegeois): q_{k+1} = q_k + J^+ (Y_d(s_{k+1}) - f(q_k)) - k dt (I - J^+ J) dL/dq,
  numpy + Pinocchio, gain from a small sweep, best integrated criterion reported,
- per-sample optimisation: scipy SLSQP at every sample, min L(q) s.t. f(q) = Y_d, Pinocchio numerics
  with analytic gradients (dG/dq from computeGeneralizedGravityDerivatives), warm-started,
- a dynamic-programming reference (planar 3R, r = 1): the self-motion manifold sampled densely in
  closed form (th1 grid x two elbows), the cheapest continuous path with bounded joint steps.
All methods are scored by the same code: integrated criterion sum_k L(q_k), worst task error,
worst relative stationarity residual, peak joint step. The machine is noisy, so each measurement is
repeated and the median and spread reported; ratios of methods run side by side are what to quote.
All bench problems use the gravity criterion L = G_theta^T W G_theta.
"""

from __future__ import annotations

import json
import logging
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from planner.diagnostics import PlanResult
from planner.numerics.codegen import compiler
from planner.planning import plan
from planner.studies.baselines import planar_dp_reference, run_gradient_projection, run_slsqp
from planner.studies.bench_harness import MAX_RUNS, MIN_TOTAL_S, Case, MethodResult, more_runs, score
from planner.studies.e2e_report import markdown as end_to_end_markdown
from planner.task.problem import Problem, build_problem
from planner.task.schema import parse_task

log = logging.getLogger(__name__)

PLANAR_32 = {
    "name": "patent-3.2",
    "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
    "path": {"coordinates": ["x", "y"], "time": [0, 12.566370614359172], "samples": 200,
             "expression": {"x": "sqrt(2) + sin(0.5*t)", "y": "cos(0.5*t)"}},
    "initial": {"angles": [45, -45, 90]},
    "redundancy": {"tasks": [{"criterion": "gravity", "weights": [0, 0, 1]}]},
    "timing": {"method": "none"},
}
PLANAR_BRANCH = {
    "name": "planar-worse-branch",
    "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
    "path": {"coordinates": ["x", "y"], "time": [0, 4], "samples": 100,
             "line": {"start": [1.2, 0.6], "end": [1.8, -0.6]}},
    "initial": {"angles": [84.98, -73.41, 34.21], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}
PANDA_POSE = {
    "name": "panda-pose-line",
    "robot": {"model": "panda"},
    "path": {"coordinates": ["x", "y", "z"], "orientation": "full", "rpy": [180, 0, 0], "time": [0, 4],
             "samples": 100, "line": {"start": [0.45, -0.25, 0.45], "end": [0.45, 0.25, 0.35]}},
    "initial": {"angles": [-135.62, 22.4, 117.38, -109.64, -20.0, 98.37, 31.67], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}
PANDA_POS = {
    "name": "panda-position-r4",
    "robot": {"model": "panda"},
    "path": {"coordinates": ["x", "y", "z"], "time": [0, 4], "samples": 200,
             "line": {"start": [0.45, -0.25, 0.45], "end": [0.45, 0.25, 0.35]}},
    "initial": {"angles": [-135.62, 22.4, 117.38, -109.64, -20.0, 98.37, 31.67], "tolerance": 1e-3},
    "redundancy": {"tasks": [{"criterion": "gravity"}]},
    "timing": {"method": "none"},
}


def with_samples(d: dict, N: int) -> dict:
    d = json.loads(json.dumps(d))
    d["path"]["samples"] = N
    return d


def run_redplan(problem: Problem, repeats: int, search: str = "local",
                max_step_deg: float | None = None) -> MethodResult:
    """redplan's plans of `problem`; with `search` "global", or with `max_step_deg` as the
    task's max_step (method "redplan-slsqp-step": the joint step SLSQP takes)."""
    method = "redplan" if search == "local" else "redplan-global"
    update: dict[str, Any] = {}
    if search == "global":
        update["search"] = "global"
    if max_step_deg is not None:
        update["max_step"] = float(np.radians(max_step_deg) / problem.angle_scale)  # the file's angle unit
        method = "redplan-slsqp-step"
    if update:
        task = problem.task.model_copy(update={"redundancy": problem.task.redundancy.model_copy(update=update)})
        problem = build_problem(task, problem.text, problem.base_dir)
    t0 = time.perf_counter()
    plan(problem)  # first plan: builds (or loads the compiled) CasADi functions, NLPs and solvers
    first = time.perf_counter() - t0
    times: list[float] = []
    stages: list[dict[str, float]] = []
    res: PlanResult | None = None
    while more_runs(times, repeats):
        t0 = time.perf_counter()
        res = plan(problem)
        times.append(time.perf_counter() - t0)
        stages.append(res.times.as_dict())
    med = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
    assert res is not None  # more_runs asks for at least one run
    L, err, rel, step = score(problem, res.Q)
    note = res.status if max_step_deg is None else f"{res.status}; max_step {max_step_deg:g} deg"
    return MethodResult(method, times, med, L, err, rel, step, res.iterations, note, first)


# ---------------------------------------------------------------------------
# the suite
# ---------------------------------------------------------------------------

def suite(quick: bool) -> list[tuple[dict, int, list[str]]]:
    """(task, N, methods)."""
    if quick:
        return [
            (PLANAR_32, 200, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp", "dp-reference"]),
            (PANDA_POSE, 100, ["redplan", "gradient-projection", "per-sample-slsqp"]),
            (PLANAR_BRANCH, 100, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                                  "dp-reference"]),
        ]
    return [
        (PLANAR_32, 200, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                          "redplan-slsqp-step", "per-sample-slsqp-step-bounded", "dp-reference"]),
        (PLANAR_32, 1000, ["redplan", "gradient-projection", "per-sample-slsqp", "redplan-slsqp-step"]),
        (PLANAR_32, 5000, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POSE, 100, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POSE, 500, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PANDA_POS, 200, ["redplan", "gradient-projection", "per-sample-slsqp"]),
        (PLANAR_BRANCH, 100, ["redplan", "redplan-global", "gradient-projection", "per-sample-slsqp",
                              "dp-reference"]),
    ]


WARM_UP_S = 2.0


def _warm_up(first: tuple[dict, int, list[str]]) -> None:
    """Plan the first case, untimed, for WARM_UP_S: on this machine the first second or so of
    a process runs slower (the first case's timed plans went from 58 to 36 ms over 19 runs,
    while the next case's were flat)."""
    task, N, _ = first
    problem = build_problem(parse_task({k: v for k, v in with_samples(task, N).items() if k != "name"}))
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < WARM_UP_S:
        plan(problem)


def run_bench(*, quick: bool = False, repeats: int | None = None, dp_grid: int = 3600,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    repeats = repeats or (1 if quick else 3)
    cases: list[Case] = []
    t_start = time.perf_counter()
    _warm_up(suite(quick)[0])
    for task, N, methods in suite(quick):
        problem = build_problem(parse_task({k: v for k, v in with_samples(task, N).items() if k != "name"}))
        case = Case(task["name"], N, problem.n, problem.m)

        def partner(problem: Problem = problem) -> float:
            t0 = time.perf_counter()
            plan(problem)
            return time.perf_counter() - t0

        for m in methods:
            if progress:
                progress(f"{case.name} N={N}: {m}")
            side = partner if case.get("redplan") else None  # redplan is planned (built) already
            if m == "redplan":
                r = run_redplan(problem, repeats)
            elif m == "redplan-global":
                r = run_redplan(problem, repeats, "global")
            elif m == "redplan-slsqp-step":  # after per-sample-slsqp: its largest step, rounded up
                jump = float(np.ceil(case.need("per-sample-slsqp").max_step_deg))
                r = run_redplan(problem, repeats, max_step_deg=jump)
            elif m == "gradient-projection":
                r = run_gradient_projection(problem, repeats, partner=side)
            elif m == "per-sample-slsqp":
                r = run_slsqp(problem, repeats, partner=side)
            elif m == "per-sample-slsqp-step-bounded":
                r = run_slsqp(problem, repeats, step_bounded=True, partner=side)
            else:
                r = planar_dp_reference(problem, grid=dp_grid)
            case.results.append(r)
        cases.append(case)
    return report(cases, quick, repeats, time.perf_counter() - t_start)


def _ratio(a: float, b: float) -> float:
    return a / b if b else float("nan")


def report(cases: list[Case], quick: bool, repeats: int, wall: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "quick": quick, "repeats": repeats, "wall_time_s": wall, "machine": platform.platform(),
        "python": platform.python_version(), "cases": [], "ratios": [], "scaling": None,
        "compiled": compiler() is not None,
    }
    for c in cases:
        out["cases"].append({"name": c.name, "N": c.N, "n": c.n, "m": c.m, "results": [
            {**asdict(r), "time_median": r.time, "time_min": r.spread[0], "time_max": r.spread[1]}
            for r in c.results]})
        red = c.get("redplan")
        for base in ("gradient-projection", "per-sample-slsqp", "per-sample-slsqp-step-bounded", "dp-reference"):
            b = c.get(base)
            if red and b:
                out["ratios"].append({"case": c.name, "N": c.N, "baseline": base,
                                      "speedup": _ratio(b.time, red.time),
                                      # fastest runs: this machine switches between speed modes
                                      # (the same plan at 42 and at 64 ms within one run)
                                      "speedup_best": _ratio(b.spread[0], red.spread[0]),
                                      "speedup_paired": statistics.median(b.paired) if b.paired else float("nan"),
                                      "speedup_first_plan": _ratio(b.time, red.first_time or float("nan")),
                                      "objective_ratio": _ratio(red.integrated, b.integrated)})
        wide, slsqp = c.get("redplan-slsqp-step"), c.get("per-sample-slsqp")
        if wide and slsqp:  # the same problem as SLSQP's: redplan allowed SLSQP's largest step
            out["ratios"].append({"case": c.name, "N": c.N, "baseline": "per-sample-slsqp (redplan at its step)",
                                  "speedup": _ratio(slsqp.time, wide.time),
                                  "speedup_best": _ratio(slsqp.spread[0], wide.spread[0]),
                                  "objective_ratio": _ratio(wide.integrated, slsqp.integrated)})
        glob, dp = c.get("redplan-global"), c.get("dp-reference")
        if glob and dp:
            out["ratios"].append({"case": c.name, "N": c.N, "baseline": "dp-reference (global search)",
                                  "speedup": _ratio(dp.time, glob.time),
                                  "objective_ratio": _ratio(glob.integrated, dp.integrated)})
    pts = [(c.N, c.need("redplan").time) for c in cases if c.name == "patent-3.2" and c.get("redplan")]
    if len(pts) >= 2:
        N, T = np.array(pts, dtype=float).T
        slope = float(np.polyfit(np.log(N), np.log(T), 1)[0])
        out["scaling"] = {"case": "patent-3.2", "N": N.tolist(), "time_s": T.tolist(), "exponent": slope}
    return out


def markdown(rep: dict[str, Any]) -> str:
    lines = ["# redplan bench", "",
             f"{'Quick' if rep['quick'] else 'Full'} run, at least {rep['repeats']} repeat(s) (fast methods until "
             f"{MIN_TOTAL_S:g} s of runs, at most {MAX_RUNS}; the count is in the JSON), median wall time "
             f"(min-max); {rep['machine']}, Python {rep['python']}; total {rep['wall_time_s']:.0f} s. "
             "Produced by `redplan bench"
             + (" --quick" if rep["quick"] else "") + " --json ... --markdown ...`.", "",
             "redplan times are plans of a problem planned before (its CasADi functions, NLPs and solvers "
             "built); the first plan of a freshly built problem, which builds them, is listed as `first plan`. "
             + ("Per-sample functions compiled to C (`REDPLAN_COMPILE`, cached on disk)."
                if rep.get("compiled") else "Per-sample functions in CasADi's virtual machine (no C compiler)."),
             "",
             "Integrated criterion: sum_k L(q_k) of the gravity criterion; residual: worst relative "
             "stationarity residual (samples held by joint limits excluded); step: largest joint step "
             "between neighbouring samples.", ""]
    for c in rep["cases"]:
        lines += [f"## {c['name']}, N = {c['N']} (n = {c['n']}, m = {c['m']})", "",
                  "| method | time [s] | integrated criterion | task error | residual | max step [deg] | "
                  "iterations | note |", "|---|---|---|---|---|---|---|---|"]
        for r in c["results"]:
            lines.append(f"| {r['method']} | {r['time_median']:.4g} ({r['time_min']:.3g}-{r['time_max']:.3g}) | "
                         f"{r['integrated']:.8g} | {r['task_error']:.2g} | {r['residual']:.2g} | "
                         f"{r['max_step_deg']:.3g} | {r['iterations'] if r['iterations'] is not None else ''} | "
                         f"{r['note']} |")
        red = next((r for r in c["results"] if r["method"] == "redplan"), None)
        if red and red["stages"]:
            st = ", ".join(f"{k} {v:.3g} s" for k, v in red["stages"].items() if k != "total")
            lines += ["", f"redplan stages (median): {st}."]
        firsts = [f"{r['method']} {r['first_time']:.3g} s" for r in c["results"] if r.get("first_time") is not None]
        if firsts:
            lines += ["", f"First plan (building the problem's functions): {', '.join(firsts)}."]
        lines.append("")
    lines += ["## Ratios (redplan vs baseline, same process, same problem)", "",
              "Side by side: the median, over the baseline's runs, of its run time over that of the redplan "
              "plan run right after it (the figure to quote: the machine changes speed over seconds). "
              "Medians: the ratio of the two methods' median times, measured one after the other.", "",
              "| case | N | baseline | speed-up, side by side | speed-up (medians) | speed-up, fastest runs | "
              "speed-up, redplan's first plan | objective ratio (redplan / baseline) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rep["ratios"]:
        lines.append(f"| {r['case']} | {r['N']} | {r['baseline']} | {r.get('speedup_paired', float('nan')):.3g} | "
                     f"{r['speedup']:.3g} | {r.get('speedup_best', float('nan')):.3g} | "
                     f"{r.get('speedup_first_plan', float('nan')):.3g} | {r['objective_ratio']:.6f} |")
    if rep["scaling"]:
        s = rep["scaling"]
        lines += ["", f"## Scaling ({s['case']})", "",
                  "| N | redplan time [s] |", "|---|---|",
                  *[f"| {int(n)} | {t:.4g} |" for n, t in zip(s["N"], s["time_s"], strict=True)],
                  "", f"Fitted exponent (log time vs log N): **{s['exponent']:.3f}**."]
    for key, section in _SECTIONS.items():
        if key in rep:
            lines += ["", section()(rep[key])]
    return "\n".join(lines) + "\n"


def _timing_section() -> Callable[[Any], str]:
    from planner.studies.timing_modes import timing_markdown

    return timing_markdown


def _tolerance_section() -> Callable[[Any], str]:
    from planner.studies.tolerance_bench import tolerance_markdown

    return tolerance_markdown


def _program_section() -> Callable[[Any], str]:
    from planner.studies.program_bench import program_markdown

    return program_markdown


# the optional parts of the report (key -> its markdown, imported where the part was measured)
_SECTIONS: dict[str, Callable[[], Callable[[Any], str]]] = {
    "end_to_end": lambda: end_to_end_markdown, "timing_modes": _timing_section, "tolerance": _tolerance_section,
    "program": _program_section}


def write_outputs(rep: dict[str, Any], json_path: Path | None, md_path: Path | None) -> list[Path]:
    out = []
    if json_path:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(rep, indent=2, default=float))
        out.append(json_path)
    if md_path:
        md_path.parent.mkdir(parents=True, exist_ok=True)
        md_path.write_text(markdown(rep))
        out.append(md_path)
    return out
