"""Step `accept`: the solve stages' path stands, or the continuation is kept, or planning fails.

A solution that failed or misses the path (task error above `tolerances.TASK`) is
replaced by the continuation where that meets the task under the stationarity
method, unless the continuation jumps further than max_step (`StepBoundError`); a
solution that misses the path by more than `tolerances.UNREACHABLE` with no such
continuation is a `SolverError`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import SolverError, StepBoundError
from planner.planning.state import Run, Solution, Stepped
from planner.solve.windows import joint_steps


def accept(sol: Solution, run: Run) -> Stepped:
    planner, branch, nlp = sol.planner, sol.need_branch(), sol.need_nlp()
    pr = planner.problem
    e_cont = sol.continuation_error
    assert e_cont is not None
    e = e_cont if nlp.Q is branch.cont.Q else planner.task_error(nlp.Q)
    if nlp.success and e.max() <= tolerances.TASK:
        return Stepped(dataclasses.replace(sol, task_error=e))
    meets_task = bool(e_cont.max() <= tolerances.TASK)
    if meets_task and pr.options.method == "stationarity":
        note = Note(NoteKind.NLP_FAILED, f"{sol.failure_name} NLP ended with {nlp.status}; kept the continuation "
                    "solution", (), {"status": nlp.status, "nlp": sol.failure_name})
        _check_steps(sol, nlp.status)
        kept = dataclasses.replace(nlp, Q=branch.cont.Q)
        return Stepped(dataclasses.replace(sol, nlp=kept, task_error=e_cont), (note,))
    if e.max() > tolerances.UNREACHABLE:
        k = int(np.argmax(e))
        raise SolverError(f"the whole-path NLP failed ({nlp.status}); task error {e[k]:.3g} (m or rad)",
                          status=nlp.status, sample=k, time=float(pr.samples.t[k]))
    return Stepped(dataclasses.replace(sol, task_error=e))


def _check_steps(sol: Solution, status: str) -> None:
    """The continuation kept must not jump further than max_step."""
    pr, Q = sol.problem, sol.need_branch().cont.Q
    steps = joint_steps(Q)
    over = np.flatnonzero(steps > pr.options.max_step * (1 + tolerances.STEP_RTOL))
    if over.size:
        raise StepBoundError(
            f"the joint path jumps by up to {np.degrees(steps.max()):.3g} deg between samples, above "
            f"redundancy.max_step ({np.degrees(pr.options.max_step):.3g} deg), after samples "
            f"{sample_ranges(over.tolist())}, and the {sol.failure_name} NLP could not spread the jump ({status}); "
            "raise redundancy.max_step or change the path",
            samples=over.tolist(), max_step=pr.options.max_step, largest=float(steps.max()),
            sample=int(over[0]), time=float(pr.samples.t[over[0]]))
