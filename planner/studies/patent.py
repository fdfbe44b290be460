"""The patent's case studies side by side with redplan's plans (results/README.md).

Every number of the patent's text is set against redplan's, computed from the
plan files `redplan results` writes and from closed forms of the patent's arm
(unit links of 10 kg, absolute angles theta). Case 3.6's figures
are reproduced by a side computation that mixes coordinates as the patent's
numbers imply; redplan's criteria stay physically consistent.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner.io.planfile import PlanFile, read_plan
from planner.model.sources import load_robot

Y_TIP = (1 + np.sqrt(7)) / np.sqrt(2)  # cases 3.5 and 3.6: the tip at (0, Y_TIP)
S = np.eye(3) - np.eye(3, k=-1)  # relative joints q = S theta


@dataclass(frozen=True)
class Row:
    case: str
    quantity: str
    patent: str
    redplan: str
    difference: str


def elbow_up(theta1: float, tip: tuple[float, float] = (0.0, Y_TIP), elbow: int = 1) -> np.ndarray | None:
    """Absolute angles reaching `tip` with link 1 at theta1 on the elbow-up branch (th2 < th3;
    `elbow=-1`: the elbow-down branch)."""
    px, py = tip[0] - np.cos(theta1), tip[1] - np.sin(theta1)
    D = np.hypot(px, py)
    if D > 2:
        return None
    a, b = np.arctan2(py, px), np.arccos(min(D / 2, 1.0))
    return np.array([theta1, a - elbow * b, a + elbow * b])


def self_motion_curve(count: int = 36001) -> tuple[np.ndarray, np.ndarray]:
    """The whole self-motion manifold at (0, Y_TIP), a closed curve: the elbow-up branch, then
    the elbow-down one backwards (they meet where links 2 and 3 align); and which rows are
    elbow-up."""
    t1 = np.radians(np.linspace(-180.0, 180.0, count))
    up = [x for x in (elbow_up(t) for t in t1) if x is not None]
    down = [x for x in (elbow_up(t, elbow=-1) for t in t1) if x is not None][::-1]
    return np.array(up + down), np.arange(len(up) + len(down)) < len(up)


def stationary_on_curve(values: np.ndarray) -> list[tuple[int, str]]:
    """(index, min|max) of the stationary points of values along a closed curve."""
    dv = np.diff(np.append(values, values[0]))
    idx = np.flatnonzero(np.sign(dv) != np.sign(np.roll(dv, 1)))
    return [(int(i), "min" if np.roll(dv, 1)[i] < 0 else "max") for i in idx]


def manifold(lo_deg: float = 45.0, hi_deg: float = 135.0, count: int = 9001) -> np.ndarray:
    """The elbow-up self-motion manifold at (0, Y_TIP) sampled over theta1 (count x 3, rad)."""
    rows = [elbow_up(t) for t in np.radians(np.linspace(lo_deg, hi_deg, count))]
    return np.array([r for r in rows if r is not None])


class _Arm:
    """Pinocchio's planar 3R arm: task Jacobian (x, y) and joint inertia in relative joints."""

    def __init__(self) -> None:
        self.robot = load_robot("planar3r")
        self.data = self.robot.model.createData()
        self.fid = self.robot.frame_id()

    def jacobian_inertia(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.robot.model, self.data
        q = S @ theta
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J = pin.getFrameJacobian(m, d, self.fid, pin.LOCAL_WORLD_ALIGNED)[:2]
        M = pin.crba(m, d, q)
        return J, np.triu(M) + np.triu(M, 1).T


def impulses(thetas: np.ndarray) -> dict[str, np.ndarray]:
    """Case 3.6's impulse 2 / (n^T J M^-1 J^T n), n = [0, 1], along `thetas`: consistent (any one
    coordinate system: the value is invariant), and with the absolute-angle Jacobian combined
    with the relative-joint inertia matrix (the mix that reproduces the patent's figures)."""
    arm, n = _Arm(), np.array([0.0, 1.0])
    out: dict[str, list[float]] = {"consistent": [], "absolute J, relative M": []}
    for th in thetas:
        Jq, Mq = arm.jacobian_inertia(th)
        Jth = Jq @ S
        out["consistent"].append(2 / (n @ Jq @ np.linalg.solve(Mq, Jq.T) @ n))
        out["absolute J, relative M"].append(2 / (n @ Jth @ np.linalg.solve(Mq, Jth.T) @ n))
    return {k: np.array(v) for k, v in out.items()}


def extremes(theta1_deg: np.ndarray, values: np.ndarray) -> list[tuple[float, float, str]]:
    """Interior local extrema (theta1 [deg], value, min|max) of a sampled curve."""
    dv = np.diff(values)
    idx = np.flatnonzero(np.sign(dv[1:]) != np.sign(dv[:-1])) + 1
    return [(float(theta1_deg[i]), float(values[i]), "min" if dv[i - 1] < 0 else "max") for i in idx]


def _deg(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in np.atleast_1d(v)) + "]"


def case_3_6_rows(plan_theta: np.ndarray) -> list[Row]:
    th = manifold()
    t1 = np.degrees(th[:, 0])
    imp = impulses(th)
    mixed, cons = imp["absolute J, relative M"], imp["consistent"]
    ext_m, ext_c = extremes(t1, mixed), extremes(t1, cons)
    i_m, i_c = int(np.argmin(mixed)), int(np.argmin(cons))
    return [
        Row("3.6", "extremes of the impulse at theta1 [deg]", "67.95, 132.80",
            f"{', '.join(f'{e[0]:.2f}' for e in ext_c)} (mixed coordinates: {', '.join(f'{e[0]:.2f}' for e in ext_m)})",
            "the patent's figures follow from the absolute-angle Jacobian with the relative-joint inertia"),
        Row("3.6", "impulse range over theta1 in [45, 135] deg [N s]", "(3.4, 20.5)",
            f"({cons.min():.2f}, {cons.max():.2f}) (mixed: ({mixed.min():.2f}, {mixed.max():.2f}))",
            "consistent physics: the effective mass J M^-1 J^T is the same in every coordinate system"),
        Row("3.6", "minimum at theta [deg]", "[67.95, 70.65, 134.96]",
            f"{_deg(np.degrees(plan_theta))} (sweep: {_deg(np.degrees(th[i_c]))}; mixed: {_deg(np.degrees(th[i_m]))})",
            f"{np.abs(np.degrees(th[i_m]) - [67.95, 70.65, 134.96]).max():.2f} deg between the mixed sweep and "
            "the patent"),
    ]


def case_3_5_rows(plan_theta: np.ndarray) -> list[Row]:
    d = np.radians([5.0, 1.0, 1.0])
    curve, up = self_motion_curve()
    points = stationary_on_curve((np.cos(curve) @ d) ** 2)
    on_up = [(i, k) for i, k in points if up[i] or np.allclose(curve[i, 1], curve[i, 2], atol=1e-6)]
    seen: dict[float, str] = {}
    for i, k in on_up:  # a branch point (links 2 and 3 aligned) lies on both branches: once
        seen.setdefault(round(float(np.degrees(curve[i, 0])), 2), k)
    listed = ", ".join(f"{k} at theta1 = {t:.2f}" for t, k in sorted(seen.items()))
    patent = np.array([90.0, 52.09, 127.91])
    minima = sum(k == "min" for k in seen.values())
    return [
        Row("3.5", "elbow-up optimum theta [deg]", _deg(patent), _deg(np.degrees(plan_theta)),
            f"{np.abs(np.degrees(plan_theta) - patent).max():.3f} deg"),
        Row("3.5", "stationary points of dy^2 on the elbow-up branch", "3, one a true minimum",
            f"{len(seen)}: {listed} (the maxima where links 2 and 3 align); redplan's plan is the minimum, "
            "classified min", "same" if len(seen) == 3 and minima == 1 else f"{len(seen)} points, {minima} minima"),
    ]


def case_3_2_rows(theta: np.ndarray, t: np.ndarray, fallback: np.ndarray) -> list[Row]:
    """Where theta3 = 90 deg is unreachable: the tip minus link 3 (pointing up) is out of
    reach of links 1 and 2, |p - (0, 1)| > 2."""
    p = np.column_stack([np.sqrt(2) + np.sin(0.5 * t), np.cos(0.5 * t)])
    out = np.hypot(p[:, 0], p[:, 1] - 1.0) > 2.0
    windows = np.zeros(len(t), dtype=bool)
    windows[np.asarray(fallback, dtype=int)] = True
    dev = np.abs(np.degrees(theta[:, 2]) - 90.0)
    held = ~out & ~windows
    span = f"t in [{t[out].min():.2f}, {t[out].max():.2f}] s" if out.any() else "never"
    return [
        Row("3.2", "theta3 held at its initial optimum 90 deg", "as close as possible",
            f"|theta3 - 90| <= {dev[held].max():.1e} deg wherever 90 deg is reachable outside the two switch "
            f"windows; up to {dev[windows & ~out].max():.1f} deg in the windows (the joints may not move faster "
            f"than max_step) and {dev[out].max():.1f} deg while unreachable ({span})",
            "90 deg is left only where it cannot be reached or reached in time"),
    ]


def patent_rows(results: Path) -> list[Row]:
    """Every row of the side-by-side table, from the plan files under results/patent."""
    folder = results / "patent"
    rows: list[Row] = []
    p32 = read_plan(folder / "case_3_2_gravity.h5")
    rows += case_3_2_rows(_absolute(p32), p32["path/t"], p32["solver/fallback_samples"])
    th = _absolute(read_plan(folder / "case_3_3_inertia.h5"))
    M11 = 40 + 30 * np.cos(th[:, 1] - th[:, 0]) + 10 * np.cos(th[:, 2] - th[:, 1]) + 10 * np.cos(th[:, 2] - th[:, 0])
    rows.append(Row("3.3", "M_11(theta_0) [kg m^2], held along the line", "30, constant",
                    f"{M11[0]:.12g}, within {np.abs(M11 - M11[0]).max():.1e} of it", f"{abs(M11[0] - 30):.1e}"))
    th = _absolute(read_plan(folder / "case_3_4_compliance.h5"))
    c22 = 10 * (np.cos(th) ** 2).sum(axis=1)
    rows.append(Row("3.4", "c_22(theta_0) [m/N], held along x = 1", "10, constant",
                    f"{c22[0]:.12g}, within {np.abs(c22 - c22[0]).max():.1e} of it", f"{abs(c22[0] - 10):.1e}"))
    rows += case_3_5_rows(_absolute(read_plan(folder / "case_3_5_sensitivity.h5"))[0])
    rows += case_3_6_rows(_absolute(read_plan(folder / "case_3_6_impact.h5"))[0])
    return rows


def _absolute(plan: PlanFile) -> np.ndarray:
    """Absolute link angles of a planar plan (its model joints are relative)."""
    return np.cumsum(plan["path/q"], axis=1)


def markdown(rows: list[Row]) -> str:
    head = "| case | quantity | patent | redplan | difference |\n|---|---|---|---|---|\n"
    return head + "\n".join(f"| {r.case} | {r.quantity} | {r.patent} | {r.redplan} | {r.difference} |"
                            for r in rows) + "\n"
