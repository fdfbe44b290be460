"""Task coordinates Y = f(q): the rows the path prescribes.

Rows, in this order:
- position components of the task frame's origin in the world, any subset of x, y, z [m];
- `phi`, the planar orientation (sum of link angles of a planar chain) [rad];
- `orientation: full`: 3 rows, the rotation error;
- `orientation: axis`: 2 rows, the task frame's axis must point along a direction.

Two Jacobians are kept apart on purpose:
- the constraint residual e(q; p_k) = 0 with per-sample parameters p_k, smooth
  everywhere the task is met (orientation uses vee(skew(R_d^T R)), which equals
  log3(R_d^T R) to first order, and sin(phi - phi_d) for planar angles);
- the geometric task Jacobian J(q) (world-aligned rows) that criteria use. Both
  have the same null space where the task is met.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import casadi as ca
import numpy as np

from planner.errors import InputError
from planner.model.symbolic import SymbolicModel
from planner.model.tolerance import AXES, RegionRows, ToleranceRegion, deviations, offsets, swing_of, twist_of
from planner.numerics.cache import FunctionCache
from planner.numerics.codegen import compiled

Orientation = Literal["none", "full", "axis"]
_POS = {"x": 0, "y": 1, "z": 2}
_AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class TaskSpaceSpec:
    coordinates: tuple[str, ...] = ("x", "y")
    orientation: Orientation = "none"
    axis: str = "z"
    tolerance: ToleranceRegion | None = None  # rows the path lets vary within bounds (None: every row exact)

    @property
    def tolerant(self) -> bool:
        return self.tolerance is not None and not self.tolerance.is_exact

    @property
    def positions(self) -> tuple[str, ...]:
        return tuple(c for c in self.coordinates if c in _POS)

    @property
    def has_phi(self) -> bool:
        return "phi" in self.coordinates

    @property
    def labels(self) -> list[str]:
        rows = list(self.positions) + (["phi"] if self.has_phi else [])
        if self.orientation == "full":
            rows += ["rx", "ry", "rz"]
        elif self.orientation == "axis":
            rows += [f"{self.axis}_perp1", f"{self.axis}_perp2"]
        return rows

    @property
    def units(self) -> list[str]:
        return ["m" if r in _POS else "rad" for r in self.labels]

    @property
    def m(self) -> int:
        """The task rows (the geometric Jacobian's), tolerated ones included."""
        return len(self.labels)

    @property
    def exact_labels(self) -> list[str]:
        """The rows that stay equalities (all of `labels` without a tolerance)."""
        reg = self.tolerance
        if reg is None or not self.tolerant:
            return self.labels
        target = reg.frame == "target" and self.orientation == "full" and len(self.positions) == 3
        rows = [] if reg.radius else [
            f"{a}_target" if target else a for a in (AXES if target else self.positions)
            if AXES.index(a) not in reg.position_box]
        rows += ["phi"] if self.has_phi else []
        if self.orientation == "full" and not (reg.twist_tolerated or reg.swing_tolerated):
            rows += ["rx", "ry", "rz"]
        elif self.orientation == "full":
            rows += [f"{self.axis}_perp{i}" for i in (1, 2)] if not reg.swing_tolerated else []
            rows += [f"{self.axis}_twist"] if not reg.twist_tolerated else []
        elif self.orientation == "axis" and not reg.swing_tolerated:
            rows += [f"{self.axis}_perp1", f"{self.axis}_perp2"]
        return rows

    @property
    def exact_m(self) -> int:
        """The equality rows: what the redundancy is counted from."""
        return len(self.exact_labels)


def perpendicular_basis(d: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors b1, b2 with (b1, b2, d) right-handed; b1 = normalize(ref x d)."""
    d = d / np.linalg.norm(d)
    b1 = np.cross(ref, d)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(d, b1)


def least_aligned_axis(d: np.ndarray) -> np.ndarray:
    """The world axis least aligned with d (a reference that never becomes parallel)."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(d)))] = 1.0
    return e


class TaskSpace:
    """Task rows of one frame of one robot. Parameters per sample: see `param_size`."""

    def __init__(self, sym: SymbolicModel, spec: TaskSpaceSpec, frame: str | None = None,
                 axis_reference: np.ndarray | None = None) -> None:
        self.sym = sym
        self.spec = spec
        self.frame = frame or sym.robot.frame
        self._cache = FunctionCache()  # mapped numeric functions by sample count
        if spec.m == 0:
            raise InputError("the path prescribes no task coordinates", field="path.coordinates")
        unknown = [c for c in spec.coordinates if c not in (*_POS, "phi")]
        if unknown:
            raise InputError(f"unknown coordinates {unknown}; use x, y, z or phi", field="path.coordinates")
        if spec.has_phi and not sym.robot.planar_chain:
            raise InputError("coordinate 'phi' needs a planar chain", field="path.coordinates")
        if spec.has_phi and spec.orientation != "none":
            raise InputError("'phi' and 'orientation' exclude each other", field="path.orientation")
        # reference for the perpendicular basis of the axis rows (fixed per task)
        self.axis_reference = np.array([1.0, 0, 0]) if axis_reference is None else axis_reference
        self.pose = sym.frame_pose(self.frame)
        self.q = sym.q

    @property
    def m(self) -> int:
        return self.spec.m

    @property
    def param_size(self) -> int:
        """Per-sample parameters: positions, phi_d, then R_d (9) or b1, b2 (6)."""
        k = len(self.spec.positions) + int(self.spec.has_phi)
        return k + {"none": 0, "full": 9, "axis": 6}[self.spec.orientation]

    @cached_property
    def axis_vector(self) -> ca.SX:
        return self.pose.R[:, _AXIS[self.spec.axis]]

    # ---- symbolic ------------------------------------------------------------
    @cached_property
    def jacobian(self) -> ca.SX:
        """Geometric task Jacobian J(q), m x n, model coordinates."""
        Jf = self.sym.frame_jacobian(self.frame)
        rows = [Jf[_POS[c], :] for c in self.spec.positions]
        if self.spec.has_phi:
            rows.append(Jf[5, :])
        if self.spec.orientation == "full":
            rows.append(Jf[3:6, :])
        elif self.spec.orientation == "axis":
            a = self.axis_vector
            b1 = ca.cross(ca.DM(self.axis_reference), a)
            b1 = b1 / ca.norm_2(b1)
            b2 = ca.cross(a, b1)
            rows += [b1.T @ Jf[3:6, :], b2.T @ Jf[3:6, :]]
        return ca.vertcat(*rows)

    def targets(self, p: ca.SX) -> tuple[ca.SX, ca.SX | None, ca.SX | None]:
        """The sample's target position (the coordinates'), rotation (orientation: full) and axis
        direction (orientation: axis), from its parameters p."""
        k = len(self.spec.positions) + int(self.spec.has_phi)
        R_d = ca.reshape(p[k : k + 9], 3, 3) if self.spec.orientation == "full" else None
        d = ca.cross(p[k : k + 3], p[k + 3 : k + 6]) if self.spec.orientation == "axis" else None
        return p[: len(self.spec.positions)], R_d, d

    @cached_property
    def region(self) -> RegionRows | None:
        """The tolerance's rows (None without a tolerance, or with one of zero width)."""
        reg = self.spec.tolerance
        return RegionRows(reg, self.spec.positions, _AXIS[self.spec.axis]) if reg and self.spec.tolerant else None

    def region_bounds(self, p: ca.SX) -> ca.SX:
        """b(q; p) >= 0, the tolerance's bounds (`ToleranceRegion.bound_names`; none without one)."""
        if self.region is None:
            return ca.SX(0, 1)
        return ca.vertcat(*self.region.bounds(self.pose.R, self.pose.p, *self.targets(p)))

    def residual(self, p: ca.SX) -> ca.SX:
        """e(q; p): zero exactly where the task's exact rows are met."""
        if self.region is not None:
            return self._tolerant_residual(p)
        R, pos = self.pose.R, self.pose.p
        rows = [pos[_POS[c]] - p[i] for i, c in enumerate(self.spec.positions)]
        k = len(self.spec.positions)
        if self.spec.has_phi:
            phi_d = p[k]
            rows.append(R[1, 0] * ca.cos(phi_d) - R[0, 0] * ca.sin(phi_d))
            k += 1
        if self.spec.orientation == "full":
            Rd = ca.reshape(p[k : k + 9], 3, 3)
            E = Rd.T @ R
            rows += [0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1])]
        elif self.spec.orientation == "axis":
            a = self.axis_vector
            rows += [ca.dot(p[k : k + 3], a), ca.dot(p[k + 3 : k + 6], a)]
        return ca.vertcat(*rows)

    def _tolerant_residual(self, p: ca.SX) -> ca.SX:
        """The exact rows of a tolerant task (`exact_labels`): the region's, and the axis rows
        of orientation: axis where the cone does not tolerate them."""
        assert self.region is not None
        R, pos = self.pose.R, self.pose.p
        p_d, R_d, direction = self.targets(p)
        reg = self.region.region
        rows = self.region.exact_rows(R, pos, p_d, R_d, direction)
        if self.spec.has_phi:  # a planar task: positions in the world's axes (no R_d), phi exact
            phi_d = p[len(self.spec.positions)]
            rows.append(R[1, 0] * ca.cos(phi_d) - R[0, 0] * ca.sin(phi_d))
        if self.spec.orientation == "axis" and not reg.swing_tolerated:
            k = len(self.spec.positions)
            rows += [ca.dot(p[k : k + 3], self.axis_vector), ca.dot(p[k + 3 : k + 6], self.axis_vector)]
        return ca.vertcat(*rows) if rows else ca.SX(0, 1)

    def reach_residual(self, p: ca.SX) -> ca.SX:
        """Rows zero exactly where the task is met and nowhere else, for reaching the path from
        far away: `residual` is also zero where an orientation is met by its opposite (a rotation
        by pi, an axis or a planar angle reversed). Here: the positions, [cos, sin] of phi - the
        target's, R - R_d (9 rows), a - d with d = b1 x b2 (3 rows)."""
        R, pos = self.pose.R, self.pose.p
        rows = [pos[_POS[c]] - p[i] for i, c in enumerate(self.spec.positions)]
        k = len(self.spec.positions)
        if self.spec.has_phi:
            rows += [R[0, 0] - ca.cos(p[k]), R[1, 0] - ca.sin(p[k])]
            k += 1
        if self.spec.orientation == "full":
            rows.append(ca.vec(R - ca.reshape(p[k : k + 9], 3, 3)))
        elif self.spec.orientation == "axis":
            rows.append(self.axis_vector - ca.cross(p[k : k + 3], p[k + 3 : k + 6]))
        return ca.vertcat(*rows)

    # ---- numeric ---------------------------------------------------------------
    def sample_params(self, positions: np.ndarray, phi: np.ndarray | None,
                      rotations: np.ndarray | None, directions: np.ndarray | None) -> np.ndarray:
        """N x param_size matrix of per-sample parameters."""
        cols = [np.atleast_2d(positions).reshape(len(positions), -1)] if self.spec.positions else []
        N = len(positions) if self.spec.positions else len(_given(phi if phi is not None else (
            rotations if rotations is not None else directions)))
        if self.spec.has_phi:
            cols.append(np.asarray(phi).reshape(N, 1))
        if self.spec.orientation == "full":
            # column-major reshape to match ca.reshape
            cols.append(np.stack([R.T.ravel() for R in _given(rotations)]))
        elif self.spec.orientation == "axis":
            bs = [np.concatenate(perpendicular_basis(d, self.axis_reference)) for d in _given(directions)]
            cols.append(np.stack(bs))
        return np.hstack(cols) if cols else np.zeros((N, 0))

    @cached_property
    def _pose_fn(self) -> ca.Function:
        return compiled(ca.Function("pose", [self.q], [self.pose.R, self.pose.p]))

    def values(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Task-coordinate values per sample: positions, phi (unwrapped), rotations."""
        N = len(Q)
        if not N:
            return np.zeros((0, len(self.spec.positions))), np.zeros(0), np.zeros((0, 3, 3))
        Rs_a, ps_a = self.frames(Q)
        pos = ps_a[:, [_POS[c] for c in self.spec.positions]] if self.spec.positions else np.zeros((len(Q), 0))
        phi = np.unwrap(np.arctan2(Rs_a[:, 1, 0], Rs_a[:, 0, 0]))
        return pos, phi, Rs_a

    def errors(self, Q: np.ndarray, positions: np.ndarray, phi: np.ndarray | None,
               rotations: np.ndarray | None, directions: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample position error norm [m] and orientation error angle [rad]."""
        pos, phi_q, Rs = self.values(Q)
        e_pos = np.linalg.norm(pos - positions, axis=1) if self.spec.positions else np.zeros(len(Q))
        e_rot = np.zeros(len(Q))
        if self.spec.has_phi:
            e_rot = np.abs(np.angle(np.exp(1j * (phi_q - np.asarray(phi)))))
        elif self.spec.orientation == "full":
            # angle of R_d^T R from atan2(|sin|, cos): accurate near zero, unlike arccos
            E = np.einsum("kji,kjl->kil", _given(rotations), Rs)
            sin = 0.5 * np.linalg.norm(np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0],
                                                 E[:, 1, 0] - E[:, 0, 1]], axis=1), axis=1)
            cos = 0.5 * (np.einsum("kii->k", E) - 1)
            e_rot = np.arctan2(sin, cos)
        elif self.spec.orientation == "axis":
            a = Rs[:, :, _AXIS[self.spec.axis]]
            d = _given(directions) / np.linalg.norm(_given(directions), axis=1, keepdims=True)
            e_rot = np.arctan2(np.linalg.norm(np.cross(a, d), axis=1), np.einsum("ki,ki->k", a, d))
        if self.region is not None:  # the exact rows' errors only: the region's bounds are inequalities
            return self._exact_errors(Q, positions, rotations, directions, e_pos, e_rot)
        return e_pos, e_rot

    def _exact_errors(self, Q: np.ndarray, positions: np.ndarray, rotations: np.ndarray | None,
                      directions: np.ndarray | None, e_pos: np.ndarray, e_rot: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """`errors` of a tolerant task: the untolerated offsets' norm, and the untolerated part
        of the rotation (the swing where the twist is tolerated, the twist where the swing is)."""
        assert self.region is not None
        reg, axis = self.region.region, self.region.axis
        R, p = self.frames(Q)
        if self.spec.positions:
            d, axes = offsets(reg, self.spec.positions, p, positions, rotations)
            keep = [k for k, i in enumerate(axes) if i not in reg.position_box and not reg.radius]
            e_pos = np.linalg.norm(d[:, keep], axis=1)
        if self.spec.orientation == "full" and reg.swing_tolerated:
            e_rot = np.zeros(len(Q)) if reg.twist_tolerated else np.abs(twist_of(_given(rotations), R, axis))
        elif self.spec.orientation == "full" and reg.twist_tolerated:
            e_rot = swing_of(rotations, R, axis)
        elif self.spec.orientation == "axis" and reg.swing_tolerated:
            e_rot = np.zeros(len(Q))
        return e_pos, e_rot

    def frames(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The task frame's rotations (N x 3 x 3) and positions (N x 3) at the rows of Q."""
        N = len(Q)
        R, p = self._cache.mapped(self._pose_fn, N)(np.asarray(Q, dtype=float).T)
        return R.reshape(3, N, 3).transpose(1, 0, 2), p.T  # mapped: the R_k side by side

    def deviation(self, Q: np.ndarray, positions: np.ndarray, rotations: np.ndarray | None,
                  directions: np.ndarray | None) -> np.ndarray:
        """N x k: each tolerated component's deviation from the target (`ToleranceRegion.components`)."""
        if self.region is None:
            return np.zeros((len(Q), 0))
        R, p = self.frames(Q)
        return deviations(self.region.region, self.spec.positions, self.region.axis, R, p, positions, rotations,
                          directions)


def _given(a: np.ndarray | None) -> np.ndarray:
    """A per-sample array the task's rows need (the task space says which are given)."""
    if a is None:
        raise ValueError("the task rows need this per-sample array, and it was not given")
    return a
