"""The whole-path NLP: build once, inspect, then solve.

Decision variables per sample k: q_k (n), multipliers lam_k (multiplier form
only) and slacks s_k of the top level's hard rows. Constraints per sample:
e(q_k; p_k) = 0 (the path, always exact) and hard_rows(q_k, lam_k) - s_k = 0.
The slacks are fixed to zero by their bounds except on fallback samples, where
they are free and penalised, so the hard rows are met in the weighted
least-squares sense exactly there. Joint limits are bounds.
One integral constraint per level, I_j <= ub_j, carries the lexicographic
priorities (ub_j = inf until level j has been optimised).

Joint steps between neighbouring samples are bounded by `max_step` (linear
constraints), so the plan stays on one continuous branch.

Cost: sum_j c_j I_j + smoothness * (N - 1) * sum_k |q_{k+1} - q_k|^2
      + (1 / (N - 1)) sum_{k in fallback} [w_f |s_k|^2 + L_top(q_k)],
with I_j = (1 / (N - 1)) sum_k [L_j(q_k) + |tracking residual_j(q_k)|^2]. On
fallback samples the top criterion is minimised directly (the `minimize`
formulation), which is what copes with folds and square-root singularities.
The per-sample functions are SX, mapped over samples as MX: building does not
grow with N, and the path data (p_k, targets, weights, bounds) are parameters,
so one build serves every solve of the same structure.

`WindowNLP` is the same problem restricted to the free samples (fallback and
limit-held ones) when there is one level and the stationarity method: every
other sample is then an isolated solution of its square hard rows, already met
by the continuation, so it enters only as a fixed neighbour (parameters of the
step bounds and of the smoothness term).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from planner import tolerances
from planner.numerics.codegen import compiled_nlpsol
from planner.solve.constraints import Inequality, stacked_rows, stacked_sample_rows
from planner.solve.formulation import Formulation

log = logging.getLogger(__name__)

FALLBACK_WEIGHT = 1e3
CLEARANCE_NLP_BUDGET = 5.0  # s: Ipopt's wall time for one solve of an NLP with clearance rows
OVER_BUDGET = "Maximum_WallTime_Exceeded"  # Ipopt's status when it stopped at the budget


@dataclass
class NLPSolution:
    Q: np.ndarray
    Lam: np.ndarray
    Slack: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time: float
    objective: float
    integrals: np.ndarray


@dataclass
class WholePathNLP:
    """A built (not yet solved) whole-path NLP. Inspect `nlp`, `sizes`, `x0` freely."""

    form: Formulation
    N: int
    method: str
    nlp: dict
    solver: ca.Function
    n_x: int
    n_g: int
    n_rows: int
    build_time: float
    stage: ca.Function
    options: dict = field(default_factory=dict)
    n_clear: int = 0  # clearance rows per configuration checked (every sample and step midpoint)
    box: tuple[np.ndarray, np.ndarray] | None = None  # the joints' bounds (`box_of`); None: the robot's
    n_region: int = 0  # sample rows (a tolerance region's bounds) per sample, >= 0

    @property
    def n(self) -> int:
        return self.form.n

    @property
    def n_lam(self) -> int:
        return self.form.n_lam if self.method == "stationarity" else 0

    @property
    def n_levels(self) -> int:
        return len(self.form.problem.levels)

    @property
    def sizes(self) -> dict[str, int]:
        return {"variables": self.n_x, "constraints": self.n_g, "samples": self.N,
                "hard_rows_per_sample": self.n_rows, "multipliers_per_sample": self.n_lam}

    # ---- packing --------------------------------------------------------------------
    def pack(self, Q: np.ndarray, Lam: np.ndarray | None = None, Slack: np.ndarray | None = None) -> np.ndarray:
        Lam = np.zeros((self.N, self.n_lam)) if Lam is None or self.n_lam == 0 else Lam
        Slack = np.zeros((self.N, self.n_rows)) if Slack is None else Slack
        return np.concatenate([Q.ravel(), Lam.ravel(), Slack.ravel()])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self.N * self.n
        b = a + self.N * self.n_lam
        return (x[:a].reshape(self.N, self.n), x[a:b].reshape(self.N, self.n_lam),
                x[b:].reshape(self.N, self.n_rows))

    def bounds(self, fallback: np.ndarray, sides: dict[int, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds; joints held at a limit on sample k (sides[k] = -1 / +1) are fixed there."""
        LO, HI = _joint_bounds(self.form, self.box, np.arange(self.N), sides)
        free = np.zeros((self.N, self.n_rows), dtype=bool)
        free[np.asarray(fallback, dtype=int)] = True
        lbx = self.pack(LO, np.full((self.N, self.n_lam), -np.inf), np.where(free, -np.inf, 0.0))
        ubx = self.pack(HI, np.full((self.N, self.n_lam), np.inf), np.where(free, np.inf, 0.0))
        return lbx, ubx

    def parameters(self, cost_levels: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        pr = self.form.problem
        P = pr.params
        HD = np.tile(pr.levels[0].h_target, (self.N, 1))
        mask = np.zeros(self.N)
        mask[np.asarray(fallback, dtype=int)] = 1.0
        return np.concatenate([P.ravel(), HD.ravel(), cost_levels, mask])

    # ---- solving ----------------------------------------------------------------------
    def solve(self, x0: np.ndarray, fallback: np.ndarray, cost_levels: np.ndarray,
              level_bounds: np.ndarray, sides: dict[int, np.ndarray] | None = None) -> NLPSolution:
        lbx, ubx = self.bounds(fallback, sides)
        x0 = np.clip(x0, lbx, ubx)
        n_int = self.n_levels
        n_steps = self.n * (self.N - 1)
        n_cl = self.n_clear * (2 * self.N - 1) + self.n_region * self.N
        n_eq = self.n_g - n_int - n_steps - n_cl
        step = self.form.problem.options.max_step
        lbg = np.concatenate([np.zeros(n_eq), np.full(n_steps, -step), np.full(n_int, -np.inf), np.zeros(n_cl)])
        ubg = np.concatenate([np.zeros(n_eq), np.full(n_steps, step), level_bounds, np.full(n_cl, np.inf)])
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=self.parameters(cost_levels, fallback), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        x = np.array(sol["x"]).ravel()
        Q, Lam, Sl = self.unpack(x)
        g = np.array(sol["g"]).ravel()
        return NLPSolution(Q, Lam, Sl, st.get("return_status", "unknown"), bool(st.get("success", False)),
                           int(st.get("iter_count", 0)), dt, float(sol["f"]), g[n_eq + n_steps: n_eq + n_steps + n_int])


def build_nlp(form: Formulation, N: int, *, method: str = "stationarity", verbose: bool = False,
              inequalities: Sequence[Inequality] = ()) -> WholePathNLP:
    """Build the whole-path NLP for N samples (no solve). `inequalities`: their rows must stay
    >= 0 at every sample and at the midpoint of every step (obstacles), their sample rows at
    every sample (a tolerance region); joint limits are the variables' bounds."""
    t0 = time.perf_counter()
    clearance = stacked_rows(inequalities)
    region = stacked_sample_rows(inequalities)
    pr = form.problem
    n = form.n
    stage, n_rows, n_lam, n_p, n_h = _stage_function(form, method)
    n_levels = len(pr.levels)

    def graph(wrap: Callable[[ca.Function], ca.Function]) -> dict:
        Qm = ca.MX.sym("Q", n, N)
        Lm = ca.MX.sym("L", n_lam, N)
        Sm = ca.MX.sym("S", n_rows, N)
        Pm = ca.MX.sym("P", n_p, N)
        Hm = ca.MX.sym("H", n_h, N)
        cm = ca.MX.sym("c", n_levels)
        mask = ca.MX.sym("mask", 1, N)  # 1 on fallback samples
        g_stage, levels, fb, Ltop = wrap(stage).map(N)(Qm, Lm, Sm, Pm, Hm)
        ds = 1.0 / max(N - 1, 1)
        integrals = ca.sum2(levels) * ds  # n_levels x 1
        smooth = ca.sumsqr(Qm[:, 1:] - Qm[:, :-1]) / ds if N > 1 else 0
        cost = (ca.dot(cm, integrals) + pr.options.smoothness * smooth
                + FALLBACK_WEIGHT * ca.sum2(fb) * ds + ca.sum2(mask * Ltop) * ds)
        # row-major per sample: transpose so each sample's variables are contiguous
        x = ca.vertcat(ca.vec(Qm), ca.vec(Lm), ca.vec(Sm))
        steps = ca.vec(Qm[:, 1:] - Qm[:, :-1]) if N > 1 else ca.MX(0, 1)
        rows = [ca.vec(g_stage), steps, integrals]
        if clearance is not None:
            at = ca.horzcat(Qm, (Qm[:, 1:] + Qm[:, :-1]) / 2) if N > 1 else Qm
            rows.append(ca.vec(wrap(clearance).map(at.shape[1])(at)))
        if region is not None:
            rows.append(ca.vec(wrap(region).map(N)(Qm, Pm)))
        g = ca.vertcat(*rows)
        pvec = ca.vertcat(ca.vec(Pm), ca.vec(Hm), cm, mask.T)
        return {"x": x, "f": cost, "g": g, "p": pvec}

    nlp = graph(lambda f: f)
    x, g = nlp["x"], nlp["g"]
    # with obstacles the start is a collision-free branch far from the optimum: a cold start
    opts = _ipopt_options(verbose)
    if clearance is not None or region is not None:
        opts = {**opts, "ipopt.mu_init": 1e-1, "ipopt.warm_start_init_point": "no"}
    if clearance is not None:  # a branch that cannot keep the margin: given up within the budget
        opts = {**opts, "ipopt.max_wall_time": CLEARANCE_NLP_BUDGET}
    name = "whole_path" + ("_clear" if clearance is not None else "") + ("_region" if region is not None else "")
    solver = compiled_nlpsol(name, "ipopt", nlp, opts, pieces=graph)
    out = WholePathNLP(form, N, method, nlp, solver, int(x.shape[0]), int(g.shape[0]), n_rows,
                       time.perf_counter() - t0, stage, opts,
                       int(clearance.size1_out(0)) if clearance is not None else 0, box_of(form, inequalities),
                       int(region.size1_out(0)) if region is not None else 0)
    log.debug("built whole-path NLP %s in %.3f s", out.sizes, out.build_time)
    return out


def box_of(form: Formulation, inequalities: Sequence[Inequality]) -> tuple[np.ndarray, np.ndarray]:
    """The joints' bounds: the intersection of the boxes of `inequalities` (the robot's own
    limits where none has a box); -inf / +inf where unbounded."""
    lo, hi = form.problem.robot.lower.copy(), form.problem.robot.upper.copy()
    boxes = [b for b in (c.box() for c in inequalities) if b is not None]
    if boxes:
        lo = np.max([b[0] for b in boxes], axis=0)
        hi = np.min([b[1] for b in boxes], axis=0)
    return lo, hi


def _joint_bounds(form: Formulation, box: tuple[np.ndarray, np.ndarray] | None, samples: np.ndarray,
                  sides: dict[int, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Joint bounds of the given (sorted) samples, len(samples) x n; joints held at a limit on
    sample k (sides[k] = -1 / +1) are fixed there."""
    lo, hi = box if box is not None else (form.problem.robot.lower, form.problem.robot.upper)
    LO, HI = np.tile(lo, (len(samples), 1)), np.tile(hi, (len(samples), 1))
    for k, side in (sides or {}).items():
        i = int(np.searchsorted(samples, k))
        if i < len(samples) and samples[i] == k:
            LO[i, side > 0] = hi[side > 0]
            HI[i, side < 0] = lo[side < 0]
    return LO, HI


def _ipopt_options(verbose: bool) -> dict:
    return {
        "ipopt.print_level": 5 if verbose else 0,
        "print_time": False,
        "show_eval_warnings": verbose,
        "ipopt.sb": "yes", "calc_lam_p": False,
        "ipopt.tol": tolerances.NLP_IPOPT,
        "ipopt.constr_viol_tol": tolerances.NLP_CONSTR_VIOL,
        "ipopt.max_iter": 500,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": tolerances.NLP_MU_INIT,
        "ipopt.warm_start_bound_push": tolerances.NLP_WARM_PUSH,
        "ipopt.warm_start_mult_bound_push": tolerances.NLP_WARM_PUSH,
        "ipopt.bound_relax_factor": 0.0,
    }


def _stage_function(form: Formulation, method: str, *, optimality_rows: bool = True
                    ) -> tuple[ca.Function, int, int, int, int]:
    """Per-sample pieces of the NLP: stage(q, lam, s, p, hd) -> (equalities [e; rows - s],
    level values, slack penalty, top criterion), with the sizes (rows, lam, p, hd).
    `optimality_rows=False` leaves out the stationarity rows (and their multipliers): on a
    sample whose slacks are free they constrain nothing (the window NLP)."""
    q, p, hd = form.q, form.p, form.hd
    stationary = method == "stationarity" and optimality_rows
    if stationary:
        rows = form.hard_rows
        lam = form.lam
    else:  # minimize, or a window: only tracked functions are hard; objectives go into the cost
        rows = form.top.h - hd if form.k else ca.SX(0, 1)
        lam = ca.SX(0, 1)
    n_rows = rows.shape[0]
    sl = ca.SX.sym("s", n_rows)
    lev = []
    for j, f in enumerate(form.level_functions):
        L, h = f(q, p)
        # the top level's tracked functions are hard rows; lower levels' enter the cost
        lev.append(L + (ca.sumsqr(h) if j > 0 else 0))
    scale = form.hard_row_scale if stationary else form.top_direct_scales
    # slack penalty: tracked rows are met in the least-squares sense on fallback samples; the
    # optimality rows are free there (the top criterion itself enters the cost), so the plan
    # does not depend on the form; a tiny penalty on multipliers keeps them determined
    w_rows = np.ones(n_rows)
    if stationary:
        w_rows[form.k :] = 0.0
    top_L = form.top_L if (form.top_L is not None and method == "stationarity") else ca.SX(0)
    stage = ca.Function(
        "stage", [q, lam, sl, p, hd],
        [ca.vertcat(form.e, rows - sl), ca.vertcat(*lev),
         (ca.sumsqr(ca.DM(np.sqrt(w_rows)) * sl / scale) if n_rows else ca.SX(0)) + tolerances.TINY * ca.sumsqr(lam),
         top_L],
    )
    return stage, n_rows, int(lam.shape[0]), int(p.shape[0]), int(hd.shape[0])


@dataclass
class WindowNLP:
    """The whole-path NLP restricted to its free samples (fallback and limit-held ones).

    With one level and the stationarity method every other sample is fixed by its square
    hard rows, which the continuation already met: it is an isolated solution and the
    whole-path NLP leaves it where it is. Only the free samples are variables then; their
    fixed neighbours enter as parameters of the step bounds and the smoothness term, so
    the NLP is as large as the windows, not the path. Same cost and constraints otherwise,
    but without the stationarity rows and their multipliers: free slacks would meet them on
    every window sample. Variables per sample: q and the slacks of the tracked rows.
    """

    form: Formulation
    M: int
    solver: ca.Function
    n_x: int
    n_g: int
    n_rows: int
    build_time: float
    n_clear: int = 0  # clearance rows per configuration checked (distance - required >= 0)
    box: tuple[np.ndarray, np.ndarray] | None = None  # the joints' bounds (`box_of`); None: the robot's
    n_region: int = 0  # sample rows (a tolerance region's bounds) per free sample, >= 0

    def solve(self, Q: np.ndarray, free: np.ndarray, sides: dict[int, np.ndarray] | None = None,
              floor: np.ndarray | None = None) -> NLPSolution:
        """Re-solve the samples `free` (M of them) of the plan Q (N x n), the rest held. `floor`:
        per free sample, the lower bound of its clearance rows (m, <= 0; default 0); a step's
        midpoint has the higher of its ends'."""
        form, M, n = self.form, self.M, self.form.n
        pr = form.problem
        N = len(Q)
        free = np.asarray(free, dtype=int)
        is_free = np.zeros(N, dtype=bool)
        is_free[free] = True
        prev_fixed = (free > 0) & ~is_free[np.maximum(free - 1, 0)]
        next_fixed = (free < N - 1) & ~is_free[np.minimum(free + 1, N - 1)]
        adjacent = np.diff(free) == 1
        step = pr.options.max_step
        LO, HI = _joint_bounds(form, self.box, free, sides)
        Qprev = Q[np.maximum(free - 1, 0)]
        Qnext = Q[np.minimum(free + 1, N - 1)]
        # the step bound to a held neighbour is a bound on the sample itself
        for fixed, Qf in ((prev_fixed, Qprev), (next_fixed, Qnext)):
            LO[fixed] = np.maximum(LO[fixed], Qf[fixed] - step)
            HI[fixed] = np.minimum(HI[fixed], Qf[fixed] + step)
        inf_s = np.full(M * self.n_rows, np.inf)
        lbx = np.concatenate([LO.ravel(), -inf_s])
        ubx = np.concatenate([HI.ravel(), inf_s])
        x0 = np.clip(np.concatenate([Q[free].ravel(), np.zeros(M * self.n_rows)]), lbx, ubx)

        def band(mask: np.ndarray) -> np.ndarray:
            return np.repeat(np.where(mask, step, np.inf), n)

        f = np.zeros(M) if floor is None else np.minimum(np.asarray(floor, dtype=float), 0.0)

        def rows_floor(mask: np.ndarray, at: np.ndarray) -> np.ndarray:  # clearance rows where the step exists
            return np.repeat(np.where(mask, at, -np.inf), self.n_clear)

        n_cl = self.n_clear * (4 * M - 1) + self.n_region * M
        n_eq = self.n_g - n * (M - 1) - n_cl
        ub = np.concatenate([np.zeros(n_eq), band(adjacent), np.full(n_cl, np.inf)])
        lb = np.concatenate([np.zeros(n_eq), -band(adjacent), rows_floor(np.ones(M, bool), f),
                             rows_floor(adjacent, np.maximum(f[1:], f[:-1])), rows_floor(prev_fixed, f),
                             rows_floor(next_fixed, f), np.zeros(self.n_region * M)])
        HD = np.tile(pr.levels[0].h_target, (M, 1))
        par = np.concatenate([pr.params[free].ravel(), HD.ravel(), Qprev.ravel(), Qnext.ravel(),
                              adjacent.astype(float), prev_fixed.astype(float), next_fixed.astype(float),
                              [1.0 / max(N - 1, 1)]])
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=lb, ubg=ub)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        x = np.array(sol["x"]).ravel()
        Q_out = Q.copy()
        Q_out[free] = x[: M * n].reshape(M, n)
        Slack = np.zeros((N, self.n_rows))
        Slack[free] = x[M * n :].reshape(M, self.n_rows)
        return NLPSolution(Q_out, np.zeros((N, 0)), Slack, st.get("return_status", "unknown"),
                           bool(st.get("success", False)), int(st.get("iter_count", 0)), dt, float(sol["f"]),
                           np.full(1, np.nan))


def build_window_nlp(form: Formulation, M: int, *, verbose: bool = False,
                     inequalities: Sequence[Inequality] = ()) -> WindowNLP:
    """Build the NLP over M free samples of a one-level stationarity plan (no solve).
    `inequalities`: their rows must stay >= 0 at every free sample and at the midpoint of
    every step from one (obstacles); joint limits are the variables' bounds."""
    t0 = time.perf_counter()
    clearance = stacked_rows(inequalities)
    region = stacked_sample_rows(inequalities)
    n = form.n
    # every sample of a window is free: its stationarity rows would be met by free slacks, so
    # they are left out (they would only give Ipopt's filter a nonlinear violation to track)
    stage, n_rows, _, n_p, n_h = _stage_function(form, "stationarity", optimality_rows=False)
    n_clear = int(clearance.size1_out(0)) if clearance is not None else 0

    def graph(wrap: Callable[[ca.Function], ca.Function]) -> dict:
        sym = ca.MX.sym
        Qm, Lm, Sm = sym("Q", n, M), sym("L", 0, M), sym("S", n_rows, M)
        Pm, Hm, Qprev, Qnext = sym("P", n_p, M), sym("H", n_h, M), sym("Qprev", n, M), sym("Qnext", n, M)
        w_adj, w_prev, w_next, ds = sym("adj", 1, M - 1), sym("wprev", 1, M), sym("wnext", 1, M), sym("ds")
        g_stage, _, fb, Ltop = wrap(stage).map(M)(Qm, Lm, Sm, Pm, Hm)
        d_adj, d_prev, d_next = Qm[:, 1:] - Qm[:, :-1], Qm - Qprev, Qm - Qnext
        smooth = (ca.sum2(w_adj * ca.sum1(d_adj**2)) + ca.sum2(w_prev * ca.sum1(d_prev**2))
                  + ca.sum2(w_next * ca.sum1(d_next**2))) / ds
        cost = form.problem.options.smoothness * smooth + (FALLBACK_WEIGHT * ca.sum2(fb) + ca.sum2(Ltop)) * ds
        # per-sample variables contiguous (row-major N x n, like WholePathNLP)
        x = ca.vertcat(ca.vec(Qm), ca.vec(Sm))
        # step bounds between free samples; those to a held neighbour are bounds on x (`solve`)
        rows = [ca.vec(g_stage), ca.vec(d_adj)]
        if clearance is not None:
            # at the samples and at the midpoints of every step (to free and to held neighbours)
            clear = wrap(clearance)
            for at in (Qm, (Qm[:, 1:] + Qm[:, :-1]) / 2, (Qm + Qprev) / 2, (Qm + Qnext) / 2):
                rows.append(ca.vec(clear.map(at.shape[1])(at)))
        if region is not None:  # a tolerance region's bounds at the free samples
            rows.append(ca.vec(wrap(region).map(M)(Qm, Pm)))
        p = ca.vertcat(ca.vec(Pm), ca.vec(Hm), ca.vec(Qprev), ca.vec(Qnext), w_adj.T, w_prev.T, w_next.T, ds)
        return {"x": x, "f": cost, "g": ca.vertcat(*rows), "p": p}

    nlp = graph(lambda f: f)
    x, g = nlp["x"], nlp["g"]
    # the start holds the continuation's jumps, far from the window's optimum: a larger initial
    # barrier parameter than the whole-path NLP's (started next to its optimum) suits it
    name = "window" + ("_clear" if clearance is not None else "") + ("_region" if region is not None else "")
    opts = {**_ipopt_options(verbose), "ipopt.mu_init": tolerances.WINDOW_MU_INIT}
    if clearance is not None:  # a branch that cannot keep the margin: given up within the budget
        opts["ipopt.max_wall_time"] = CLEARANCE_NLP_BUDGET
    solver = compiled_nlpsol(name, "ipopt", nlp, opts, pieces=graph)
    out = WindowNLP(form, M, solver, int(x.shape[0]), int(g.shape[0]), n_rows, time.perf_counter() - t0, n_clear,
                    box_of(form, inequalities), int(region.size1_out(0)) if region is not None else 0)
    log.debug("built window NLP over %d samples in %.3f s", M, out.build_time)
    return out
