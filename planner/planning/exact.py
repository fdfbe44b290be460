"""Step `exact`: the samples a clearance constraint holds, solved on the exact distance.

The obstacle pass keeps a cover of the links clear (`planner.model.cover`), so where it
holds a sample the link itself keeps the margin plus the cover's slack. For one level
solved by stationarity with a free direction (where the continuation follows the
constraint), every held sample is solved again on the exact distance of its nearest
pair (`planner.solve.exact_clearance`): the clearance kept is the margin, and the
criterion is what the exact geometry allows. Samples the exact constraint does not
hold are solved free; samples the polish cannot improve keep the cover's solution. A
note gives the counts and the slack before and after.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.planning.follow import follows_constraint
from planner.planning.state import Run, Solution, Stepped
from planner.solve.exact_clearance import Polished, PolishSettings, polish_held


def exact(sol: Solution, run: Run) -> Stepped:
    planner, branch, nlp = sol.planner, sol.branch, sol.nlp
    pr = planner.problem
    if (pr.scene is None or branch is None or nlp is None or not nlp.success or not branch.held_by_obstacle
            or not follows_constraint(planner)):
        return Stepped(sol)
    t0 = time.perf_counter()
    fixed = frozenset({0}) if pr.q_start is not None else frozenset()
    settings = PolishSettings(pr.margin, planner.joint_limits.bounds, pr.options.max_step, fixed)
    done = polish_held(planner.solver.kkt, pr.scene, nlp.Q, pr.params, branch.held_by_obstacle, settings)
    sol.times.solve += time.perf_counter() - t0
    if not done.held and not done.released:
        return Stepped(sol, (_note(done),))
    new_branch = dataclasses.replace(branch, held_by_obstacle=sorted(done.held + done.kept))
    return Stepped(dataclasses.replace(sol, nlp=planner.with_integrals(nlp, done.Q), branch=new_branch),
                   (_note(done),))


def _note(done: Polished) -> Note:
    text = (f"{len(done.held)} sample(s) held by a clearance constraint on the exact distance "
            f"(largest clearance over the margin {_mm(done.slack)} mm before, {_mm(done.after)} mm after)")
    if done.released:
        text += f"; the exact constraint does not hold {sample_ranges(done.released)} (solved free)"
    if done.kept:
        text += f"; {sample_ranges(done.kept)} keep the cover's solution"
    data = {"polished": len(done.held), "released": len(done.released), "kept": len(done.kept),
            "slack_before": float(done.slack.max(initial=0.0)), "slack_after": float(done.after.max(initial=0.0))}
    return Note(NoteKind.EXACT_CLEARANCE, text, tuple(done.held), data)


def _mm(values: np.ndarray) -> str:
    return f"{1e3 * float(values.max(initial=0.0)):.3g}"
