"""Samples held by a clearance constraint, polished on the exact distance.

The avoidance rows are distances of a cover that contains the links: where they hold
a sample, the exact clearance there is the margin plus the cover's slack. Each such
sample is solved again on the exact distance d of its nearest checked pair,
g(q) = d(q) - (margin + `tolerances.EXACT_SPARE`), dg/dq from coal's witness points (`planner.model.witness`), by
Newton's method (full steps from the cover's solution, a few mm away) on the KKT system
the continuation follows a constraint with (`KKTSystem.clear_residual`):

    [dL/dq - C^T mu - nu dg/dq;  c;  g] = 0,   nu >= 0.

The constraint's curvature d2g/dq2 is left out of the Newton matrix (the witness points
of a mesh move from facet to facet, so it has no reliable finite-difference value). With
one free direction the task rows and g fix q (n rows for n joints), so the step in q is
Newton's exactly and only the multipliers lag an iteration; with more free directions
the iteration converges linearly. Where nu comes out negative the exact constraint does
not hold the optimum: the sample is solved free (`KKTSystem.newton`) and taken where it
keeps the margin. A sample changes only where Newton converges, the joint limits and
the step bound to both neighbours hold, every checked pair keeps the margin and the
reduced Hessian is a minimum's; else it keeps the cover's solution, which keeps the
margin with room. A held sample already within `tolerances.EXACT_SLACK` of the margin (the
cover's row is the exact distance there: a planar arm's capsule and a ball) stays as it is.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planner import tolerances
from planner.model.collision import Clearance, CollisionScene
from planner.model.limits import JointBounds
from planner.model.witness import pair_distance, pair_index
from planner.solve.kkt import KKTSystem, Residual2, plain_newton


class Polished(NamedTuple):
    """What `polish_held` made of the held samples."""

    Q: np.ndarray  # N x n: the plan, its polished samples replaced
    held: list[int]  # on the exact constraint (nu >= 0), or at the margin already (`tolerances.EXACT_SLACK`)
    released: list[int]  # solved free: the exact constraint does not hold their optimum
    kept: list[int]  # left as they were (the polish did not apply or failed its checks)
    slack: np.ndarray  # exact clearance less the margin at the held samples before [m]
    after: np.ndarray  # the same after, at `held` and `kept`


class PolishSettings(NamedTuple):
    margin: float  # m
    bounds: JointBounds
    max_step: float  # rad
    fixed: frozenset[int] = frozenset()  # samples that stay (a task's own start)


def polish_held(kkt: KKTSystem, scene: CollisionScene, Q: np.ndarray, P: np.ndarray, held: list[int],
                settings: PolishSettings) -> Polished:
    """The plan Q (N x n, sample parameters P) with each sample of `held` solved on the exact
    clearance (module docstring), in order, each from the sample before's solution where that
    was solved (a continuation along the held stretch); then every changed sample that brings
    a checked pair closer than the margin goes back to the cover's solution, with the changed
    neighbours it would then step too far from."""
    out = Q.copy()
    if not held:
        return Polished(out, [], [], [], np.zeros(0), np.zeros(0))
    whole = scene.clearance(Q)  # the plan's, measured by the obstacle pass
    before_polish = Clearance(whole.distance[held], [whole.pair[k] for k in held])
    exact = before_polish.distance - settings.margin <= tolerances.EXACT_SLACK  # the cover's row is exact there
    solved: dict[int, _Solved] = {}
    before: _Solved | None = None
    for k, name, at_margin in zip(held, before_polish.pair, exact, strict=True):
        if at_margin:
            before = None
            continue
        pair = pair_index(scene, name)
        prev = before if before is not None and before.k == k - 1 else None
        w = None if k in settings.fixed else _solve(kkt, scene, out, P[k], k, pair, settings.margin, prev,
                                                    _trend(prev, solved.get(k - 2)))
        before = w if w is not None and _within(out, k, w.q, settings) else None
        if before is not None:
            out[k] = before.q
            solved[k] = before
    now = _undo_unclear(scene, out, Q, whole, solved, settings)
    at = {k for k, e in zip(held, exact, strict=True) if e}
    on = [k for k in held if (k in solved and solved[k].nu is not None) or k in at]
    kept = [k for k in held if k not in solved and k not in at]
    return Polished(out, on, [k for k in held if k in solved and solved[k].nu is None], kept,
                    before_polish.distance - settings.margin, now.distance[sorted(on + kept)] - settings.margin)


def _undo_unclear(scene: CollisionScene, out: np.ndarray, Q: np.ndarray, whole: Clearance,
                  solved: dict[int, _Solved], settings: PolishSettings) -> Clearance:
    """The changed samples that do not keep the margin (every checked pair, one batched
    measurement) back at Q, and then every changed sample a joint step above max_step from a
    neighbour, until none is. Returns the clearance of the plan `out` (Q's, `whole`, where
    unchanged) and has the scene remember it."""
    changed = sorted(solved)
    measured = scene.clearance(out[changed], remembered=False) if changed else Clearance(np.zeros(0), [])
    dist, pair = whole.distance.copy(), list(whole.pair)
    for k, d, name in zip(changed, measured.distance, measured.pair, strict=True):
        dist[k], pair[k] = d, name
    bad = [k for k in changed if dist[k] < settings.margin - tolerances.TASK]
    while bad:
        for k in bad:
            out[k] = Q[k]
            dist[k], pair[k] = whole.distance[k], whole.pair[k]
            solved.pop(k)
        bad = [k for k in sorted(solved) if not _within(out, k, out[k], settings)]
    now = Clearance(dist, pair)
    scene.remember(out, now)
    return now


class _Solved(NamedTuple):
    k: int
    q: np.ndarray
    w: np.ndarray  # [q; mu] free, [q; mu; nu] on the constraint
    nu: float | None  # None: solved free


def _exact_row(scene: CollisionScene, pair: int, margin: float, n: int) -> Residual2:
    def g(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        d = pair_distance(scene, q, pair)
        return d.distance - margin, d.gradient, np.zeros((n, n))

    return g


def _trend(before: _Solved | None, two_back: _Solved | None) -> np.ndarray | None:
    """The constrained start extrapolated from the two samples before (the one before alone,
    where the other is not on the constraint); None where the sample before is not on it."""
    if before is None or before.nu is None:
        return None
    if two_back is None or two_back.nu is None or two_back.k != before.k - 1:
        return before.w
    return 2.0 * before.w - two_back.w


def _solve(kkt: KKTSystem, scene: CollisionScene, Q: np.ndarray, p: np.ndarray, k: int, pair: int, margin: float,
           before: _Solved | None, trend: np.ndarray | None) -> _Solved | None:
    """Sample k on the exact constraint of `pair` (from `trend`, the samples before's solutions
    on it, else from the cover's), or free where that lets go or fails and the free optimum
    (from the sample before's, else the cover's) keeps the margin from `pair`."""
    n = kkt.n
    q, q_prev = Q[k], Q[max(k - 1, 0)]
    g = _exact_row(scene, pair, margin + tolerances.EXACT_SPARE, n)
    starts = [] if trend is None else [lambda: trend]
    starts.append(lambda: _constrained_start(kkt, g, q, p, q_prev))  # made only where needed
    for start in starts:
        w, ok = plain_newton(kkt.clear_residual(p, q_prev, g), start(), tol=tolerances.EXACT_NEWTON)
        if ok and w[-1] >= -tolerances.MULTIPLIER_SIGN:
            if kkt.is_minimum_clear(w, p, g):
                return _Solved(k, w[:n], w, float(w[-1]))
            continue  # not a minimum: from the next start
        if ok:
            break  # the exact constraint lets go
    free_from = before.w[:kkt.z_size] if before is not None else kkt.multipliers(q, p)
    z, ok = kkt.newton(free_from, p, q_prev)
    if not ok or not kkt.is_minimum(z, p) or g(z[:n])[0] < 0.0:
        return None
    return _Solved(k, z[:n], z, None)


def _constrained_start(kkt: KKTSystem, g: Residual2, q: np.ndarray, p: np.ndarray, q_prev: np.ndarray) -> np.ndarray:
    """[q; mu; nu] with the least-squares multipliers of dL/dq = C^T mu + nu dg/dq at q."""
    n = kkt.n
    _, dg, _ = g(q)
    F, Jz = kkt.at(p, q_prev)(np.concatenate([q, np.zeros(kkt.z_size - n)]))
    A = np.hstack([-Jz[:n, n:], dg[:, None]])  # [C^T, dg]
    return np.concatenate([q, np.linalg.lstsq(A, F[:n], rcond=None)[0]])


def _within(Q: np.ndarray, k: int, q: np.ndarray, settings: PolishSettings) -> bool:
    """q at sample k within the joint limits and the step bound to both neighbours of Q."""
    if not bool(settings.bounds.contains(q)):
        return False
    near = Q[[j for j in (k - 1, k + 1) if 0 <= j < len(Q)]]
    return not len(near) or bool(np.abs(near - q).max() <= settings.max_step * (1 + tolerances.STEP_RTOL))
