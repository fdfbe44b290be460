"""What the obstacle pass's strategies share: the plan to repair and its clearance constraint."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from planner.diagnostics import Note, StageTimes
from planner.model.collision import CoverRows
from planner.planning.planner import Planner, PlanSettings
from planner.planning.state import Branch
from planner.solve.transcription import NLPSolution

GROW = 10  # samples added on both sides of every run of too-close samples


@dataclass(frozen=True)
class ObstaclePass:
    """The plan `nlp` of `branch` that comes closer than the margin at the samples `close`, and
    the clearance constraint (`function` of the cover `rows`, None for a planar arm)."""

    planner: Planner
    branch: Branch
    nlp: NLPSolution
    rows: CoverRows | None
    function: ca.Function
    close: np.ndarray
    settings: PlanSettings
    times: StageTimes
    stopped: list[str] = field(default_factory=list)  # the NLPs Ipopt stopped at their wall-time budget

    def around(self, first: int) -> set[int]:
        """The too-close samples and GROW neighbours on both sides, from sample `first` on."""
        N = len(self.nlp.Q)
        out: set[int] = set()
        for k in self.close.tolist():
            out.update(range(max(first, k - GROW), min(N, k + GROW + 1)))
        return out


@dataclass(frozen=True)
class Avoided:
    """A strategy's repaired plan, the branch with its held samples, and its note."""

    nlp: NLPSolution
    branch: Branch
    note: Note


def with_derivatives(f: ca.Function) -> ca.Function:
    """q -> (g, dg/dq, d2g/dq2) of a one-row function g of q."""
    q = ca.SX.sym("q", f.size1_in(0))
    g = f(q)
    H, dg = ca.hessian(g, q)
    return ca.Function("clearance_d2", [q], [g, dg, H])
