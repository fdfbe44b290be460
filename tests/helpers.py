"""Task dictionaries shared by the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.task.problem import build_problem
from planner.task.schema import load_task, parse_task

ROOT = Path(__file__).resolve().parents[1]
PATENT = ROOT / "problems" / "patent"


def patent(case: str, **path_updates):
    """Problem of a patent case file, optionally with path keys replaced."""
    f = next(PATENT.glob(f"case_{case}_*.yaml"))
    task, text = load_task(f)
    if path_updates:
        task = task.model_copy(update={"path": task.path.model_copy(update=path_updates)})
    return build_problem(task, text, f.parent)


def planar_task(**over):
    d = {
        "robot": {"model": "planar3r", "joint_coordinates": "absolute"},
        "path": {"coordinates": ["x", "y"], "time": [0, 4], "samples": 60,
                 "line": {"start": [1.2, 0.6], "end": [1.8, -0.6]}},
        "initial": "optimal",
        "redundancy": {"tasks": [{"criterion": "gravity"}]},
        "timing": {"method": "none"},
    }
    for k, v in over.items():
        d[k] = v
    return d


def problem_from(d: dict):
    return build_problem(parse_task(d))


def planar_tip(th: np.ndarray) -> np.ndarray:
    return np.array([np.cos(th).sum(), np.sin(th).sum()])
