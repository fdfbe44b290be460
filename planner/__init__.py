"""redplan: offline configuration-control motion planning for redundant arms.

Scripting (the `redplan` command does the same from the command line)::

    from planner import load_problem, plan, time_plan, write_plan

    problem = load_problem("problems/patent/case_3_2_gravity.yaml")
    result = plan(problem)                 # PlanResult: Q, status, notes, diagnostics
    timed = time_plan(result)              # TimedTrajectory (TOPP-RA)
    write_plan("out/case_3_2.h5", result, timed)

Errors are `PlannerError` subclasses: `InputError` (bad input, the field named),
`PlanningError` (no plan exists; the sample named).
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> module; imported on first use (PEP 562), so that `import planner.errors`, which
# the command line does first, does not load CasADi, Pinocchio and TOPP-RA
_EXPORTS = {
    "CATALOGUE": "planner.criteria", "Criterion": "planner.criteria", "make_criterion": "planner.criteria",
    "Note": "planner.diagnostics", "NoteKind": "planner.diagnostics", "PlanResult": "planner.diagnostics",
    "PlanStatus": "planner.diagnostics",
    "InputError": "planner.errors", "PlannerError": "planner.errors", "PlanningError": "planner.errors",
    "load_problem": "planner.task.load", "run": "planner.api",
    "write_plan": "planner.io.hdf5", "PlanFile": "planner.io.planfile", "read_plan": "planner.io.planfile",
    "export_plan": "planner.io.exporters", "view_plan": "planner.io.viewer",
    "Planner": "planner.planning", "plan": "planner.planning", "PlanSettings": "planner.planning",
    "PIPELINES": "planner.planning", "run_pipeline": "planner.planning", "plan_summary": "planner.io.summary",
    "Problem": "planner.task.problem",
    "TimedTrajectory": "planner.timing", "time_plan": "planner.timing",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'planner' has no attribute {name!r}; public names: {', '.join(__all__)}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
