"""A program's row of `results/README.md`: the job planned, its figure and 3-D page, and one
sentence on its runs, its joint moves and what the whole trajectory keeps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.diagnostics import sample_ranges
from planner.errors import PlannerError
from planner.io.viewer import view_plan
from planner.program_api import run_program
from planner.studies.result_rows import ProblemRow, bound, sig
from planner.task.load import load_program


def plan_program_problem(task: Path, out_dir: Path, group: str) -> ProblemRow:
    """The `ProblemRow` of a program task."""
    out, fig = out_dir / f"{task.stem}.h5", out_dir / f"{task.stem}.png"
    try:
        o = run_program(task, load_program(task), output=out, plot=fig)
        page = view_plan(out, out_dir / f"{task.stem}.html")
    except PlannerError as exc:
        return ProblemRow(group, task.stem, "?", "?", f"failed: {exc}", "", "", "", "", "", "", [], "")
    pl, tm = o.plan, o.timed
    first = pl.runs[0].problem
    top = first.levels[0].first
    vals = np.concatenate([top.values(r.Q) for r in pl.results])
    fallback = [k + off for r, off in zip(pl.results, pl.offsets, strict=True) for k in r.fallback]
    planned = [m.name for m in pl.moves if m.how == "planned"]
    straight = [m.name for m in pl.moves if m.how == "straight"]
    clear = f"; smallest clearance along the whole trajectory {float(tm.clearance.min()):.4g} m for a margin of " \
            f"{first.margin:g} m" if tm is not None and tm.clearance is not None else ""
    blends = [p.name for run in pl.runs for p in run.pieces if p.blend > 0]
    runs = f"{len(pl.runs)} runs, each planned as one path" if len(pl.runs) > 1 else "one run, planned as one path"
    sentence = (f"{len(pl.rows)} segments in {runs}"
                + (f", blended out of {', '.join(blends)}" if blends else "")
                + (f"; joint moves around the obstacles by RRT-Connect: {', '.join(planned)}" if planned else "")
                + (f"; straight in joint space: {', '.join(straight)}" if straight else "") + clear)
    return ProblemRow(group=group, name=task.stem, robot=first.robot.name,
               criteria="; ".join(f"{lv.priority}: {', '.join(lv.names)}" for lv in first.levels), status=pl.status,
               task_error=bound(max(r.worst_task_error for r in pl.results)),
               residual=bound(max(r.worst_residual for r in pl.results)),
               duration=sig(tm.duration, 4) if tm else "-", start=f"{sig(vals[0])} {top.criterion.unit}",
               end=f"{sig(vals[-1])} {top.criterion.unit}", fallback=sample_ranges(fallback) if fallback else "none",
               notes=[], figure=f"{group}/{fig.name}", page=f"{group}/{page.name}", page_bytes=page.stat().st_size,
               integral=float(vals.sum()), program=sentence)
