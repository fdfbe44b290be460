"""The timed trajectory between path samples against the tolerance region.

Between two samples the trajectory follows the joint path's natural cubic spline over s (the curve
TOPP-RA times), and the task frame there is off its exact rows by the chordal error that
every sampled path has. The region is held there too when its excess (how far the frame lies
outside it) is at most that chordal error or `tolerances.TRAJECTORY_REGION`, whichever is
larger (as the clearance may dip `tolerances.TRAJECTORY_CLEARANCE` inside the margin): measured
at the quarter points of every step, against the path's own targets there."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.diagnostics import PlanResult
from planner.numerics.spline import natural_cubic_spline
from planner.solve.constraints import ToleranceBounds

BETWEEN = 4  # points per step the trajectory is measured at (the samples themselves included)


class Excursion(NamedTuple):
    """Where the trajectory leaves the region between samples by more than its chordal slack."""

    excess: float  # m|rad: the largest distance outside the region between samples
    chord: float  # m|rad: the exact rows' largest chordal error between samples
    time: float  # s: the path time of the largest excess


def region_excursion(result: PlanResult) -> Excursion | None:
    """The excursion of `result`'s joint path out of its tolerance region between samples
    (module docstring); None where it stays within its chordal slack, or the path has no region."""
    pr = result.problem
    if pr.taskspace.region is None or pr.samples.N < 2:
        return None
    N = pr.samples.N
    fine = pr.resampled(BETWEEN * (N - 1) + 1)
    Qf = natural_cubic_spline(pr.samples.s, result.Q)(fine.samples.s)
    between = np.arange(len(Qf)) % BETWEEN != 0
    excess = np.maximum(-ToleranceBounds(fine).values(Qf).min(axis=1, initial=np.inf), 0.0)[between]
    e_pos, e_rot = fine.task_errors(Qf)
    chord = float(np.maximum(e_pos, e_rot)[between].max(initial=0.0))
    k = int(np.argmax(excess))
    if excess[k] <= max(chord, tolerances.TRAJECTORY_REGION):
        return None
    return Excursion(float(excess[k]), chord, float(fine.samples.t[np.flatnonzero(between)[k]]))
