"""`initial: optimal`: the top criterion's global optimum at s_0.

A multi-start search over the self-motion manifold at the path's first point,
batched over the starts: each step below is one mapped, compiled call for all
of them and numpy linear algebra over the stack.

1. Random starts within the joint limits (one turn where a joint has none) are
   moved onto the task constraints c = [e; h - h_d] = 0 by Levenberg-Marquardt
   in u, q = mid + half sin(u) (no iterate leaves the limits): first on rows
   that vanish only at the task itself (`TaskSpace.reach_residual`; e also
   vanishes at reversed orientations), then on c.
2. They descend together along the manifold by the reduced Newton step
       dq = -Z |Z^T H Z|^-1 Z^T dL/dq,   H = d2L/dq2 - sum_i mu_i d2c_i/dq2,
   Z an orthonormal null basis of C = dc/dq and of the joints a bound holds,
   |.| the eigenvalues reflected and floored (a saddle is not an end), mu the
   least-squares multipliers; every step is backtracked on L after projecting
   its trial points, all fractions in one call.
3. The best end points of distinct objective values are polished: Newton on the
   KKT system where it ends at an interior minimum, the per-sample optimiser
   (Ipopt) near a joint limit or where Newton fails; Ipopt confirms the best
   (Newton's tolerance is absolute: a criterion whose minimum is 0 needs more).
4. For one free direction (r = 1) the search is certified: the self-motion curve
   through the best optimum and through every start not on a curve already traced
   is followed all the way round (`planner.solve.manifold`); every local minimum
   of the objective along the curves below the best is polished too. Where every
   curve closes, the start is the optimum over every component a start reached,
   to the trace's resolution (`Certificate`).

`initial_optimum_reference` is the search this replaces, one Ipopt solve per
start: the reference the tests and the benchmark compare against.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import PlanningError
from planner.numerics.codegen import NumpyFunction, numpy_function
from planner.solve.conditions import least_squares_multipliers
from planner.solve.manifold import Trace, is_one_dimensional, on_curve, representative, rows_at, trace
from planner.solve.sample import SampleSolver
from planner.task.problem import Problem

DESCENT_ITERATIONS = 40  # batched reduced-Newton iterations (most starts stop within 10)
PROJECTION_ITERATIONS = 40  # batched Levenberg-Marquardt iterations onto the constraints
REACHED = tolerances.START_REACHED  # reach rows below this: near the path itself, the constraints take over
TRIAL_PROJECTION_ITERATIONS = 8  # the same, for a descent step's trial points (near the constraints)
STEP_FRACTIONS = (1.0, 0.5, 0.25, 0.1, 0.03)  # backtracking, all tried in the same mapped calls
MAX_STEP = 0.5  # rad|m: the largest joint change of one descent step
POLISHED = 4  # distinct best end points polished (and local minima along traced curves)
TRACE_ROUNDS = 6  # r = 1: rounds of curve tracing (one compiled call each)
TRACED_PER_ROUND = 4  # seeds traced together after the first round
NEAR_BOUND = tolerances.START_NEAR_BOUND  # rad|m: an end point this close to a joint limit is polished by Ipopt


Progress = Callable[[str, int, int], None]  # (stage, done, total)


class BuiltKey(NamedTuple):
    name: str


class Candidate(NamedTuple):
    """A local optimum at s_0."""

    q: np.ndarray  # model coordinates
    value: float  # the top level's objective (with squared tracking residuals) at q


class Certificate(NamedTuple):
    """For one free direction: the self-motion curves of sample 0 the search traced."""

    curves: int  # distinct curves traced (components of the self-motion manifold)
    closed: bool  # every curve came back to its seed and every start lay on one
    nodes: int  # traced configurations
    lowest: float  # the least objective at a traced node within the limits (>= the start's, up to polish)
    improved: bool  # a minimum along a curve beat the multi-start search's best


class StartSearch(NamedTuple):
    """The optimal start, the other local optima found (best first), and how."""

    candidates: tuple[Candidate, ...]  # distinct polished optima, best first; never empty
    starts: int  # random starts drawn
    on_path: int  # starts moved onto the path's first point within the joint limits
    polished_by_ipopt: int  # Ipopt solves: candidates Newton could not finish, or the best's confirmation
    certificate: Certificate | None = None  # r = 1: the traced self-motion curves (else None)

    @property
    def q(self) -> np.ndarray:
        return self.candidates[0].q

    @property
    def value(self) -> float:
        return self.candidates[0].value


class StartBatch:
    """Evaluations at many configurations of sample 0, one mapped, compiled call each."""

    def __init__(self, solver: SampleSolver, p0: np.ndarray) -> None:
        form = self.form = solver.form
        self.n, self.p0, self.hd = form.n, p0, solver.optimiser.hd
        self.bounds = solver.optimiser.bounds

        def rows(name: str, c: ca.SX) -> NumpyFunction:
            return form.built(BuiltKey(name), lambda: numpy_function(
                ca.Function(name, [form.q, form.p, form.hd], [c, ca.jacobian(c, form.q)])))

        self.constraint_rows = rows("constraints", form.constraints)
        self.reach_rows = rows("reach_constraints", form.reach_constraints)
        self._L = solver.optimiser.top_level
        self._kkt = form.direct("kkt")

    def _par(self, N: int) -> tuple[np.ndarray, np.ndarray]:
        return np.repeat(self.p0[:, None], N, axis=1), np.repeat(self.hd[:, None], N, axis=1)

    def rows(self, f: NumpyFunction, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f's rows c (N x r) and their Jacobian dc/dq (N x r x n) at the rows of Q."""
        return rows_at(self.form, f, Q, np.broadcast_to(self.p0, (len(Q), len(self.p0))), self.hd)

    def values(self, Q: np.ndarray) -> np.ndarray:
        """The top level's objective plus squared weighted tracking residuals at the rows of Q."""
        L, h = self.form.mapped(self._L.f, len(Q))(Q.T, self._par(len(Q))[0])
        return L.ravel() + (h**2).sum(axis=0)

    def kkt(self, Q: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (N x nz) and dF/dz (N x nz x nz) of the KKT system at z = [q; mu] per row."""
        N, nz = len(Q), Q.shape[1] + mu.shape[1]
        F, J = self.form.mapped(self._kkt.f, N)(np.hstack([Q, mu]).T, *self._par(N), Q.T)
        return F.T, J.reshape(nz, N, nz).transpose(1, 0, 2)  # the map puts the matrices side by side

    def onto_path(self, Q: np.ndarray, *, far: bool = True,
                  iterations: int = PROJECTION_ITERATIONS) -> tuple[np.ndarray, np.ndarray]:
        """The rows of Q moved onto the task constraints within the joint limits, and max |c| where
        each ended: Levenberg-Marquardt on the constraints, from points `far` from them on the
        reach rows first (the constraints alone also reach reversed orientations)."""
        if not far:
            return self.least_squares(self.constraint_rows, Q, iterations, tolerances.PROJECTION)
        Q, near = self.least_squares(self.reach_rows, Q, iterations, REACHED)
        Q, r = self.least_squares(self.constraint_rows, Q, iterations, tolerances.PROJECTION)
        return Q, np.where(near < REACHED, r, np.inf)  # stalled far away: the rest may reach a reversal

    def least_squares(self, f: NumpyFunction, Q: np.ndarray, iterations: int,
                       tol: float) -> tuple[np.ndarray, np.ndarray]:
        """Levenberg-Marquardt on f's rows in u, q = mid + half sin(u) on joints with two limits
        (no iterate leaves them; unbounded joints: q = u)."""
        lo, hi = self.bounds.lower, self.bounds.upper
        two = np.isfinite(lo) & np.isfinite(hi)
        lo, hi = np.where(two, lo, -1.0), np.where(two, hi, 1.0)  # unbounded joints: mid 0, half 1
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)

        def at(U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            Qu = np.where(two, mid + half * np.sin(U), U)
            c, C = self.rows(f, Qu)
            return Qu, c, C * np.where(two, half * np.cos(U), 1.0)[:, None, :], np.abs(c).max(axis=1, initial=0.0)

        U = np.where(two, np.arcsin(np.clip((Q - mid) / half, -1.0, 1.0)), Q)
        Qu, c, C, r = at(U)
        lam = np.full(len(U), tolerances.LM_DAMPING)
        eye = np.eye(self.n)
        for _ in range(iterations):
            todo = r >= tol
            if not todo.any():
                break
            A = C.transpose(0, 2, 1) @ C
            A += (lam * (tolerances.LM_DAMPING_OFFSET + np.einsum("sii->s", A)))[:, None, None] * eye
            step = -np.linalg.solve(A, np.einsum("sri,sr->si", C, c)[..., None])[..., 0]
            T = np.where(todo[:, None], U + step, U)
            QT, cT, CT, rT = at(T)
            better = todo & (rT < r)
            U[better], Qu[better], r[better] = T[better], QT[better], rT[better]
            c[better], C[better] = cT[better], CT[better]
            lam = np.where(better, np.maximum(lam / 10, tolerances.LM_DAMPING_FLOOR), np.where(todo, lam * 10, lam))
        return Qu, r


def _descend(batch: StartBatch, Q: np.ndarray, progress: Progress | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Batched reduced-Newton descent of the rows of Q (on the constraints): end points and objectives.
    Every call evaluates the starts still descending only."""
    n, S = batch.n, len(Q)
    fr = np.asarray(STEP_FRACTIONS)
    Q = Q.copy()
    L = batch.values(Q)
    mu = np.zeros((S, batch.form.z_size - n))  # constraint rows, one multiplier each
    lo, hi = batch.bounds.lower, batch.bounds.upper
    idx = np.arange(S)  # the starts still descending
    for it in range(DESCENT_ITERATIONS):
        if progress is not None:
            progress("optimal start: descent", it, DESCENT_ITERATIONS)
        if not len(idx):
            break
        Qa, La = Q[idx], L[idx]
        F, J = batch.kkt(Qa, mu[idx])
        fin = np.isfinite(F).all(axis=1) & np.isfinite(J).all(axis=(1, 2))
        if not fin.all():  # a start where the criterion is singular stays where it is
            idx, Qa, La, F, J = idx[fin], Qa[fin], La[fin], F[fin], J[fin]
            if not len(idx):
                break
        C = J[:, n:, :n]
        g = F[:, :n] + np.einsum("sji,sj->si", C, mu[idx])  # F[:n] = dL/dq - C^T mu
        H = J[:, :n, :n]  # the Lagrangian Hessian at the previous multipliers
        mu[idx] = least_squares_multipliers(C, g)
        at_lo, at_hi = lo + tolerances.AT_LIMIT >= Qa, hi - tolerances.AT_LIMIT <= Qa
        held = np.zeros((len(idx), n), dtype=bool)
        for _ in range(2):  # joints at a bound the step would leave by are held there
            dq = _reduced_step(C, held, g, H)
            held = (at_lo & (dq < 0)) | (at_hi & (dq > 0))
        dq *= np.minimum(1.0, MAX_STEP / np.maximum(np.abs(dq).max(axis=1, keepdims=True), tolerances.DIVISION_GUARD))
        slope = np.einsum("sn,sn->s", g, dq)
        going = slope < -tolerances.DESCENT_RTOL * np.maximum(1.0, np.abs(La))
        idx, Qa, La, dq, slope = idx[going], Qa[going], La[going], dq[going], slope[going]
        if not len(idx):
            break
        A = len(idx)
        Qt, res = batch.onto_path((Qa[None] + fr[:, None, None] * dq[None]).reshape(-1, n), far=False,
                                  iterations=TRIAL_PROJECTION_ITERATIONS)  # fraction-major
        Lt = batch.values(Qt).reshape(len(fr), A)
        ok = ((res.reshape(len(fr), A) < tolerances.PROJECTION)
              & (Lt < La[None] + tolerances.ARMIJO * fr[:, None] * slope))
        first = ok.argmax(axis=0)
        took = ok.any(axis=0)
        cols = np.flatnonzero(took)
        L_new = Lt[first[cols], cols]
        Q[idx[cols]] = Qt.reshape(len(fr), A, n)[first[cols], cols]
        L[idx[cols]] = L_new
        # still descending
        idx = idx[cols][La[cols] - L_new > tolerances.DECREASE_RTOL * np.maximum(1.0, np.abs(La[cols]))]
    return Q, L


def _reduced_step(C: np.ndarray, held: np.ndarray, g: np.ndarray, H: np.ndarray) -> np.ndarray:
    """dq = -Z |Z^T H Z|^-1 Z^T g per start, Z an orthonormal basis of the null space of C and of
    the held joints' unit rows (columns outside it zeroed, so every start has n columns)."""
    A = np.concatenate([C, held[:, :, None] * np.eye(C.shape[2])], axis=1)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    Z = Vt.transpose(0, 2, 1) * (s < tolerances.RANK_RTOL * s.max(axis=1, keepdims=True))[:, None, :]
    gr = np.einsum("sni,sn->si", Z, g)
    Hr = Z.transpose(0, 2, 1) @ H @ Z
    w, V = np.linalg.eigh(0.5 * (Hr + Hr.transpose(0, 2, 1)))
    # reflected, floored
    w = np.maximum(np.abs(w), tolerances.WEIGHT_RTOL * np.abs(w).max(axis=1, keepdims=True) + tolerances.TINY)
    return -np.einsum("sni,sij,sj,skj,sk->sn", Z, V, 1.0 / w, V, gr)


def initial_search(solver: SampleSolver, *, starts: int, seed: int = 0,
                   progress: Progress | None = None) -> StartSearch:
    """The best local optimum of the top level at sample 0 over `starts` random starts;
    `progress(stage, done, total)` hears of the descent and the polish."""
    problem = solver.form.problem
    robot = problem.robot
    lo, hi = robot.bounds.start_box()
    X0 = np.random.default_rng(seed).uniform(lo, hi, size=(starts, robot.n))
    p0 = problem.params[0]
    batch = StartBatch(solver, p0)
    Q, res = batch.onto_path(X0.copy())
    on = res < tolerances.PROJECTION
    if on.any():  # c = 0 also where a direction row is met by the opposite direction
        e_pos, e_rot = problem.task_errors(Q, np.zeros(len(Q), dtype=int))
        on &= np.maximum(e_pos, e_rot) <= tolerances.START_ON_PATH
    Q = Q[on]
    L = batch.values(Q) if len(Q) else np.zeros(0)
    if len(Q) and solver.form.z_size > solver.form.n:  # a free direction: descend along it
        Q, L = _descend(batch, Q, progress)
    reached = len(Q) > 0
    Q, L = Q[np.isfinite(L)], L[np.isfinite(L)]  # not where the criterion is singular
    candidates = _distinct(Q, L)
    if not candidates:  # no start reached the path: Ipopt, from the first few starts
        candidates = list(X0[:POLISHED])
    polished: list[tuple[Candidate, bool]] = []  # and whether Ipopt polished it
    by_ipopt = 0
    for i, q0 in enumerate(candidates):
        if progress is not None:
            progress("optimal start: polish", i, len(candidates))
        q, ipopt = _polish(solver, q0, p0)
        by_ipopt += ipopt
        if q is None:
            continue
        value = solver.optimiser.objective(q, p0)
        if np.isfinite(value):  # not where the criterion is singular
            polished.append((_centred(solver, Candidate(q, value), p0), ipopt))
    if not polished:
        raise _no_start(problem, singular=reached)
    polished.sort(key=lambda p: p[0].value)
    certificate = None
    if is_one_dimensional(solver.form):
        more, certificate = _traced(batch, solver, np.vstack([polished[0][0].q[None], Q[np.argsort(L)]]),
                                    polished[0][0].value)
        by_ipopt += sum(ipopt for _, ipopt in more)
        polished = sorted(polished + more, key=lambda p: p[0].value)
    found = [c for c, _ in polished]
    if not polished[0][1]:  # Newton's tolerance is absolute: Ipopt confirms the best to its own
        by_ipopt += 1
        q = _ipopt_optimum(solver, found[0].q, p0)
        if q is not None and solver.optimiser.objective(q, p0) < found[0].value:
            found[0] = _centred(solver, Candidate(q, solver.optimiser.objective(q, p0)), p0)
    kept = [c for i, c in enumerate(found) if i == 0 or c.value > found[i - 1].value + tolerances.DECREASE_RTOL]
    return StartSearch(tuple(kept), starts, int(on.sum()), by_ipopt, certificate)


def _traced(batch: StartBatch, solver: SampleSolver, seeds: np.ndarray,
            best: float) -> tuple[list[tuple[Candidate, bool]], Certificate]:
    """Step 4: the curves through the seeds (the best optimum first, then the starts), each
    traced once; the local minima of the objective along them below `best`, polished (with
    whether Ipopt polished each)."""
    form, p0 = solver.form, batch.p0
    traces: list[Trace] = []
    pending, values = seeds, batch.values(seeds)
    for r in range(TRACE_ROUNDS):
        if not len(pending):
            break
        # the best first, alone (its curve often holds every start); then several at once, of
        # distinct objective values (a flat direction spreads one curve's starts along it)
        picked = [0]
        for i in range(1, len(pending)):
            if r and len(picked) < TRACED_PER_ROUND and all(
                    abs(values[i] - values[j]) > tolerances.SAME_OPTIMUM_RTOL * max(1.0, abs(values[j]))
                    for j in picked):
                picked.append(i)
        new: list[Trace] = []
        for tr in trace(form, batch.constraint_rows, pending[picked], p0, batch.hd):
            if not new or not on_curve(form, new, tr.nodes[:1])[0]:  # two seeds on one curve: once
                new.append(tr)
        traces += new
        left = ~on_curve(form, new, pending)
        pending, values = pending[left], values[left]
    tol = tolerances.SAME_OPTIMUM_RTOL * max(1.0, abs(best))
    minima, lowest = [], np.inf
    X_all = representative(form, np.vstack([tr.nodes for tr in traces]))
    pad = -len(X_all) % 512  # one mapped function for every count of nodes up to the next 512
    v_all = batch.values(np.vstack([X_all, np.repeat(X_all[:1], pad, axis=0)]))[: len(X_all)]
    v_all[~form.problem.robot.bounds.contains(X_all)] = np.inf
    for tr, X, v in zip(traces, *(np.split(a, np.cumsum([len(t.nodes) for t in traces])[:-1])
                                  for a in (X_all, v_all)), strict=True):
        lowest = min(lowest, float(v.min()))
        before, after = (np.roll(v, 1), np.roll(v, -1)) if tr.closed else (
            np.r_[np.inf, v[:-1]], np.r_[v[1:], np.inf])
        at = np.flatnonzero((v < best - tol) & (v <= before) & (v <= after))
        minima += [(float(v[i]), X[i]) for i in at]
    minima.sort(key=lambda m: m[0])
    more = []
    for _, q0 in minima[:POLISHED]:
        q, ipopt = _polish(solver, q0, p0)
        if q is not None:
            more.append((_centred(solver, Candidate(q, solver.optimiser.objective(q, p0)), p0), ipopt))
    improved = any(c.value < best - tol for c, _ in more)
    closed = not len(pending) and all(tr.closed for tr in traces)
    return more, Certificate(len(traces), closed, sum(len(tr.nodes) for tr in traces), lowest, improved)


def _centred(solver: SampleSolver, cand: Candidate, p0: np.ndarray) -> Candidate:
    """The candidate turned to the middle of joint ranges wider than a turn (`Robot.centred`)
    where that leaves its objective unchanged (a criterion of the pose, not of the angles):
    the same optimum, with the most room for the branch that starts there."""
    q = solver.form.problem.robot.centred(cand.q)
    if np.array_equal(q, cand.q):
        return cand
    value = solver.optimiser.objective(q, p0)
    same = abs(value - cand.value) <= tolerances.SAME_OPTIMUM_RTOL * max(1.0, abs(cand.value))
    return Candidate(q, value) if same else cand


def _distinct(Q: np.ndarray, L: np.ndarray) -> list[np.ndarray]:
    """The best `POLISHED` rows of Q of distinct objective values (equal values: the same optimum,
    or one as good; a flat direction of L gives many configurations of one value)."""
    out: list[np.ndarray] = []
    kept: list[float] = []
    for i in np.argsort(L, kind="stable"):
        if all(abs(L[i] - v) > tolerances.SAME_OPTIMUM_RTOL * max(1.0, abs(v)) for v in kept):
            out.append(Q[i])
            kept.append(float(L[i]))
        if len(out) == POLISHED:
            break
    return out


def _polish(solver: SampleSolver, q0: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray | None, bool]:
    """q0 taken to a local optimum: (the optimum or None, whether Ipopt was needed). Newton on the
    KKT system where it ends at a minimum within the limits; Ipopt where a bound is near (the
    optimum may be held by it) or Newton fails."""
    problem = solver.form.problem
    robot = problem.robot
    if not robot.bounds.side(q0, NEAR_BOUND).any():
        kkt = solver.kkt
        z, ok = kkt.newton(kkt.multipliers(q0, p0), p0, q0)
        q = z[: robot.n]
        if ok and bool(robot.bounds.contains(q)) and np.abs(q - q0).max() < MAX_STEP and kkt.is_minimum(z, p0):
            return _on_path(problem, robot.wrap(q)), False
    return _ipopt_optimum(solver, q0, p0), True


def _ipopt_optimum(solver: SampleSolver, q0: np.ndarray, p0: np.ndarray) -> np.ndarray | None:
    """The per-sample optimiser's local optimum at sample 0 from q0, wrapped (the same
    configuration, a sane number); None where it fails or is off the path."""
    q, ok = solver.optimiser.optimise(q0, p0, q0, 0.0)
    return _on_path(solver.form.problem, solver.form.problem.robot.wrap(q)) if ok else None


def on_first_point(problem: Problem, q: np.ndarray) -> bool:
    """q meets the task at the path's first point (`tolerances.START_ON_PATH`)."""
    e_pos, e_rot = problem.task_errors(q[None], slice(0, 1))
    return max(e_pos[0], e_rot[0]) <= tolerances.START_ON_PATH


def _on_path(problem: Problem, q: np.ndarray) -> np.ndarray | None:
    return q if on_first_point(problem, q) else None


def _no_start(problem: Problem, singular: bool = False) -> PlanningError:
    """`singular`: configurations reach the point, but the top criterion is not finite at them."""
    if singular:
        return PlanningError("the top criterion is not finite at the configurations that reach the path's first "
                             "point (a singular configuration); move the path or choose another criterion",
                             sample=0, time=float(problem.samples.t[0]))
    return PlanningError("no configuration reaches the path's first point within the joint limits",
                         sample=0, time=float(problem.samples.t[0]))


def initial_optimum_reference(solver: SampleSolver, *, starts: int, seed: int = 0,
                              progress: Progress | None = None) -> StartSearch:
    """The reference search: every start taken to a local optimum by Ipopt, the lowest wins."""
    problem = solver.form.problem
    robot = problem.robot
    lo, hi = robot.bounds.start_box()
    rng = np.random.default_rng(seed)
    p0 = problem.params[0]
    found: list[Candidate] = []
    for i, x0 in enumerate(rng.uniform(lo, hi, size=(starts, robot.n))):
        if progress is not None:
            progress("optimal start: per-start Ipopt", i, starts)
        q = _ipopt_optimum(solver, x0, p0)
        if q is not None:
            found.append(Candidate(q, solver.optimiser.objective(q, p0)))
    if not found:
        raise _no_start(problem)
    found.sort(key=lambda c: c.value)
    return StartSearch(tuple(found), starts, len(found), starts)


# `initial.search`: the task-file names of the searches (the schema validates the name)
START_SEARCHES = {"batched": initial_search, "per-start": initial_optimum_reference}
