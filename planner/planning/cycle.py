"""Step `cycle`: `redundancy.cyclic` — a closed path's plan made to end where it starts.

A closed path's plan that does not end where it starts is continued backwards from
its start configuration at the end down to its last window (the middle without
windows): the branch that ends where the plan starts. The window NLP then joins the
two branches over that window, the last sample pinned at the first; the samples that
give way are the fallback samples the report finds.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, cyclic_error
from planner.errors import InputError
from planner.planning.planner import Planner
from planner.planning.state import Run, Solution, Stepped
from planner.solve.windows import joint_steps

CYCLIC_JOIN_HALF_WIDTH = 2  # samples on each side of the middle joined where the plan has no window


def cycle(sol: Solution, run: Run) -> Stepped:
    planner, branch, nlp = sol.planner, sol.need_branch(), sol.need_nlp()
    pr = planner.problem
    err = cyclic_error(pr, nlp.Q)
    if not pr.options.cyclic or err is None or err <= tolerances.CYCLIC or not nlp.success:
        return Stepped(sol)
    if pr.options.method != "stationarity" or len(pr.levels) != 1:
        raise InputError("a cyclic plan needs the stationarity method and one priority level",
                         field="redundancy.cyclic")
    N = len(nlp.Q)
    runs = np.split(np.asarray(branch.windows), np.flatnonzero(np.diff(branch.windows) > 1) + 1)
    half = CYCLIC_JOIN_HALF_WIDTH
    a, b = (int(runs[-1][0]), int(runs[-1][-1])) if branch.windows else (N // 2 - half, N // 2 + half)
    t0 = time.perf_counter()
    Q = nlp.Q.copy()
    Q[a:] = _backward(planner, nlp.Q[0], a)
    Q[-1] = nlp.Q[0]
    free = np.array(sorted((set(branch.free.tolist()) - set(range(b + 1, N))) | set(range(a, b + 1))), dtype=int)
    closed = planner.window_nlp(len(free), run.settings.verbose).solve(Q, free, branch.cont.sides)
    sol.times.solve += time.perf_counter() - t0
    again = cyclic_error(pr, closed.Q)
    ok = (closed.success and bool(planner.task_error(closed.Q).max() <= tolerances.TASK)
          and float(joint_steps(closed.Q).max(initial=0.0)) <= pr.options.max_step * (1 + tolerances.STEP_RTOL))
    text = (f"redundancy.cyclic: samples {a}-{N - 1} follow the branch that ends where the plan starts, joined "
            f"over samples {a}-{b}: cyclic error {err:.3g} -> {again if ok else err:.3g}")
    note = Note(NoteKind.CYCLIC, text + ("" if ok else f" (failed: {closed.status})"), tuple(range(a, N)),
                {"before": err, "after": again if ok else err, "joined": [a, b], "closed": ok})
    if not ok:
        return Stepped(sol, (note,))
    return Stepped(dataclasses.replace(sol, nlp=planner.with_integrals(closed)), (note,))


def _backward(planner: Planner, q_end: np.ndarray, start: int) -> np.ndarray:
    """Samples start..N-1 by continuation from the last one, at q_end, backwards."""
    pr = planner.problem
    sub = pr.take(np.arange(start, pr.samples.N)[::-1])
    return planner.related(sub).continuation(q_end).Q[::-1]
