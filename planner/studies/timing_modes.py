"""`redplan bench --timing`: each process-timing mode against plain TOPP-RA on the same plan.

Every task is planned once; its plan is then timed under each mode (the task's `timing` with
the mode's keys added), `repeats` times, in this process. Reported: the median time of the
time law alone, its duration, and the time over plain TOPP-RA's.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planner.planning import plan
from planner.task.load import load_problem
from planner.timing import time_plan

ROOT = Path(__file__).resolve().parents[2]
TASKS = (("panda pose line", ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", 200),
         ("panda pose line", ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml", 1000),
         ("xarm7 circle", ROOT / "problems" / "robots" / "xarm7_circle_gravity.yaml", 150))
MODES: dict[str, dict[str, Any]] = {
    "toppra": {},
    "tcp_speed": {"tcp_speed": 0.2},
    "tcp_acceleration": {"tcp_acceleration": 0.5},
    "feed": {"feed": 0.1},
    "duration": {"duration": 6.0},
    "jerk_limit": {"jerk_limit": [50.0] * 7},
    "all at once": {"tcp_speed": 0.2, "tcp_acceleration": 0.5, "tcp_angular_speed": 20.0, "feed": 0.1,
                    "jerk_limit": [50.0] * 7},
}


def run_timing_modes(repeats: int = 3, progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    rows = []
    for name, path, samples in TASKS:
        problem = load_problem(path, samples=samples)
        result = plan(problem)
        base = None
        for mode, keys in MODES.items():
            if progress:
                progress(f"timing {name} N={samples}: {mode}")
            timing = problem.task.timing.model_copy(update=keys)
            task = problem.task.model_copy(update={"timing": timing})
            timed_result = dataclasses.replace(result, problem=dataclasses.replace(problem, task=task))
            times, duration = [], float("nan")
            for _ in range(repeats):
                t0 = time.perf_counter()
                timed = time_plan(timed_result)
                times.append(time.perf_counter() - t0)
                duration = timed.duration if timed is not None else float("nan")
            median = statistics.median(times)
            base = median if mode == "toppra" else base
            rows.append({"task": name, "samples": samples, "mode": mode, "time_s": median, "duration_s": duration,
                         "vs_toppra": median / base if base else float("nan")})
    return rows


def timing_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["## Timing modes (the time law alone, on one plan; median of the repeats)", "",
             "| task | N | mode | time [s] | x plain TOPP-RA | trajectory duration [s] |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['task']} | {r['samples']} | {r['mode']} | {r['time_s']:.3g} | {r['vs_toppra']:.3g} | "
              f"{r['duration_s']:.4g} |" for r in rows]
    return "\n".join(lines) + "\n"
