"""Step `verify`: the plan's clearance measured on the collision geometry itself; a plan that
comes closer than the margin is not returned (`planner.diagnostics.checked_clearance`)."""

from __future__ import annotations

import dataclasses

from planner.diagnostics import checked_clearance
from planner.planning.state import Run, Solution, Stepped


def verify(sol: Solution, run: Run) -> Stepped:
    return Stepped(dataclasses.replace(sol, result=checked_clearance(sol.need_result())))
