"""Step `report`: the plan's per-sample diagnostics, its fallback samples and status
(`planner.diagnostics.diagnose`)."""

from __future__ import annotations

import dataclasses
import time

from planner.diagnostics import Solved, diagnose
from planner.planning.state import Run, Solution, Stepped


def report(sol: Solution, run: Run) -> Stepped:
    planner, branch, nlp = sol.planner, sol.need_branch(), sol.need_nlp()
    assert sol.task_error is not None
    form = planner.formulation
    solved = Solved(nlp.Q, sol.task_error, nlp, nlp.integrals, branch.cont, branch.fallback,
                    list(branch.held_by_obstacle), list(branch.held_by_tolerance))
    t0 = time.perf_counter()
    notes: list = []
    result = diagnose(planner.problem, form.stationarity if form.has_L else None, form.form,
                      planner.problem.options.method, solved, sol.times, notes)
    sol.times.report = time.perf_counter() - t0
    return Stepped(dataclasses.replace(sol, result=result), tuple(notes))
