"""From a task file to a `Problem`: read, validate, build (no planning).

This is all `redplan check` needs, so it imports nothing of the solver, the
timing or the plan files.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from planner.errors import InputError, shown
from planner.task.problem import Problem, build_problem
from planner.task.program import Program, build_program
from planner.task.schema import MAX_SAMPLES, TaskFile, load_task


def load_problem(task_path: str | Path, *, samples: int | None = None,
                 overrides: Callable[[TaskFile], TaskFile] | None = None) -> Problem:
    """Read, validate and build a task file (no planning)."""
    task_path = Path(task_path)
    task, text = load_task(task_path)
    if task.program is not None:
        raise InputError("this task file holds a program: redplan plan and redplan check take it; this command "
                         "takes a task with one path", field="program")
    if samples is not None:
        if not 1 <= samples <= MAX_SAMPLES:
            raise InputError(f"must be between 1 and {MAX_SAMPLES}, got {shown(samples, 40)}", field="--samples")
        task = task.model_copy(update={"path": task.path.model_copy(update={"samples": samples})})
    if overrides is not None:
        task = overrides(task)
    return build_problem(task, text, task_path.resolve().parent)


def load_program(task_path: str | Path, *, samples: int | None = None) -> Program:
    """Read, validate and build a task file that holds a program (no planning)."""
    task_path = Path(task_path)
    task, text = load_task(task_path)
    if task.program is None:
        raise InputError("this task file holds one path, not a program", field="program")
    if samples is not None:
        raise InputError("a program's segments give their own samples (path.samples of each)", field="--samples")
    return build_program(task, text, task_path.resolve().parent)


def holds_program(task_path: str | Path) -> bool:
    """Whether the task file (read and validated) holds a program."""
    return load_task(Path(task_path))[0].program is not None
