"""A row of `results/README.md`'s problem table and the number formats that keep the page the
same on every machine."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ProblemRow:
    group: str
    name: str
    robot: str
    criteria: str
    status: str
    task_error: str
    residual: str
    duration: str
    start: str
    end: str
    fallback: str
    notes: list[str]
    figure: str
    page: str = ""  # the 3-D viewer page (redplan view)
    page_bytes: int = 0
    cyclic: str = "-"  # |q_N - q_0| of a closed path [rad]
    integral: float = float("nan")  # the top criterion summed over the samples
    obstacles: str = ""  # with an environment: the obstacle-free plan's clearance next to this plan's
    tolerance: str = ""  # with a tolerance region: the exact plan's numbers next to this plan's
    program: str = ""  # a program: its runs, joint moves and clearance along the whole trajectory

    def cells(self) -> list[str]:
        return [f"`{self.group}/{self.name}`", self.robot, self.criteria, self.status, self.task_error,
                self.residual, self.duration, self.start, self.end, self.fallback, self.cyclic]


HEADER = ["problem", "robot", "criteria (priority order)", "status", "task error", "residual", "duration [s]",
          "criterion at start", "criterion at end", "fallback samples", "cyclic error [rad]"]


def bound(x: float) -> str:
    """A tiny value as a stable bound (< 1e-12, < 1e-10, ...) or with two digits."""
    for b in (1e-12, 1e-10, 1e-9, 1e-8):
        if x < b:
            return f"< {b:.0e}"
    return f"{x:.2g}"


def sig(x: float, n: int = 5) -> str:
    if abs(x) < 1e-12:  # zero up to rounding: print the bound, not the noise
        return "< 1e-12"
    # avoid -0 and rounding noise in the last digits
    v = float(f"{x:.{n}g}")
    return f"{v:.{n}g}"
