"""The criteria catalogue (names and parameters are the task file's contract; the README lists them).

Every quantity is in the user's coordinates theta: J is the m x n
task Jacobian, M the joint inertia matrix, G the gravity torque, all with
respect to theta.
"""

from __future__ import annotations

from typing import ClassVar

import casadi as ca
import numpy as np

from planner import tolerances
from planner.criteria.base import Context, Criterion, Param, Sense, as_entry
from planner.errors import CriterionParameterError, NotApplicableError
from planner.model.robots import Coupling
from planner.model.spheres import smooth_min
from planner.numerics import spd


def _diag(w: np.ndarray | None) -> ca.DM:
    """diag(w) of a weight vector (given, or filled by `Criterion.vector`)."""
    if w is None:
        raise ValueError("weights needed")
    return ca.DM(np.diag(w))


def sym_eig_extreme(A: ca.SX, which: str) -> ca.SX:
    """Largest or smallest eigenvalue of a symmetric 1x1, 2x2 or 3x3 expression.

    Closed forms (the 3x3 one is the trigonometric solution of the
    characteristic cubic); smooth wherever the extreme eigenvalue is simple.
    """
    k = A.shape[0]
    if k == 1:
        return A[0, 0]
    if k == 2:
        mean = 0.5 * (A[0, 0] + A[1, 1])
        rad = ca.sqrt((0.5 * (A[0, 0] - A[1, 1])) ** 2 + A[0, 1] ** 2)
        return mean + rad if which == "max" else mean - rad
    if k == 3:
        q = ca.trace(A) / 3
        B = A - q * ca.SX.eye(3)
        p = ca.sqrt(ca.sumsqr(B) / 6)
        r = ca.fmin(ca.fmax(ca.det(B / p) / 2, -1 + tolerances.ACOS_CLAMP), 1 - tolerances.ACOS_CLAMP)
        ang = ca.acos(r) / 3
        if which == "max":
            return q + 2 * p * ca.cos(ang)
        return q + 2 * p * ca.cos(ang + 2 * np.pi / 3)
    raise ValueError("closed-form eigenvalues only for sizes 1-3")


class Gravity(Criterion):
    """Weighted gravity torque, L = G(theta)^T W G(theta)  (`gravity`).

    G [N m] is the gravity torque in user coordinates (G_theta = S^T G_q);
    W = diag(weights) [dimensionless]. Minimising it keeps the arm's static
    load low; with weights [0, 0, 1] on the planar arm (absolute angles) it is
    (5 g cos th3)^2, whose optimality condition is sin(th2 - th1) sin(2 th3) = 0.
    """

    name = "gravity"
    needs_masses = True
    summary = "weighted squared gravity torque of the arm's own weight"
    formula = "G^T W G"
    unit = "N^2 m^2"
    params = (Param("weights", "n", "-", "weight per joint", positive=False, nonnegative=True),)

    def expression(self, ctx: Context) -> ca.SX:
        W = _diag(self.vector(ctx, "weights", fill=1.0))
        return ctx.G.T @ W @ ctx.G


class PayloadGravity(Criterion):
    """Payload torque, L = tau_p^T W tau_p with tau_p = -p J_v^T g .

    p [kg] is a point payload at the task frame's origin, J_v the 3 x n linear
    Jacobian of that origin, g [m/s^2] the model's gravity vector; tau_p [N m].
    """

    name = "payload_gravity"
    summary = "weighted squared joint torque due to a payload at the task frame"
    formula = "tau_p^T W tau_p, tau_p = -p J_v^T g"
    unit = "N^2 m^2"
    params = (
        Param("mass", "scalar", "kg", "payload mass", default=1.0, positive=True),
        Param("weights", "n", "-", "weight per joint", nonnegative=True),
    )

    def expression(self, ctx: Context) -> ca.SX:
        W = _diag(self.vector(ctx, "weights", fill=1.0))
        g = ca.DM(ctx.robot.model.gravity.linear)
        tau = -self.scalar("mass") * ctx.Jv.T @ g
        return tau.T @ W @ tau


class JointInertia(Criterion):
    """Diagonal entry of the joint inertia matrix, h = M_ii(theta), tracked.

    h [kg m^2]; `value` defaults to M_ii at the initial configuration. On the
    planar arm in relative joints M_11 = 40 + 30 cos(th2-th1) + 10 cos(th3-th2)
    + 10 cos(th3-th1) (case 3.3).
    """

    name = "joint_inertia"
    needs_masses = True
    summary = "hold one diagonal entry M_ii of the joint inertia matrix at a value"
    formula = "h = M_ii"
    unit = "kg m^2"
    params = (
        Param("joint", "joint", "-", "joint name or 1-based index", default=1),
        Param("value", "scalar", "kg m^2", "desired value (default: initial)"),
    )
    default_sense = "track"
    senses = ("track", "min", "max")

    def expression(self, ctx: Context) -> ca.SX:
        i = ctx.robot.joint_index(self.values["joint"], field=f"criterion {self.name!r}, parameter 'joint'")
        return ctx.M[i, i]


class InertiaCoupling(Criterion):
    """Dynamic coupling between joints, L = sum_{i != j} M_ij^2 .

    M [kg m^2] in user coordinates; small coupling decouples the joints' dynamics.
    """

    name = "inertia_coupling"
    needs_masses = True
    summary = "sum of squared off-diagonal joint inertia entries"
    formula = "sum_{i!=j} M_ij^2"
    unit = "kg^2 m^4"

    def expression(self, ctx: Context) -> ca.SX:
        M = ctx.M
        return ca.sumsqr(M) - ca.sumsqr(ca.diag(M))


class EEMass(Criterion):
    """Effective end-effector mass (`ee_mass`).

    Lambda = (J M^-1 J^T)^-1 is the end-effector mass matrix [kg, kg m^2].
    - spectral: L = sigma_1(J) / lambda_min(J M^-1 J^T) = sigma_1(J) lambda_max(Lambda);
    - trace:    L = sqrt(tr(J J^T)) tr(Lambda), a smooth upper bound of the spectral form.
    The spectral variant uses closed-form eigenvalues and needs m <= 3; the
    default is spectral for m <= 3 and trace otherwise.
    """

    name = "ee_mass"
    needs_masses = True
    summary = "effective mass felt at the end effector (times the Jacobian's gain)"
    formula = "sigma_1(J) / lambda_min(J M^-1 J^T)  |  sqrt(tr JJ^T) tr((J M^-1 J^T)^-1)"
    unit = "kg m"
    params = (Param("variant", "choice", "-", "spectral or trace", choices=("spectral", "trace")),)

    def expression(self, ctx: Context) -> ca.SX:
        variant = self.values["variant"] or ("spectral" if ctx.m <= 3 else "trace")
        A = ctx.Lambda_inv
        if variant == "spectral":
            if ctx.m > 3:
                raise NotApplicableError(
                    self.name, "variant", f"'spectral' needs at most 3 task rows (have {ctx.m}); use 'trace'"
                )
            sigma1 = ca.sqrt(sym_eig_extreme(ctx.J @ ctx.J.T, "max"))
            return sigma1 / sym_eig_extreme(A, "min")
        return ca.sqrt(ca.sumsqr(ctx.J)) * spd.inverse_trace(spd.ldl(A))


class MechanicalAdvantage(Criterion):
    """Joint torque needed per unit task force (`mechanical_advantage`).

    With a task force direction u (m, unit-free): L = (J^T u)^T W (J^T u), the
    weighted squared joint torques [N^2 m^2 per N^2] that balance a unit force
    along u (tau = J^T F). Without u: the bound L = ||J||_F^2. Minimising L
    maximises the mechanical advantage. Case 3.1: u = [0, 1], W = diag(1, 0, 0)
    gives tau_1 = cos th1.
    """

    name = "mechanical_advantage"
    summary = "joint torque per unit task force (minimise = maximise advantage)"
    formula = "(J^T u)^T W (J^T u)  |  ||J||_F^2"
    unit = "m^2"
    params = (
        Param("force_direction", "m", "-", "task force direction u (optional)"),
        Param("weights", "n", "-", "weight per joint", nonnegative=True),
    )

    def expression(self, ctx: Context) -> ca.SX:
        u = self.vector(ctx, "force_direction")
        if u is None:
            return ca.sumsqr(ctx.J)
        if not np.any(u):
            raise CriterionParameterError(self.name, "force_direction", "must not be zero")
        W = _diag(self.vector(ctx, "weights", fill=1.0))
        tau = ctx.J.T @ ca.DM(u)
        return tau.T @ W @ tau


class VelocityRatio(Criterion):
    """Task speed per unit joint speed (`velocity_ratio`).

    With a joint-velocity direction e (n): L = e^T J^T J e [m^2/rad^2]; without:
    ||J||_F^2. Sense is stated: `max` (default, a fast arm) or `min` (fine motion).
    """

    name = "velocity_ratio"
    summary = "squared task speed per unit joint speed (sense max by default)"
    formula = "e^T J^T J e  |  ||J||_F^2"
    unit = "m^2"
    params = (Param("joint_velocity_direction", "n", "-", "joint velocity direction e (optional)"),)
    default_sense = "max"
    senses = ("max", "min")

    def expression(self, ctx: Context) -> ca.SX:
        e = self.vector(ctx, "joint_velocity_direction")
        if e is None:
            return ca.sumsqr(ctx.J)
        if not np.any(e):
            raise CriterionParameterError(self.name, "joint_velocity_direction", "must not be zero")
        v = ctx.J @ ca.DM(e)
        return ca.dot(v, v)


class Sensitivity(Criterion):
    """Task error caused by joint errors (`sensitivity`).

    With joint errors d (n, in the file's angle unit): dY = J d and
    L = d^T J^T W J d [m^2]; without: the bound tr(J^T W J). W = diag(weights)
    over task rows. Case 3.5: d = [5, 1, 1] deg, W = diag(0, 1) gives
    L = (d1 cos th1 + d2 cos th2 + d3 cos th3)^2.
    """

    name = "sensitivity"
    summary = "squared task error caused by joint errors"
    formula = "d^T J^T W J d  |  tr(J^T W J)"
    unit = "m^2"
    params = (
        Param("joint_errors", "n", "rad", "joint errors d (optional)", angle=True),
        Param("weights", "m", "-", "weight per task row", nonnegative=True),
    )

    def expression(self, ctx: Context) -> ca.SX:
        W = _diag(self.vector(ctx, "weights", fill=1.0))
        d = self.vector(ctx, "joint_errors")
        if d is None:
            return ca.trace(ctx.J.T @ W @ ctx.J)
        dy = ctx.J @ ca.DM(d)
        return dy.T @ W @ dy


class Compliance(Criterion):
    """Task compliance of joint springs, C = J K^-1 J^T (`compliance`).

    K = diag(stiffness) [N m/rad] acts on the user's joint coordinates. Without
    `entry`: L = ||C||_F^2 [m^2/N^2], minimised; with `entry` [i, j] (1-based):
    h = c_ij [m/N] tracked at `value` (default: initial). Case 3.4 (stiffness
    0.1 at every absolute joint): c_22 = 10 (cos^2 th1 + cos^2 th2 + cos^2 th3).
    """

    name = "compliance"
    summary = "tip compliance of joint springs (Frobenius norm, or track one entry)"
    formula = "||J K^-1 J^T||_F^2  |  c_ij"
    unit = "m^2/N^2"
    params = (
        Param("stiffness", "n", "N m/rad", "joint stiffness per joint", positive=True),
        Param("entry", "entry", "-", "[i, j], 1-based: track this entry"),
        Param("value", "scalar", "m/N", "desired c_ij (default: initial)"),
    )
    senses = ("min", "max", "track")

    def _resolve_sense(self, sense: str | None) -> Sense:
        if sense is None:
            return "track" if self.values["entry"] is not None else "min"
        return super()._resolve_sense(sense)

    def expression(self, ctx: Context) -> ca.SX:
        k = self.vector(ctx, "stiffness", fill=1.0)
        C = ctx.J @ _diag(1.0 / np.asarray(k)) @ ctx.J.T
        entry = as_entry(self.name, self.values["entry"], ctx.m)
        if entry is None:
            return ca.sumsqr(C)
        return C[entry[0], entry[1]]


class Impact(Criterion):
    """Impulse of an impact along a surface normal (`impact`).

    For a unit normal n (m), restitution e and approach velocity v [m/s]:
    L = (1 + e) |n^T v| / (n^T J M^-1 J^T n) [N s]; the denominator is the
    inverse effective mass along n, so the impulse is that mass times the
    change of normal velocity.
    """

    name = "impact"
    needs_masses = True
    summary = "impulse of an impact along a surface normal"
    formula = "(1+e) |n^T v| / (n^T J M^-1 J^T n)"
    unit = "N s"
    params = (
        Param("normal", "m", "-", "surface normal in task coordinates (default: last position row)"),
        Param("restitution", "scalar", "-", "coefficient of restitution e", default=1.0, nonnegative=True),
        Param("approach_velocity", "m", "m/s", "velocity before impact (default: 1 m/s along n)"),
    )

    def expression(self, ctx: Context) -> ca.SX:
        nrm = self.vector(ctx, "normal")
        if nrm is None:
            npos = len(ctx.task.spec.positions)
            if npos == 0:
                raise NotApplicableError(self.name, "normal", "needed when the task has no position rows")
            nrm = np.zeros(ctx.m)
            nrm[npos - 1] = 1.0
        if np.linalg.norm(nrm) == 0:
            raise CriterionParameterError(self.name, "normal", "must not be the zero vector")
        nrm = nrm / np.linalg.norm(nrm)
        v = self.vector(ctx, "approach_velocity")
        v = nrm if v is None else v
        e = self.scalar("restitution")
        speed = abs(float(nrm @ v))
        nd = ca.DM(nrm)
        return (1 + e) * speed / (nd.T @ ctx.Lambda_inv @ nd)


class Manipulability(Criterion):
    """Yoshikawa's manipulability, L = sqrt(det(J J^T)) , maximised.

    J J^T [m^2 per rad^2 on position rows] is factored as L D L^T (`planner.numerics.spd`),
    det = prod D: O(m^3) operations where a cofactor expansion takes O(m!), which the
    criterion's second derivatives in the Newton systems multiply. Floored at 1e-16 under
    the root so that the gradient stays finite at singular configurations.
    """

    name = "manipulability"
    summary = "Yoshikawa manipulability measure (distance from singularity)"
    formula = "sqrt(det(J J^T))"
    unit = "m^m"
    default_sense = "max"
    senses = ("max", "min")

    def expression(self, ctx: Context) -> ca.SX:
        return ca.sqrt(ca.fmax(spd.det(spd.ldl(ctx.J @ ctx.J.T)), tolerances.DET_FLOOR))


class JointLimits(Criterion):
    """Distance from mid-range, L = sum_i ((q_i - mid_i) / range_i)^2 .

    Over the model joints with finite limits [rad or m, normalised to 1].
    """

    name = "joint_limits"
    summary = "normalised squared distance of the joints from mid-range"
    formula = "sum ((q_i - mid_i)/range_i)^2"
    unit = "-"

    def expression(self, ctx: Context) -> ca.SX:
        lo, hi = ctx.robot.lower, ctx.robot.upper
        finite = np.isfinite(lo) & np.isfinite(hi)
        if not finite.any():
            raise NotApplicableError(self.name, "-", f"robot {ctx.robot.name!r} has no finite joint limits")
        q = ctx.sym.q
        idx = np.flatnonzero(finite)
        mid, rng = 0.5 * (lo[idx] + hi[idx]), hi[idx] - lo[idx]
        terms = [((q[int(i)] - c) / w) ** 2 for i, c, w in zip(idx, mid, rng, strict=True)]
        return ca.sum1(ca.vertcat(*terms))


class Posture(Criterion):
    """Distance from a reference posture, L = (theta - theta_ref)^T W (theta - theta_ref).

    theta_ref (n, file's angle unit) defaults to the initial configuration;
    W = diag(weights) [1/rad^2].
    """

    name = "posture"
    summary = "weighted squared distance from a reference posture"
    formula = "(theta - ref)^T W (theta - ref)"
    unit = "rad^2"
    params = (
        Param("reference", "n", "rad", "reference posture (default: initial)", angle=True),
        Param("weights", "n", "-", "weight per joint", nonnegative=True),
    )

    def uses_start(self) -> bool:
        return self.values["reference"] is None

    def expression(self, ctx: Context) -> ca.SX:
        W = _diag(self.vector(ctx, "weights", fill=1.0))
        ref = self.vector(ctx, "reference")
        if ref is None:
            ref = ctx.robot.theta(ctx.q0)
        d = ctx.user.theta - ca.DM(ref)
        return d.T @ W @ d


class Clearance(Criterion):
    """The seed's collision-avoidance additional task: a smooth minimum of the
    distances between the links and the obstacles,

        L = -s log sum_i exp(-min(d_i, influence) / s)    [m], sense max,

    d_i the distance from each sphere covering a link (a planar arm's capsules, a URDF robot's
    sphere cover: never farther than the link itself) to each chosen obstacle. L is at most the
    smallest d_i and within s log(count) of it; pairs farther apart than `influence` count as
    `influence` (no gradient). Self-collision pairs are not in it (the environment's margin
    keeps them).
    """

    name = "clearance"
    summary = "smooth minimum of the link-obstacle distances (maximise)"
    formula = "-s log sum exp(-min(d_i, influence)/s)"
    unit = "m"
    default_sense = "max"
    senses = ("max",)
    params = (
        Param("obstacles", "names", "-", "obstacle names (default: all)"),
        Param("influence", "scalar", "m", "pairs farther apart do not count", default=0.2, positive=True),
        Param("softness", "scalar", "m", "s: how smooth the minimum is", default=0.01, positive=True),
    )

    def expression(self, ctx: Context) -> ca.SX:
        scene = ctx.scene
        if scene is None or not scene.specs:
            raise NotApplicableError(self.name, "obstacles", "the task has no environment.obstacles")
        names = self.values["obstacles"]
        if names is not None and (not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names)):
            raise CriterionParameterError(self.name, "obstacles", f"expected a list of obstacle names, got {names!r}")
        chosen = scene.obstacle_index(list(names) if names is not None else None, "obstacles")
        s, reach = self.scalar("softness"), self.scalar("influence")
        d = ca.vertcat(*[scene.specs[o].distance_from(c) - r for c, r in scene.link_spheres(ctx.sym)
                         for o in chosen])
        return smooth_min(ca.fmin(d, reach), s)


class JointCoupling(Criterion):
    """A robot file's `<mimic>` joint on the planned chain, h = q_follower - multiplier q_leader,
    tracked at h_d = offset on the top priority: an exact equality of the plan (a row of the
    constraints c = [e; h - h_d]), so the follower is not a spare joint. Not a user's criterion:
    the problem adds one per `Robot.couplings`, named `coupling_<follower>`."""

    name = "coupling"
    summary = "a mimic joint follows its leader"
    formula = "q_follower - multiplier q_leader = offset"
    unit = "rad|m"
    default_sense = "track"
    senses = ("track",)
    coupling: ClassVar[Coupling]

    def expression(self, ctx: Context) -> ca.SX:
        c, names = self.coupling, ctx.robot.joint_names
        q = ctx.sym.q
        return q[names.index(c.follower)] - c.multiplier * q[names.index(c.leader)]

    def target(self, ctx: Context, expr: ca.SX) -> float:
        return float(self.coupling.offset)


def coupling_criterion(coupling: Coupling) -> Criterion:
    """The `JointCoupling` of one coupled joint (a class per follower, for its name)."""
    cls = type(f"Coupling_{coupling.follower}", (JointCoupling,),
               {"name": f"coupling_{coupling.follower}", "coupling": coupling})
    return cls(sense="track")


CATALOGUE: dict[str, type[Criterion]] = {
    c.name: c
    for c in (
        Gravity,
        PayloadGravity,
        JointInertia,
        InertiaCoupling,
        EEMass,
        MechanicalAdvantage,
        VelocityRatio,
        Sensitivity,
        Compliance,
        Impact,
        Manipulability,
        JointLimits,
        Posture,
        Clearance,
    )
}
