"""An independent per-sample reference for tolerance tasks: SLSQP (scipy) minimising the
criterion at each sample subject to the exact rows and the region's bounds, all computed
from Pinocchio's frame placement (not from redplan's CasADi rows), warm-started along
the path."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

AXES = ("x", "y", "z")


def pose(pr, q):
    M = pr.robot.frame_placement(q, pr.taskspace.frame)
    return M.rotation, M.translation


def deviation(pr, k, q):
    """(offset d in the target's or world's axes (3,), twist, swing) at sample k."""
    s, reg = pr.samples, pr.taskspace.spec.tolerance
    R, p = pose(pr, q)
    full = np.zeros(3)
    for i, c in enumerate(pr.taskspace.spec.positions):
        full[AXES.index(c)] = p[AXES.index(c)] - s.positions[k, i]
    a = np.eye(3)["xyz".index(pr.taskspace.spec.axis)]
    if s.rotations is not None:
        Rd = s.rotations[k]
        E = Rd.T @ R
        d = Rd.T @ full if reg.frame == "target" else full
        v = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        twist = 2 * np.arctan2(a @ v, 1 + np.trace(E))  # the quaternion's angle about a
        target = Rd @ a
    else:
        d, twist, target = full, 0.0, s.directions[k] / np.linalg.norm(s.directions[k])
    ra = R @ a
    swing = np.arctan2(np.linalg.norm(np.cross(target, ra)), target @ ra)
    return d, twist, swing


def constraints(pr, k):
    reg = pr.taskspace.spec.tolerance
    box = reg.box or (0.0, 0.0, 0.0)
    pos = set(pr.taskspace.spec.positions)

    def eq(q):
        d, twist, swing = deviation(pr, k, q)
        rows = [] if reg.radius else [d[i] for i in range(3) if box[i] == 0 and (
            AXES[i] in pos or reg.frame == "target")]
        if pr.taskspace.spec.orientation == "full":
            if not reg.twist_tolerated:
                rows.append(twist)
            if not reg.swing_tolerated:
                R, _ = pose(pr, q)
                a = "xyz".index(pr.taskspace.spec.axis)
                Ea = pr.samples.rotations[k].T @ R[:, a]
                rows += [Ea[i] for i in range(3) if i != a]
        elif not reg.swing_tolerated:
            rows.append(swing)
        return np.array(rows)

    def ineq(q):
        d, twist, swing = deviation(pr, k, q)
        rows = [w - abs(d[i]) for i, w in enumerate(box) if w > 0]
        if reg.radius:
            rows.append(reg.radius ** 2 - d @ d)
        if reg.twist_tolerated and not reg.twist_free:
            rows += [twist - reg.about_axis[0], reg.about_axis[1] - twist]
        if reg.swing_tolerated:
            rows.append(np.cos(swing) - np.cos(reg.cone))
        return np.array(rows)

    return [{"type": "eq", "fun": eq}, {"type": "ineq", "fun": ineq}]


def objective(pr, q) -> float:
    """The top level's objective: sum of w_i L_i / scale_i, a criterion to maximise negated."""
    return float(sum(t.sign * t.weight * t.bound.values(q[None])[0] / t.scale for t in pr.levels[0].objectives))


def clearance_row(pr):
    """The environment's margin as one more inequality: coal's smallest distance over every
    checked pair (Pinocchio's geometry model, not redplan's sphere cover) less the margin."""
    def fun(q):
        return np.array([min(pr.scene.pair_distances(q).values()) - pr.margin])

    return {"type": "ineq", "fun": fun}


def per_sample(pr, q0: np.ndarray, samples, *, clearance: bool = False) -> dict[int, tuple[float, np.ndarray]]:
    """{sample: (objective, q)}: SLSQP at each of `samples` in order, warm-started from the
    previous optimum (the first from q0); with `clearance`, the environment's margin too."""
    lo, hi = pr.robot.bounds.lower, pr.robot.bounds.upper
    out = {}
    q = q0.copy()
    unit = max(abs(objective(pr, q0)), 1e-12)  # a positive factor: the same minimiser, a well-scaled objective
    for k in samples:
        extra = [clearance_row(pr)] if clearance else []
        res = minimize(lambda x: objective(pr, x) / unit, q, constraints=constraints(pr, k) + extra,
                       bounds=list(zip(lo, hi, strict=True)), method="SLSQP",
                       options={"ftol": 1e-12, "maxiter": 500})
        cons = constraints(pr, k)
        feasible = np.abs(cons[0]["fun"](res.x)).max(initial=0) < 1e-8 and cons[1]["fun"](res.x).min(
            initial=1) > -1e-8
        assert res.success or (res.status == 8 and feasible), res.message  # 8: converged to line-search precision
        q = res.x
        out[k] = (float(res.fun) * unit, q.copy())
    return out
