"""The one-dimensional self-motion manifold through a configuration (r = 1), traced.

Where the task leaves one free direction, the configurations of sample 0 that meet the
constraints c(q) = 0 (n - 1 rows, `Formulation.constraints`) form closed curves on the
torus of the revolute joints. Predictor-corrector continuation by arc
length follows the curve through a seed, STEPS steps of length h in one compiled call:

    t_k    solves [C(q_k); t_{k-1}^T] t = [0; 1], normalised (C = dc/dq; the orientation kept)
    q_k+1  from q_k + h t_k by CORRECTOR_ITERATIONS Newton steps on
           [c(q); t_k^T (q - q_k - h t_k)] = 0 (the hyperplane through the predictor normal to t_k)

A trace that comes back to its seed (modulo whole turns of the revolute joints) has
covered the seed's whole curve: the least objective along it, polished, is the optimum of
that component, to the resolution h (a basin narrower than h can hide between nodes).
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.numerics.codegen import NumpyFunction, compiled_lazily
from planner.solve.formulation import Formulation

STEP = 0.05  # rad|m: arc length between nodes (2-norm in q)
STEPS = 400  # nodes per trace: STEP * STEPS of arc in each direction
CORRECTOR_ITERATIONS = 3  # Newton steps per node (the predictor is O(STEP^2) off the curve)
ON_CURVE = tolerances.ON_CURVE  # max |c| of a node the trace accepts; the trace ends before the first worse one


class TraceKey(NamedTuple):
    steps: int
    step: float


class Trace(NamedTuple):
    """Nodes along the curve through a seed, in order, and whether they close on it."""

    nodes: np.ndarray  # K x n model coordinates, spaced STEP apart along the curve
    closed: bool  # the curve came back to the seed: the nodes cover the whole component (cyclically)
    seed: int = 0  # the seed's row in nodes (0 where closed)

    def arc(self, keep: np.ndarray) -> np.ndarray:
        """The rows of nodes on the run of `keep` (a mask over them) that holds the seed: the
        seed and the nodes reached from it either way before the first one `keep` rejects."""
        K = len(self.nodes)
        out = np.zeros(K, dtype=bool)
        out[self.seed] = True
        for way in (1, -1):
            i = self.seed
            for _ in range(K - 1):
                i += way
                if self.closed:
                    i %= K
                elif not 0 <= i < K:
                    break
                if not keep[i] or out[i]:
                    break
                out[i] = True
        return out


def is_one_dimensional(form: Formulation) -> bool:
    """The per-sample constraints leave exactly one free direction."""
    return form.z_size - form.n == form.n - 1


def tracer(form: Formulation, *, steps: int = STEPS, step: float = STEP) -> NumpyFunction:
    """(q0, t0, p, hd) -> the n x steps nodes after q0 along the curve, leaving q0 along t0."""

    def build() -> ca.Function:
        q, p, hd = form.q, form.p, form.hd
        n = form.n
        t_prev = ca.SX.sym("t", n)
        c = ca.Function("c", [q, p, hd], [form.constraints, form.constraint_jacobian])
        _, C = c(q, p, hd)
        t = ca.solve(ca.vertcat(C, t_prev.T), ca.vertcat(ca.DM.zeros(n - 1), 1))
        t = t / ca.norm_2(t)
        target = q + step * t
        x = target
        for _ in range(CORRECTOR_ITERATIONS):
            cx, Cx = c(x, p, hd)
            x = x - ca.solve(ca.vertcat(Cx, t.T), ca.vertcat(cx, ca.dot(t, x - target)))
        one = ca.Function("trace_step", [q, t_prev, p, hd], [x, t])
        accum = one.mapaccum("trace_steps", steps, 2)
        q0, t0 = ca.MX.sym("q0", n), ca.MX.sym("t0", n)
        pm, hm = ca.MX.sym("p", p.numel()), ca.MX.sym("hd", hd.numel())
        Q, _ = accum(q0, t0, ca.repmat(pm, 1, steps), ca.repmat(hm, 1, steps))
        return ca.Function("trace", [q0, t0, pm, hm], [Q])

    # keyed by the constraints it follows (`Formulation.derived_key`): no serialisation of the trace
    recipe = f"trace steps={steps} step={step!r} corrector={CORRECTOR_ITERATIONS}"
    return form.built(TraceKey(steps, step), lambda: NumpyFunction(
        compiled_lazily("trace", form.derived_key(recipe, __name__), build)))


def _revolute(form: Formulation) -> np.ndarray:
    """Per joint: revolute (the same configuration every whole turn)."""
    return np.array([j.kind != "prismatic" for j in form.problem.robot.joints])


def _turn_difference(form: Formulation, d: np.ndarray) -> np.ndarray:
    """Joint differences d (..., n) with whole turns of the revolute joints taken out."""
    return np.where(_revolute(form), np.angle(np.exp(1j * d)), d)


def representative(form: Formulation, X: np.ndarray) -> np.ndarray:
    """The rows of X moved by whole turns on every revolute joint: unbounded ones into
    (-pi, pi], bounded ones nearest the middle of their range (the one copy within the
    limits, where there is one; of several, the middle one, as `Robot.centred` chooses)."""
    robot = form.problem.robot
    X = robot.wrap(X)
    turn = _revolute(form) & np.isfinite(robot.lower) & np.isfinite(robot.upper)
    mid = 0.5 * (np.where(turn, robot.lower, 0.0) + np.where(turn, robot.upper, 0.0))
    return np.where(turn, X - 2 * np.pi * np.round((X - mid) / (2 * np.pi)), X)


def turn_distance(form: Formulation, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-norm distance of the rows of A from b, modulo whole turns of the revolute joints."""
    return np.linalg.norm(_turn_difference(form, A - b), axis=-1)


def trace(form: Formulation, rows: NumpyFunction, seeds: np.ndarray, p0: np.ndarray, hd: np.ndarray, *,
          steps: int = STEPS, step: float = STEP) -> list[Trace]:
    """The curve through every seed (rows, on the constraints): one compiled call for all seeds
    one way, and one more the other way for the seeds whose curve does not close within `steps`.
    `rows`: (q, p, hd) -> (c, dc/dq); p0: the sample's parameters, or a row per seed (seeds of
    several samples)."""
    S = len(seeds)
    P = np.array(np.broadcast_to(p0, (S, np.shape(p0)[-1])))
    _, C = rows_at(form, rows, seeds, P, hd)
    T0 = np.linalg.svd(C, full_matrices=True)[2][:, -1, :]  # a unit null vector of each C
    fwd = _one_way(form, rows, seeds, T0, P, hd, steps, step)
    ends = [_closing(form, nodes, step) for nodes in fwd]
    out: list[Trace | None] = [Trace(nodes[:k], True) if k is not None else None
                               for nodes, k in zip(fwd, ends, strict=True)]
    open_ = [s for s in range(S) if out[s] is None]
    if open_:  # both ways, the far ends joined by the seed
        bwd = _one_way(form, rows, seeds[open_], -T0[open_], P[open_], hd, steps, step)
        for s, back in zip(open_, bwd, strict=True):
            out[s] = Trace(np.vstack([back[:0:-1], fwd[s]]), False, len(back) - 1)
    return [tr for tr in out if tr is not None]


def rows_at(form: Formulation, rows: NumpyFunction, Q: np.ndarray, P: np.ndarray,
            hd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`rows`' c (N x r) and dc/dq (N x r x n) at the rows of Q, with the parameter rows P
    (N x |p|), in one mapped call. `rows`: (q, p, hd) -> (c, dc/dq)."""
    N, n = len(Q), form.n
    c, C = form.mapped(rows.f, N)(Q.T, P.T, np.repeat(hd[:, None], N, 1))
    return c.T, C.reshape(-1, N, n).transpose(1, 0, 2)  # the map puts the matrices side by side


def _one_way(form: Formulation, rows: NumpyFunction, seeds: np.ndarray, T0: np.ndarray, P: np.ndarray,
             hd: np.ndarray, steps: int, step: float) -> list[np.ndarray]:
    """Per seed, the seed and the nodes after it along T0, up to the first off the curve."""
    n, S = form.n, len(seeds)
    f = form.mapped(tracer(form, steps=steps, step=step).f, S)
    X = f(seeds.T, T0.T, P.T, np.repeat(hd[:, None], S, 1))[0]  # n x (S steps), seed by seed
    X = X.reshape(n, S, steps).transpose(1, 2, 0)
    c, _ = rows_at(form, rows, X.reshape(-1, n), np.repeat(P, steps, axis=0), hd)
    bad = np.abs(c).max(axis=1).reshape(S, steps) > ON_CURVE
    out = []
    for s in range(S):
        end = int(bad[s].argmax()) if bad[s].any() else steps
        out.append(np.vstack([seeds[s][None], X[s, :end]]))
    return out


def _closing(form: Formulation, nodes: np.ndarray, step: float) -> int | None:
    """The index of the node where the trace is back at its seed (None: it is not): the first
    node within 0.75 step of it after the trace was more than 2 steps away."""
    d = turn_distance(form, nodes, nodes[0])
    away = np.flatnonzero(d > 2 * step)
    if not len(away):
        return None
    back = np.flatnonzero(d[away[0]:] <= 0.75 * step)
    return int(away[0] + back[0]) if len(back) else None


def on_curve(form: Formulation, traces: list[Trace], Q: np.ndarray, step: float = STEP) -> np.ndarray:
    """Per row of Q (on the constraints): on one of the traced curves (within a step of a node)."""
    out = np.zeros(len(Q), dtype=bool)
    for tr in traces:
        d = _turn_difference(form, tr.nodes[None, :, :] - Q[:, None, :])  # rows x nodes x n
        out |= np.einsum("qkn,qkn->qk", d, d).min(axis=1, initial=np.inf) <= step**2
    return out
