"""A path-preserving, jerk-limited time law (`timing.jerk_limit`).

The joint path q(s) stays; only s(t) changes. s(t) is a triple integrator with piecewise
constant jerk u_k = s''' on M equal time intervals h = T / M, T free (or the target duration):

    s_{k+1} = s_k + h sd_k + h^2/2 sdd_k + h^3/6 u_k,  sd_{k+1} = sd_k + h sdd_k + h^2/2 u_k,
    sdd_{k+1} = sdd_k + h u_k,

from rest with zero acceleration to rest with zero acceleration. Along it the joints move with

    qd = q' sd,  qdd = q' sdd + q'' sd^2,  qddd = q' u + 3 q'' sd sdd + q''' sd^3,
    tau = a(s) sdd + b(s) sd^2 + c(s) + V q' sd

(a, b, c: TOPP-RA's torque coefficients from Pinocchio's rnea), and the task frame with
v = p' sd, omega = w' sd, acc = p' sdd + p'' sd^2. Minimise T under every limit at the knots
(the jerk with the interval's u on either side), sd >= 0: an NLP solved by Ipopt (CasADi),
started from a feasible septic smooth step no shorter than the time-optimal law (TOPP-RA)
(`smooth_start`). The path's functions of s are CasADi B-spline interpolants on a fine grid
of s; q''' is the derivative of the q'' interpolant (the spline's own is piecewise constant).

The law is verified on the sampled trajectory (the jerk by finite differences of qdd on a
re-evaluation `DENSE` times denser); a limit it breaks is tightened and the NLP solved again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from planner import tolerances
from planner.errors import TimingError
from planner.task.timing_limits import TimingLimits

DENSE = 8  # the jerk is verified on a re-evaluation this many times denser than dt
FUNCTION_GRID = 1200  # points of s the path's functions are interpolated on
INTERPOLANT = "bspline"  # smooth (cubic) interpolants: Ipopt's Newton steps need their second derivatives
JERK_ITERATIONS = 500  # Ipopt iterations of one solve


@dataclass(frozen=True)
class Profile:
    """s(t) of the jerk-limited law: knots every h, states (s, sd, sdd) at them, jerk u between."""

    h: float
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    u: np.ndarray

    @property
    def duration(self) -> float:
        return self.h * len(self.u)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, sd, sdd, u) at times t (exact: a cubic in each interval)."""
        k = np.clip((t / self.h).astype(int), 0, len(self.u) - 1)
        tau = t - k * self.h
        u = self.u[k]
        sdd = self.sdd[k] + tau * u
        sd = self.sd[k] + tau * self.sdd[k] + tau**2 / 2 * u
        s = self.s[k] + tau * self.sd[k] + tau**2 / 2 * self.sdd[k] + tau**3 / 6 * u
        return s, np.maximum(sd, 0.0), sdd, u


class PathFunctions:
    """The joint path's functions of s as CasADi interpolants: q', q'' and the torque
    coefficients a, b, c (each n), and the task frame's p', p'', w' (each 3)."""

    def __init__(self, path: Any, dyn: Any, motion: Any, s0: float, s1: float) -> None:
        grid = np.linspace(s0, s1, FUNCTION_GRID)
        q, q1, q2 = path(grid), path(grid, 1), path(grid, 2)
        zero = np.zeros_like(q1)
        c = dyn.rnea_rows(q, zero, zero)
        a = dyn.rnea_rows(q, zero, q1) - c
        b = dyn.rnea_rows(q, q1, q2) - c
        p1, w1, p2 = motion.at(q, q1, q2)
        self.grid = grid
        self.f = {name: ca.interpolant(name, INTERPOLANT, [grid], np.ascontiguousarray(v).ravel(order="C"))
                  for name, v in (("q1", q1), ("q2", q2), ("a", a), ("b", b), ("c", c), ("p1", p1),
                                  ("p2", p2), ("w1", w1))}
        self.n = q1.shape[1]


def knot_uses(pf: PathFunctions, lim: TimingLimits, jerk: np.ndarray, V: np.ndarray) -> ca.Function:
    """(s, sd, sdd, u_before, u_after) -> every limit's signed use at a knot (each must lie in
    [-1, 1]), and the frame speeds' and acceleration's (in [0, 1])."""
    s, sd, sdd, ub, ua = (ca.SX.sym(x) for x in ("s", "sd", "sdd", "ub", "ua"))
    f = pf.f
    q1, q2 = f["q1"](s), f["q2"](s)
    q3 = ca.jacobian(q2, s)  # the smooth interpolant's derivative (the spline's own is piecewise constant)
    rows = [q1 * sd / lim.velocity, (q1 * sdd + q2 * sd**2) / lim.acceleration,
            (q1 * ub + 3 * q2 * sd * sdd + q3 * sd**3) / jerk, (q1 * ua + 3 * q2 * sd * sdd + q3 * sd**3) / jerk]
    if np.all(np.isfinite(lim.torque)):
        rows.append((f["a"](s) * sdd + f["b"](s) * sd**2 + f["c"](s) + V * q1 * sd) / lim.torque)
    signed = ca.vertcat(*rows)
    frame = []
    for kind, value in lim.frame:
        if kind == "tcp_acceleration":
            acc = f["p1"](s) * sdd + f["p2"](s) * sd**2
            frame.append(ca.sumsqr(acc) / value**2)
        else:
            rate = f["w1"](s) if kind == "tcp_angular_speed" else f["p1"](s)
            frame.append(ca.sumsqr(rate) * sd**2 / value**2)
    return ca.Function("uses", [s, sd, sdd, ub, ua], [signed, ca.vertcat(*frame) if frame else ca.SX(0, 1)])


def solve_profile(pf: PathFunctions, lim: TimingLimits, jerk: np.ndarray, V: np.ndarray, start: Profile,
                  duration: float | None) -> Profile:
    """The time-minimal (or `duration`-long) jerk-limited profile, from `start`."""
    M = len(start.u)
    opti = ca.Opti()
    T = opti.variable()
    s, sd, sdd, u = opti.variable(M + 1), opti.variable(M + 1), opti.variable(M + 1), opti.variable(M)
    h = T / M
    opti.subject_to([s[1:] == s[:-1] + h * sd[:-1] + h**2 / 2 * sdd[:-1] + h**3 / 6 * u,
                     sd[1:] == sd[:-1] + h * sdd[:-1] + h**2 / 2 * u, sdd[1:] == sdd[:-1] + h * u])
    opti.subject_to([s[0] == pf.grid[0], s[M] == pf.grid[-1], sd[0] == 0, sd[M] == 0, sdd[0] == 0, sdd[M] == 0])
    opti.subject_to([sd >= 0, T >= tolerances.SAME_TIME])
    uses = knot_uses(pf, lim, jerk, V).map(M + 1)
    ub, ua = ca.vertcat(0, u), ca.vertcat(u, 0)
    signed, frame = uses(s.T, sd.T, sdd.T, ub.T, ua.T)
    opti.subject_to(opti.bounded(-1, ca.vec(signed), 1))
    if frame.numel():
        opti.subject_to(ca.vec(frame) <= 1)
    if duration is not None:
        opti.subject_to(T - duration == 0)
    opti.minimize(T)
    for var, value in ((T, start.duration), (s, start.s), (sd, start.sd), (sdd, start.sdd), (u, start.u)):
        opti.set_initial(var, value)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": tolerances.JERK_IPOPT,
                                                  "acceptable_tol": 10 * tolerances.JERK_IPOPT,
                                                  "acceptable_iter": 5, "max_iter": JERK_ITERATIONS})
    try:
        sol = opti.solve()
    except RuntimeError:
        raise TimingError("no jerk-limited time law found under timing.jerk_limit and the other limits "
                          f"(Ipopt: {opti.stats().get('return_status')}); raise timing.jerk_limit") from None
    return Profile(float(sol.value(T)) / M, *(np.asarray(sol.value(x), dtype=float).ravel() for x in (s, sd, sdd, u)))


def smooth_start(pf: PathFunctions, lim: TimingLimits, jerk: np.ndarray, V: np.ndarray, intervals: int,
                 duration: float) -> Profile:
    """A feasible start: the septic smooth step s = s_0 + (s_1 - s_0) p(t / T), p = 35 x^4 - 84 x^5
    + 70 x^6 - 20 x^7 (rest to rest, zero acceleration and jerk at both ends), over the shortest
    T >= `duration` (doubling) at which every knot keeps every limit."""
    x = np.linspace(0.0, 1.0, intervals + 1)
    p = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
    s0, s1 = float(pf.grid[0]), float(pf.grid[-1])
    uses = knot_uses(pf, lim, jerk, V).map(intervals + 1)
    T = max(duration, tolerances.SAME_TIME)
    for _ in range(40):
        d = [(s1 - s0) * p.deriv(k)(x) / T**k for k in range(4)]
        u = np.diff(d[2]) * intervals / T
        signed, frame = (np.asarray(v, dtype=float) for v in uses(s0 + d[0], d[1], d[2], np.r_[0.0, u],
                                                                       np.r_[u, 0.0]))
        worst = max(float(np.abs(signed).max(initial=0.0)), float(np.sqrt(frame.max(initial=0.0))))
        if worst <= 1.0:
            break
        T *= min(2.0, max(1.05, worst ** (1 / 3)))
    return Profile(T / intervals, s0 + d[0], d[1], d[2], u)
