"""Exact against tolerant: a tolerance task planned as written and with its rows exact.

With every row exact a 6-joint arm's 6-D pose has no redundancy; the exact twin of such a
task keeps the twist within +-1 deg (`NEAR_EXACT_TWIST`) instead. Both plans are timed in
process (the start search's disk cache off), and their top objectives summed over the samples.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from planner.errors import InputError
from planner.planning import plan
from planner.task.load import load_problem
from planner.task.schema import TaskFile, Tolerance

NEAR_EXACT_TWIST = (-1.0, 1.0)  # deg: the exact twin's twist where the exact pose leaves no redundancy


class ExactAgainstTolerant(NamedTuple):
    exact: float  # the exact plan's top objective summed over the samples
    tolerant: float  # the tolerant plan's
    exact_seconds: float
    tolerant_seconds: float
    twin: str  # what the exact twin holds

    def sentence(self) -> str:
        change = 100 * (self.tolerant - self.exact) / max(abs(self.exact), 1e-300)
        return (f"summed objective {self.tolerant:.6g} against {self.exact:.6g} with {self.twin} ({change:+.3g} %); "
                f"plan {self.tolerant_seconds:.3g} s against {self.exact_seconds:.3g} s")


def _cold(task: TaskFile) -> TaskFile:
    return task.model_copy(update={"initial": task.initial.model_copy(update={"reuse": False})})


def _exact(task: TaskFile) -> TaskFile:
    return _cold(task.model_copy(update={"path": task.path.model_copy(update={"tolerance": None})}))


def _near_exact(task: TaskFile) -> TaskFile:
    twist = Tolerance(about_axis=NEAR_EXACT_TWIST)
    return _cold(task.model_copy(update={"path": task.path.model_copy(update={"tolerance": twist})}))


def exact_against_tolerant(task_path: Path, samples: int | None = None) -> ExactAgainstTolerant:
    """Plan `task_path` as written and exact (module docstring), with `samples` path samples
    (default: the task's)."""
    loaded = load_problem(task_path, samples=samples, overrides=_cold)
    t0 = time.perf_counter()
    tol = plan(loaded)
    t_tol = time.perf_counter() - t0
    try:
        exact_pr, twin = load_problem(task_path, samples=samples, overrides=_exact), "every row exact"
    except InputError:
        exact_pr, twin = load_problem(task_path, samples=samples, overrides=_near_exact), "the twist within +-1 deg"
    t0 = time.perf_counter()
    exact = plan(exact_pr)
    t_exact = time.perf_counter() - t0

    def summed(Q: np.ndarray) -> float:
        """The top level's objective (sum of w_i L_i / scale_i, max-sense terms negated) summed over
        the samples, in the scales of the task as loaded (the same for both plans)."""
        return float(sum(np.sum(t.sign * t.weight * t.bound.values(Q) / t.scale) for t in loaded.levels[0].objectives))

    return ExactAgainstTolerant(summed(exact.Q), summed(tol.Q), t_exact, t_tol, twin)
