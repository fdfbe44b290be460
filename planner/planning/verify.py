"""Step `verify`: the plan's clearance measured on the collision geometry itself; a plan that
comes closer than the margin is not returned (`planner.diagnostics.checked_clearance`)."""

from __future__ import annotations

import dataclasses

from planner.diagnostics import checked_clearance
from planner.planning.state import Run, Solution, Stepped


def verify(sol: Solution, run: Run) -> Stepped:
    # the check's message names what the obstacle pass gave up (the plan's notes so far)
    checked = checked_clearance(dataclasses.replace(sol.need_result(), notes=list(sol.notes)))
    return Stepped(dataclasses.replace(sol, result=dataclasses.replace(checked, notes=sol.need_result().notes)))
