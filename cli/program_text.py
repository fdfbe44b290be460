"""What `redplan plan` prints for a program: its runs, its segments with their times, the
trajectory's use of its limits, its notes."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.diagnostics import NoteKind


def program_lines(out: Any) -> list[str]:
    """The summary lines of a `ProgramOutcome`."""
    program = out.plan.program
    pl, tm = out.plan, out.timed
    total = sum(r.times.total for r in pl.results)
    lines = [f"program {program.name}: {len(pl.runs)} runs, {len(pl.moves)} joint moves ({total:.2f} s planning), "
             f"worst task error {max(r.worst_task_error for r in pl.results):.2e} m|rad"]
    for i, row in enumerate(pl.rows):
        at = np.flatnonzero(out.rows == i) if out.rows is not None and tm is not None else np.zeros(0, int)
        when = f", t {tm.t[at[0]]:.3f}-{tm.t[at[-1]]:.3f} s" if at.size and tm is not None else ""
        where = f"samples {row.path_first}-{row.path_last}" if row.path_first >= 0 else "joint space"
        lines.append(f"  {row.name} ({row.kind}): {where}{when}")
    if tm is not None:
        lines.append(f"  trajectory {tm.duration:.3f} s ({tm.method}), peak torque ratio {tm.peak_torque_ratio:.3f}, "
                     f"velocity {tm.usage['velocity']:.3f}, acceleration {tm.usage['acceleration']:.3f}"
                     + (f", smallest clearance {float(tm.clearance.min()):.4f} m" if tm.clearance is not None else ""))
    notes = [*pl.notes, *(tm.notes if tm else [])]
    retries = [n for n in notes if n.kind == NoteKind.TIMING_RETRY]
    lines += [f"  note: {n}" for n in notes if n.kind != NoteKind.TIMING_RETRY]
    if retries:
        lines.append(f"  note: {len(retries)} time laws were solved again after their verification (redplan inspect)")
    lines.append(f"  written {out.output}")
    if out.figure:
        lines.append(f"  figure {out.figure}")
    return lines
