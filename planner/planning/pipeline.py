"""Planning as a pipeline of small registered steps.

Each step takes the current `Solution` and returns a new one with its notes
(`planner.planning.state`); `run_pipeline` runs the steps of a pipeline in order.
A path is planned by `PIPELINES["path"]`:

1. `start`: the given start, or the top criterion's optima at s_0 (among obstacles,
   those that keep the margin), best first;
2. `branch`: continuation along the path from the start (the global branch search
   under `search: global`); from optima, the fold rule picks the branch, and the
   problem is rebound to its start;
3. `solve`: the first solve stage that applies: `square` (nothing to solve),
   `windows` (the samples around joint steps above max_step), `whole-path`
   (level by level);
4. `tolerance`: the path's tolerance region, its bounds active where the plan
   would leave it;
5. `cycle`: `redundancy.cyclic` closes a closed path's plan;
6. `obstacles`: clearance constraints where the plan comes too close;
7. `exact`: the samples a clearance constraint holds, solved on the exact distance;
8. `tolerance_held`: the samples a bound of the tolerance region holds;
9. `accept`: the solution stands, or the continuation is kept, or planning fails;
10. `report`: per-sample diagnostics, fallback samples and status;
11. `compare`: a costly detour, or a branch that cannot keep the margin (one free
    direction), weighed against the global branch search;
12. `verify`: the clearance measured on the collision geometry.

A repeated path (`path.repeat: k`) is planned by `PIPELINES["repeated"]`:
`repeat` (its first run through the path pipeline, run k times), then `verify`.
"""

from __future__ import annotations

import dataclasses

from planner.diagnostics import PlanResult
from planner.errors import UnknownNameError
from planner.planning.accept import accept
from planner.planning.branch import branch
from planner.planning.compare import compare
from planner.planning.cycle import cycle
from planner.planning.exact import exact
from planner.planning.obstacles import obstacles
from planner.planning.planner import Planner, PlanSettings, Progress, planner_for
from planner.planning.repeat import repeat
from planner.planning.report import report
from planner.planning.solve import solve
from planner.planning.start import start
from planner.planning.state import Run, Solution, Step
from planner.planning.tolerance import held, tolerance
from planner.planning.verify import verify
from planner.task.problem import Problem

STEPS: dict[str, Step] = {}


def register_step(name: str, step: Step) -> None:
    """Make `step` available to pipelines under `name`."""
    STEPS[name] = step


for _name, _step in (("start", start), ("branch", branch), ("solve", solve), ("tolerance", tolerance),
                     ("cycle", cycle), ("obstacles", obstacles), ("accept", accept), ("report", report),
                     ("compare", compare), ("verify", verify), ("repeat", repeat), ("tolerance_held", held),
                     ("exact", exact)):
    register_step(_name, _step)

PIPELINES: dict[str, tuple[str, ...]] = {
    "path": ("start", "branch", "solve", "tolerance", "cycle", "obstacles", "exact", "tolerance_held", "accept",
             "report", "compare", "verify"),
    "repeated": ("repeat", "verify"),
}


def pipeline_of(problem: Problem) -> tuple[str, ...]:
    """The steps that plan `problem`, in order."""
    return PIPELINES["repeated" if problem.options.repeat > 1 else "path"]


def run_pipeline(planner: Planner, settings: PlanSettings, progress: Progress | None = None) -> PlanResult:
    """The plan of `planner`'s problem: every step of its pipeline in order, the notes of each
    appended to the solution's."""
    run = Run(settings, progress, run_pipeline)
    sol = Solution(origin=planner, planner=planner)
    for name in pipeline_of(planner.problem):
        if name not in STEPS:
            raise UnknownNameError("pipeline step", name, list(STEPS), field="pipeline")
        out = STEPS[name](sol, run)
        sol = dataclasses.replace(out.solution, notes=out.solution.notes + out.notes)
    return dataclasses.replace(sol.need_result(), notes=list(sol.notes))


def plan(problem: Problem, *, progress: Progress | None = None, verbose: bool = False,
         widen_windows: bool = True) -> PlanResult:
    """Plan `problem` through its pipeline. `progress(stage, done, total)` is called as work
    proceeds. Raises a `PlanningError` subclass when no plan exists (a `StepBoundError` when the
    plan would keep a joint step above max_step); never returns a plan that silently violates a
    constraint."""
    return run_pipeline(planner_for(problem), PlanSettings(verbose, widen_windows), progress)
