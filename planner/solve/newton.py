"""Newton's method at a run of consecutive samples in one compiled CasADi call.

See `NewtonSweep`; the caller (`planner.solve.continuation`) validates each run
and hands the first rejected sample to `planner.solve.sample.SampleSolver`.
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from planner.numerics.codegen import NumpyFunction, compiled_lazily
from planner.solve.formulation import Formulation

CHUNKS = (4, 8, 16, 32, 64)  # samples per compiled Newton sweep; the size adapts to failures


# Per sample: chord iterations with the previous sample's KKT matrix (residuals only, no
# second derivatives) before the Newton step (see `NewtonSweep`).
SWEEP_CHORD_IT = 2


class SweepRun(NamedTuple):
    """One sweep's samples: W = [q; mu; nu] (rows), KKT residual max-norms (inf where the
    sweep failed), Lagrangian Hessians H (N x n x n) and constraint Jacobians C (N x (m + k) x n)."""

    W: np.ndarray
    R: np.ndarray
    H: np.ndarray
    C: np.ndarray


class NewtonSweep:
    """Newton's method at a run of consecutive samples in one CasADi call.

    One step of the sweep is the continuation at one sample: the secant predictor
    z = 2 z_{k-1} - z_{k-2} (joints and multipliers), then the KKT system with a given
    set of joints held at a bound,
        Fr(z) = [(1 - a) o (dL/dq - C^T mu) + a o (q - b); c] = 0,
    a_i = 1 for a held joint (b_i its bound), else 0, solved by `SWEEP_CHORD_IT` chord
    iterations z <- z - K_prev^-1 Fr(z) with the previous sample's KKT matrix K_prev (each
    taken only where it lowers the residual's max-norm), one Newton step with the matrix K
    at the chord's end and one chord iteration with K. The matrix costs the criterion's
    second derivatives, ten to twenty times a residual, and the step needs it once anyway
    (it is the step's output): the chord contracts by about |K^-1 (K - K_prev)|, the change
    of the matrix over one sample, the Newton step squares what is left and the last chord
    iteration cubes it, so a step costs one matrix and SWEEP_CHORD_IT + 3 residuals where
    plain Newton would cost a matrix per iteration. Where the matrix changes fast (a joint
    limit engaging on a coarse path) the chord does not contract and the sample goes to the
    careful path below.

    The bound multipliers follow after the solve, nu = a o (dL/dq - C^T mu): they enter the
    full system [dL/dq - C^T mu - nu; c; a o (q - b) + (1 - a) o nu] linearly, so the
    iterates in (q, mu) are the same and the linear solves are n unknowns smaller.
    `mapaccum` chains the steps, so a run of samples costs one call instead of a Python loop
    with several calls per iteration. Each step also returns its KKT matrix K (at the
    chord's end, one Newton step from the solution), whose blocks are the Lagrangian Hessian
    and the constraint Jacobian the second-order test needs.

    A step is compiled when a C compiler is available
    (`planner.numerics.codegen`; CasADi's rootfinder cannot be code-generated, and its structural
    rank check rejects a task row with a zero Jacobian, e.g. z of a planar arm). The
    caller validates the run afterwards (residual, limits, step, multiplier signs,
    second-order condition) and hands the first rejected sample to `SampleSolver`, whose
    damped Newton, active-set Newton and per-sample optimiser handle folds and changes of
    the active set.
    """

    def __init__(self, form: Formulation) -> None:
        self.form = form
        key = form.derived_key(f"sweep_step chord {SWEEP_CHORD_IT}", __name__)
        self.step = compiled_lazily("sweep_step", key, lambda: _sweep_step(form))
        self._sweeps: dict[int, NumpyFunction] = {}  # by run size, at most len(CHUNKS)

    def sweep(self, size: int) -> NumpyFunction:
        """`size` steps chained, called on numpy arrays (no DM conversion of the results)."""
        if size not in self._sweeps:
            self._sweeps[size] = NumpyFunction(self.step.mapaccum(f"sweep{size}", size))
        return self._sweeps[size]

    def run(self, w_prev: np.ndarray, z_prev2: np.ndarray, K_prev: np.ndarray, U: np.ndarray) -> SweepRun:
        """The samples whose [p; hd; a; b] are the rows of U, from the previous sample's
        w = [q; mu; nu] and KKT matrix dF/dz (without held joints), and the one before's z = [q; mu]."""
        size = next((c for c in CHUNKS if c >= len(U)), CHUNKS[-1])
        pad = np.vstack([U, np.repeat(U[-1:], size - len(U), axis=0)])  # repeated last sample: converges at once
        n, nz = self.form.n, self.form.z_size
        try:
            X, R = self.sweep(size)(np.concatenate([w_prev, z_prev2, K_prev.ravel(order="F")]), pad.T)
        except RuntimeError:  # a singular Newton matrix stops the compiled sweep: the careful path decides
            nan = np.full((len(U), nz, nz), np.nan)
            return SweepRun(np.full((len(U), nz + n), np.nan), np.full(len(U), np.inf), nan[:, :n, :n], nan[:, n:, :n])
        K = X[2 * nz + n :, : len(U)].T.reshape(len(U), nz, nz).transpose(0, 2, 1)  # columns were stacked
        return SweepRun(X[: nz + n, : len(U)].T, R.ravel()[: len(U)], K[:, :n, :n], K[:, n:, :n])


def _sweep_step(form: Formulation) -> ca.Function:
    """One step of the sweep as one function: X = [z_{k-1}; nu_{k-1}; z_{k-2}; vec(K_{k-1})],
    U = [p_k; hd; a; b] -> (the next state [z; nu; z_{k-1}; vec(K)], the residual max-norm);
    K = dF/dz of the KKT system without held joints, stacked by columns."""
    n, nz = form.n, form.z_size
    n_p, n_h = form.p.shape[0], form.hd.shape[0]
    z = ca.SX.sym("z", nz)  # [q; mu]
    par = ca.SX.sym("par", n_p + n_h + 3 * n)  # [p; hd; q_prev; a; b]
    a, bnd = par[n_p + n_h + n : n_p + n_h + 2 * n], par[n_p + n_h + 2 * n :]
    F, Jz = form.kkt(z, par[:n_p], par[n_p : n_p + n_h], par[n_p + n_h : n_p + n_h + n])
    Fr = ca.vertcat((1 - a) * F[:n] + a * (z[:n] - bnd), F[n:])
    K = ca.SX.sym("K", nz, nz)
    held = ca.vertcat(ca.diag(1 - a) @ K[:n, :] + ca.horzcat(ca.diag(a), ca.SX(n, nz - n)), K[n:, :])
    with_held = ca.Function("with_held", [K, par], [held])
    # common subexpressions merged: the derivative graphs repeat many
    residual = ca.Function("kkt_residual", [z, par], [Fr, F], {"cse": True})  # no second derivatives
    matrix = ca.Function("kkt_matrix", [z, par], [Jz], {"cse": True})
    X = ca.MX.sym("X", 2 * nz + n + nz * nz)
    U = ca.MX.sym("U", n_p + n_h + 2 * n)
    z1, z2 = X[:nz], X[nz + n : 2 * nz + n]
    pk = ca.vertcat(U[: n_p + n_h], z1[:n], U[n_p + n_h :])
    K_prev_inv = ca.solve(with_held(ca.reshape(X[2 * nz + n :], nz, nz), pk), ca.MX.eye(nz), "qr")
    zi = 2 * z1 - z2  # the secant predictor, multipliers included (the chord does not fix them in one step)
    Fi = residual(zi, pk)[0]
    for _ in range(SWEEP_CHORD_IT):  # monotone: a step that raises the residual's max-norm is not taken
        zt = zi - K_prev_inv @ Fi
        Ft = residual(zt, pk)[0]
        better = ca.mmax(ca.fabs(Ft)) < ca.mmax(ca.fabs(Fi))
        zi, Fi = ca.if_else(better, zt, zi), ca.if_else(better, Ft, Fi)
    Jz_i = matrix(zi, pk)
    K_inv = ca.solve(with_held(Jz_i, pk), ca.MX.eye(nz), "qr")
    zi = zi - K_inv @ Fi
    zi = zi - K_inv @ residual(zi, pk)[0]
    Fr_i, F_i = residual(zi, pk)
    nu = pk[n_p + n_h + n : n_p + n_h + 2 * n] * F_i[:n]
    return ca.Function("sweep_step", [X, U], [ca.vertcat(zi, nu, z1, ca.vec(Jz_i)), ca.mmax(ca.fabs(Fr_i))])
