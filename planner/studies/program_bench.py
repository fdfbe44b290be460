"""`redplan bench --program`: planning the weld job as one program against planning its seams alone.

The job (`problems/programs/panda_weld_job.yaml`: three seams with approaches and retreats,
four joint moves, a post between the first two seams) is planned and timed in process, as
`redplan plan` does. Each seam alone is the same seam with its approach and retreat as a
program of its own, started at its optimal start. Both with the start searched afresh
(`initial.reuse: false`) and compiled functions, median of the repeats. The job's time is
split into its runs, its joint moves (OMPL among them) and the timing of the whole trajectory.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planner.program_api import plan_and_time_program
from planner.task.program import build_program
from planner.task.schema import Initial, TaskFile, load_task

ROOT = Path(__file__).resolve().parents[2]
TASK = ROOT / "problems" / "programs" / "panda_weld_job.yaml"


def _fresh(task: TaskFile) -> TaskFile:
    return task.model_copy(update={"initial": Initial(**{**task.initial.model_dump(), "reuse": False})})


def seams_alone(task: TaskFile) -> list[tuple[str, TaskFile]]:
    """Every Cartesian segment of the job as a program of its own (its approach and retreat
    with it), started at its optimal start."""
    out = []
    for seg in task.program or []:
        if seg.path is None:
            continue
        alone = task.model_copy(update={"program": [seg], "path": seg.path,
                                        "initial": Initial(optimal=True, reuse=False)})
        out.append((seg.name, alone))
    return out


def _timed_plan(task: TaskFile, text: str, base: Path) -> tuple[float, dict[str, float]]:
    t0 = time.perf_counter()
    planned, _timed, _rows = plan_and_time_program(build_program(task, text, base))
    total = time.perf_counter() - t0
    moves = sum(float(m.data.get("time", 0.0)) for m in planned.moves)
    runs = sum(r.times.total for r in planned.results)
    return total, {"runs": runs, "ompl": moves}


def run_program_bench(repeats: int, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    task, text = load_task(TASK)
    base = TASK.parent
    job = _fresh(task)
    _timed_plan(job, text, base)  # compiles what the job needs once, outside the measurement
    job_times, parts = [], []
    for i in range(repeats):
        if progress:
            progress(f"program: the weld job, repeat {i + 1} of {repeats}")
        t, p = _timed_plan(job, text, base)
        job_times.append(t)
        parts.append(p)
    seams = {}
    for name, alone in seams_alone(task):
        _timed_plan(alone, text, base)
        seams[name] = statistics.median(_timed_plan(alone, text, base)[0] for _ in range(repeats))
    job_s = statistics.median(job_times)
    return {"task": str(TASK.relative_to(ROOT)), "repeats": repeats, "job_s": job_s, "seams_s": seams,
            "sum_seams_s": sum(seams.values()), "ratio": job_s / sum(seams.values()),
            "runs_s": statistics.median(p["runs"] for p in parts),
            "ompl_s": statistics.median(p["ompl"] for p in parts)}


def program_markdown(r: dict[str, Any]) -> str:
    seams = ", ".join(f"{k} {v:.3g} s" for k, v in r["seams_s"].items())
    return "\n".join([
        "## Programs (planning and timing in process; median of the repeats)", "",
        "| task | the job [s] | of which the runs' planning [s] | OMPL [s] | its seams alone [s] | sum [s] | "
        "job / sum |", "|---|---|---|---|---|---|---|",
        f"| {r['task']} | {r['job_s']:.3g} | {r['runs_s']:.3g} | {r['ompl_s']:.3g} | {seams} | "
        f"{r['sum_seams_s']:.3g} | {r['ratio']:.3g} |", ""])
