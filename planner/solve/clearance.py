"""The plan kept optimal along an active clearance constraint.

Where a plan's configuration would come closer to an obstacle, or to the robot itself,
than the margin, the top criterion is kept optimal on the self-motion manifold among
the configurations that keep it. Sample by sample from the last clear one, Newton's
method solves the KKT system with the clearance g(q) >= 0 active
(`KKTSystem.newton_clear`):

    [dL/dq - C^T mu - nu dg/dq;  c;  g] = 0,   nu >= 0,

g being one smooth row (the smooth minimum of the clearance rows), so that the system
is square for any number of free directions. The plan's own configuration is taken
back where it keeps the clearance again within a joint step of the constrained one
(there nu has come down to 0 and the two branches meet); where nu turns negative
first, the constraint lets go and the continuation goes on from the constrained
configuration. A stretch is lost where Newton's method does not converge, a joint
limit or the step bound would break, or the constrained configuration is not a
minimum on the manifold; the caller solves it otherwise (the window NLP).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.model.limits import JointBounds
from planner.solve.kkt import KKTSystem, Residual2


class ClearanceTrack(NamedTuple):
    """What `follow_clearance` made of a plan."""

    Q: np.ndarray  # N x n: the plan, its stretches that broke the clearance on the constraint
    held: list[int]  # samples on the clearance constraint (nu >= 0)
    multipliers: np.ndarray  # nu at the held samples (criterion units per m)
    lost: int | None  # the first sample no stretch could be followed to (None: every one was)


Resume = Callable[[int, np.ndarray], "np.ndarray | None"]  # (j, q at j - 1) -> the plan from j on, or None


def follow_clearance(kkt: KKTSystem, clearance: Residual2, values: Callable[[np.ndarray], np.ndarray],
                     Q: np.ndarray, P: np.ndarray, bounds: JointBounds, max_step: float,
                     resume: Resume, *, movable_start: bool = False) -> ClearanceTrack:
    """The plan Q (N x n, sample parameters P) with every stretch where g = `values`(Q) < 0
    followed along g = 0; `clearance`: q -> (g, dg/dq, d2g/dq2). Where nu turns negative the
    constraint lets go: the plan from there on is `resume`d from the constrained configuration
    (the continuation's), and followed again where it breaks the clearance. The start is the
    caller's (a task's own start) unless `movable_start` (an optimal start: the constrained
    optimum at s_0 where the continuation's start breaks the clearance)."""
    N, n = Q.shape
    out = Q.copy()
    G = values(Q)
    held: list[int] = []
    nus: list[float] = []
    released = -1
    k = 0 if movable_start else 1
    while True:
        bad = np.flatnonzero(G[k:] < 0.0)
        if not bad.size:
            return ClearanceTrack(out, held, np.array(nus), None)
        j = k + int(bad[0])
        if j == released:  # let go and caught again at once: the discretisation decides, not the constraint
            return ClearanceTrack(out, held, np.array(nus), j)
        before = out[max(j - 1, 0)]
        w = np.concatenate([kkt.multipliers(before, P[max(j - 1, 0)]), [0.0]])  # enters with nu = 0
        w_before: np.ndarray | None = None
        while j < N and not (G[j] >= 0.0 and np.abs(out[j] - out[j - 1]).max() <= max_step):
            guess = w if w_before is None else 2.0 * w - w_before
            w_new, ok = kkt.newton_clear(guess, P[j], out[max(j - 1, 0)], clearance)
            q = w_new[:n]
            if ok and w_new[-1] < -tolerances.MULTIPLIER_SIGN:  # the constraint lets go
                tail = resume(j, out[j - 1]) if j > 0 else None
                if tail is None:
                    return ClearanceTrack(out, held, np.array(nus), j)
                out[j:] = tail
                G[j:] = values(out[j:])
                released = j
                break
            if (not ok or not bool(bounds.contains(q))
                    or (j > 0 and np.abs(q - out[j - 1]).max() > max_step * (1 + tolerances.STEP_RTOL))
                    or not kkt.is_minimum_clear(w_new, P[j], clearance)):
                return ClearanceTrack(out, held, np.array(nus), j)
            out[j] = q
            held.append(j)
            nus.append(float(w_new[-1]))
            w_before, w = w, w_new
            j += 1
        if j >= N:
            return ClearanceTrack(out, held, np.array(nus), None)
        k = j
