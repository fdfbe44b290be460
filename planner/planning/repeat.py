"""Step `repeat`: `path.repeat: k` — the first run planned through the pipeline, then run k
times; it must end where it starts."""

from __future__ import annotations

import dataclasses

from planner import tolerances
from planner.diagnostics import repeated
from planner.errors import PlanningError
from planner.planning.state import Run, Solution, Stepped


def repeat(sol: Solution, run: Run) -> Stepped:
    pr = sol.problem
    one = run.plan(sol.planner.first_cycle, run.settings, run.progress)
    err = one.cyclic_error
    if err is None or err > tolerances.CYCLIC:
        raise PlanningError(f"path.repeat: the plan of one run ends {err:.3g} (|q_N - q_0|, rad) from where it "
                            "starts, so it cannot be run again; set redundancy.cyclic: true",
                            sample=len(one.Q) - 1, time=float(one.problem.samples.t[-1]))
    result = repeated(one, pr, pr.options.repeat)
    return Stepped(dataclasses.replace(sol, result=result, notes=tuple(result.notes)))
