"""Tolerance regions: the task rows a process lets vary, within bounds.

With R_d, p_d the sample's target and R, p the task frame's pose, E = R_d^T R and
d the position offset (d = R_d^T (p - p_d) in the target's axes, `frame: target`, or
d = p - p_d in the world's, `frame: world`):

- position: |d_i| <= w_i per axis (a box of half-widths w), or |d| <= r (a ball);
- twist about the task axis a (target frame), theta = 2 atan2(a . vee(E - E^T), 1 + tr E),
  which is twice the angle of the quaternion's component along a: lo <= theta <= hi;
- swing, the angle alpha between R a and R_d a (cos alpha = a^T E a): alpha <= cone.

A zero width is exact: its row stays an equality of the task (the redundancy counts
exact rows only). The bounds are rows b(q; p) >= 0 in SI units, each about the distance
to its boundary there (so that one tolerance serves metres and radians alike):
w_i -+ d_i, (r^2 - |d|^2) / (2 r), theta - lo, hi - theta, (cos alpha - cos c) / sin c.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from planner.errors import InputError

AXES = ("x", "y", "z")
FIELD = "path.tolerance"


@dataclass(frozen=True)
class ToleranceRegion:
    """The region of one path (SI units). `box`: half-widths along the frame's x, y, z;
    `radius`: a ball instead; `about_axis`: [lo, hi] of the twist [rad]; `cone`: the swing's
    largest angle [rad]. None: that part exact (an `orientation: axis` task's twist is free)."""

    frame: Literal["target", "world"] = "target"
    box: tuple[float, float, float] | None = None
    radius: float | None = None
    about_axis: tuple[float, float] | None = None
    cone: float | None = None

    @property
    def position_box(self) -> tuple[int, ...]:
        """The axes (0, 1, 2) of the box that have a width (tolerated)."""
        return () if self.box is None else tuple(i for i in range(3) if self.box[i] > 0)

    @property
    def twist_free(self) -> bool:
        return self.about_axis is not None and self.about_axis[1] - self.about_axis[0] >= 2 * np.pi

    @property
    def twist_tolerated(self) -> bool:
        return self.about_axis is not None and self.about_axis != (0.0, 0.0)

    @property
    def swing_tolerated(self) -> bool:
        return self.cone is not None and self.cone > 0

    @property
    def components(self) -> list[str]:
        """The tolerated components, in the order of `/path/deviation`'s columns."""
        out = [f"position.{AXES[i]}" for i in self.position_box]
        if self.radius is not None and self.radius > 0:
            out.append("position.radius")
        if self.twist_tolerated:
            out.append("about_axis")
        if self.swing_tolerated:
            out.append("cone")
        return out

    @property
    def bound_names(self) -> list[str]:
        """The names of the rows of `bounds`, in order (what `/path/tolerance_active` lists)."""
        out = [f"position.{AXES[i]}.{side}" for i in self.position_box for side in ("min", "max")]
        if self.radius is not None and self.radius > 0:
            out.append("position.radius")
        if self.twist_tolerated and not self.twist_free:
            out += ["about_axis.min", "about_axis.max"]
        if self.swing_tolerated and self.cone is not None and self.cone < np.pi:
            out.append("cone")
        return out

    def limits(self) -> tuple[list[float], list[float]]:
        """Lower and upper bound of each of `components` (SI; -inf / inf where free)."""
        pairs = []
        for name in self.components:
            if name == "position.radius":
                pairs.append((0.0, float(self.radius or 0.0)))
            elif name.startswith("position."):
                w = float(self.box[AXES.index(name[-1])])  # type: ignore[index]
                pairs.append((-w, w))
            elif name == "about_axis":
                lo, hi = self.about_axis or (0.0, 0.0)
                pairs.append((-np.inf, np.inf) if self.twist_free else (lo, hi))
            else:
                pairs.append((0.0, float(self.cone or 0.0)))
        return [p[0] for p in pairs], [p[1] for p in pairs]

    @property
    def is_exact(self) -> bool:
        return not self.components


def check_region(region: ToleranceRegion, positions: tuple[str, ...], orientation: str, planar: bool) -> None:
    """The region fits the task's rows: every tolerated component is one of its coordinates."""
    if planar and (region.about_axis is not None or region.cone is not None):
        raise InputError("about_axis and cone need orientation: full (a planar task's phi has no tolerance)",
                         field=f"{FIELD}.about_axis" if region.about_axis is not None else f"{FIELD}.cone")
    if region.about_axis is not None and orientation != "full":
        raise InputError(f"about_axis needs orientation: full (with orientation: {orientation} the rotation "
                         "about the axis is not a task row)", field=f"{FIELD}.about_axis")
    if region.cone is not None and orientation == "none":
        raise InputError("cone needs orientation: full or axis (the task axis is not a task row)",
                         field=f"{FIELD}.cone")
    if region.box is not None:
        tolerated = [AXES[i] for i in region.position_box]
        if region.frame == "target" and tolerated and (orientation != "full" or set(positions) != set(AXES)):
            raise InputError("a position box in the target's axes needs coordinates [x, y, z] and orientation: "
                             "full; use frame: world for a box in the world's axes",
                             field=f"{FIELD}.frame")
        missing = [a for a in tolerated if a not in positions]
        if region.frame == "world" and missing:
            raise InputError(f"the box tolerates {', '.join(missing)}, which the path does not prescribe "
                             f"(coordinates {list(positions)})", field=f"{FIELD}.position.box")
    if region.radius is not None and region.radius > 0 and not positions:
        raise InputError("a position radius needs position coordinates", field=f"{FIELD}.position.radius")


class RegionRows:
    """The region's exact rows and bounds for one task frame, symbolic in the frame's pose.

    Targets (SX, from the sample's parameters): `p_d` the target position of the path's
    coordinates (their order), `R_d` the target rotation (orientation: full) or None,
    `direction` the target axis direction (orientation: axis) or None."""

    def __init__(self, region: ToleranceRegion, positions: tuple[str, ...], axis: int) -> None:
        self.region = region
        self.positions = positions
        self.axis = axis

    def offset(self, p: ca.SX, p_d: ca.SX, R_d: ca.SX | None) -> ca.SX:
        """d: the frame's offset from the target, per coordinate (world) or per target axis."""
        idx = [AXES.index(c) for c in self.positions]
        if self.in_target_axes(R_d):
            assert R_d is not None
            return R_d.T @ ca.vertcat(*[p[i] - p_d[idx.index(i)] for i in range(3)])
        return ca.vertcat(*[p[i] - p_d[k] for k, i in enumerate(idx)])

    def twist(self, E: ca.SX) -> ca.SX:
        a = np.eye(3)[self.axis]
        v = ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
        return 2 * ca.atan2(ca.dot(ca.DM(a), v), 1 + ca.trace(E))

    def in_target_axes(self, R_d: ca.SX | np.ndarray | None) -> bool:
        """d is measured along the target's axes (else the world's, per coordinate)."""
        return self.region.frame == "target" and R_d is not None and len(self.positions) == 3

    def offset_axis(self, k: int, R_d: ca.SX | np.ndarray | None) -> int:
        """The axis (0, 1, 2) of row k of the offset d."""
        return k if self.in_target_axes(R_d) else AXES.index(self.positions[k])

    def exact_rows(self, R: ca.SX, p: ca.SX, p_d: ca.SX, R_d: ca.SX | None, direction: ca.SX | None) -> list[ca.SX]:
        """The rows that stay equalities: untolerated offsets, then untolerated rotation rows."""
        reg = self.region
        d = self.offset(p, p_d, R_d)
        rows: list[ca.SX] = []
        if reg.radius is None or reg.radius == 0:
            rows += [d[k] for k in range(d.shape[0]) if self.offset_axis(k, R_d) not in reg.position_box]
        return rows + self.exact_rotation_rows(R, R_d, direction)

    def exact_rotation_rows(self, R: ca.SX, R_d: ca.SX | None, direction: ca.SX | None) -> list[ca.SX]:
        reg = self.region
        a = np.eye(3)[self.axis]
        if R_d is not None:
            E = R_d.T @ R
            if not reg.twist_tolerated and not reg.swing_tolerated:
                return [0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1])]
            out: list[ca.SX] = []
            if not reg.swing_tolerated:  # R a along R_d a: E a has no component across a
                Ea = E @ ca.DM(a)
                out += [Ea[i] for i in range(3) if i != self.axis]
            if not reg.twist_tolerated:
                v = ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
                out.append(0.5 * ca.dot(ca.DM(a), v))
            return out
        return []  # orientation: axis with a cone (its axis rows are the caller's otherwise)

    def bounds(self, R: ca.SX, p: ca.SX, p_d: ca.SX, R_d: ca.SX | None, direction: ca.SX | None) -> list[ca.SX]:
        """The rows b >= 0, in the order of `ToleranceRegion.bound_names`."""
        reg = self.region
        d = self.offset(p, p_d, R_d)
        rows: list[ca.SX] = []
        for i in reg.position_box:
            k = i if self.in_target_axes(R_d) else self.positions.index(AXES[i])
            w = float(reg.box[i])  # type: ignore[index]
            rows += [w + d[k], w - d[k]]
        if reg.radius is not None and reg.radius > 0:
            rows.append((reg.radius**2 - ca.sumsqr(d)) / (2 * reg.radius))
        a = ca.DM(np.eye(3)[self.axis])
        if reg.twist_tolerated and not reg.twist_free:
            assert R_d is not None and reg.about_axis is not None
            theta = self.twist(R_d.T @ R)
            rows += [theta - reg.about_axis[0], reg.about_axis[1] - theta]
        if reg.swing_tolerated and reg.cone is not None and reg.cone < np.pi:
            target = R_d @ a if R_d is not None else direction
            assert target is not None
            cos_a = ca.dot(target, R @ a) / ca.norm_2(target)
            rows.append((cos_a - np.cos(reg.cone)) / np.sin(reg.cone))
        return rows


def twist_of(R_d: np.ndarray, R: np.ndarray, axis: int) -> np.ndarray:
    """N: the twist about the target's axis `axis`, 2 atan2(a . vee(E - E^T), 1 + tr E), E = R_d^T R."""
    E = np.einsum("kji,kjl->kil", R_d, R)
    v = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], axis=1)
    return 2 * np.arctan2(v[:, axis], 1 + np.einsum("kii->k", E))


def swing_of(R_d: np.ndarray | None, R: np.ndarray, axis: int, direction: np.ndarray | None = None) -> np.ndarray:
    """N: the angle between the frame's axis R a and its target R_d a (or `direction`)."""
    target = R_d[:, :, axis] if R_d is not None else np.asarray(direction)
    target = target / np.linalg.norm(target, axis=1, keepdims=True)
    ra = R[:, :, axis]
    return np.arctan2(np.linalg.norm(np.cross(target, ra), axis=1), np.einsum("ki,ki->k", target, ra))


def offsets(region: ToleranceRegion, positions: tuple[str, ...], p: np.ndarray, p_d: np.ndarray,
            R_d: np.ndarray | None) -> tuple[np.ndarray, list[int]]:
    """d (N x rows), the frame's offset from its targets (`RegionRows.offset` on numpy arrays), and
    the axis (0, 1, 2) of each of its columns."""
    idx = [AXES.index(c) for c in positions]
    d = p[:, idx] - p_d
    if region.frame == "target" and R_d is not None and len(idx) == 3:
        return np.einsum("kji,kj->ki", R_d, d[:, np.argsort(idx)]), [0, 1, 2]
    return d, idx


def deviations(region: ToleranceRegion, positions: tuple[str, ...], axis: int, R: np.ndarray, p: np.ndarray,
               p_d: np.ndarray, R_d: np.ndarray | None, direction: np.ndarray | None) -> np.ndarray:
    """N x len(components): each tolerated component's deviation (m, rad) at frame poses R
    (N x 3 x 3), p (N x 3) against targets p_d (N x coordinates), R_d (N x 3 x 3) or the
    axis `direction` (N x 3)."""
    d, axes = offsets(region, positions, p, p_d, R_d)
    cols = [d[:, axes.index(i)] for i in region.position_box]
    if region.radius is not None and region.radius > 0:
        cols.append(np.linalg.norm(d, axis=1))
    if region.twist_tolerated and R_d is not None:
        cols.append(twist_of(R_d, R, axis))
    if region.swing_tolerated:
        cols.append(swing_of(R_d, R, axis, direction))
    return np.stack(cols, axis=1) if cols else np.zeros((len(R), 0))
