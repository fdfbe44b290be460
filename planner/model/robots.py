"""The robot as redplan sees it: a `Robot` wraps a Pinocchio `Model` whose every joint has one degree of freedom
(revolute, prismatic, or continuous = unbounded revolute). redplan's joint
vector q has one entry per joint, in Pinocchio's order: continuous joints are
plain angles in radians, converted to Pinocchio's (cos, sin) pair by
`Robot.pin_q`. Locked joints (grippers, fingers) are removed with Pinocchio's
reduced model.

User angles theta: theta = q, or for planar serial chains with
`joint_coordinates: absolute`, theta_i = q_1 + ... + q_i, i.e. q = S theta.
"""

from __future__ import annotations

import hashlib
import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import InputError, UnknownNameError
from planner.model.limits import JointBounds

log = logging.getLogger(__name__)

JointKind = Literal["revolute", "prismatic", "continuous"]
Coordinates = Literal["relative", "absolute"]

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}



@dataclass(frozen=True)
class Joint:
    """One single-DOF joint of the (reduced) Pinocchio model."""

    name: str
    kind: JointKind
    axis: np.ndarray  # unit axis in the joint frame
    pin_id: int
    idx_q: int  # index into Pinocchio's configuration vector
    idx_v: int  # index into redplan's q (= Pinocchio's tangent index)


class Coupling(NamedTuple):
    """A planned joint that follows another: q[follower] = multiplier q[leader] + offset (SI)."""

    follower: str
    leader: str
    multiplier: float
    offset: float


@dataclass(frozen=True)
class Robot:
    """A robot as redplan sees it. Arrays are in model joint coordinates q (SI)."""

    name: str
    model: pin.Model
    frame: str
    joints: tuple[Joint, ...]
    lower: np.ndarray  # rad or m; -inf where unbounded
    upper: np.ndarray
    velocity_limit: np.ndarray  # rad/s or m/s; inf where unknown
    effort_limit: np.ndarray  # N m or N; inf where unknown
    viscous_friction: np.ndarray  # N m s/rad
    coordinates: Coordinates = "relative"
    source: Path | None = None
    sha256: str | None = None
    planar_chain: bool = False
    locked: Mapping[str, float] = field(default_factory=dict)
    file_format: str | None = None  # "urdf" or "mjcf" for a robot read from a file
    package_dirs: tuple[str, ...] = ()  # where the file's package:// meshes resolve
    packages: tuple[tuple[str, str], ...] = ()  # package NAME -> its own folder, before package_dirs
    couplings: tuple[Coupling, ...] = ()  # planned joints that follow another (a file's <mimic>)
    srdf: Path | None = None  # the SRDF given with it (None: looked for beside the file)
    chain: tuple[str, ...] = ()  # the joints planned, from the base to the task frame
    limit_sources: tuple[str, ...] = ()  # per joint: where its position limits come from (file, soft, task, none)

    # ---- sizes and names -------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @cached_property
    def frame_names(self) -> list[str]:
        names: list[str] = []
        for f in self.model.frames:
            if f.name not in names and f.name != "universe":
                names.append(f.name)
        return names

    def frame_id(self, frame: str | None = None, *, field: str = "robot.frame") -> int:
        frame = frame or self.frame
        if frame not in self.frame_names:
            raise UnknownNameError("frame", frame, self.frame_names, field=field)
        return self.model.getFrameId(frame)

    def joint_index(self, joint: str | int, *, field: str = "joint") -> int:
        """0-based index of a joint given by name or 1-based index."""
        if isinstance(joint, (int, np.integer)) and not isinstance(joint, bool):
            if not 1 <= int(joint) <= self.n:
                raise InputError(f"joint index {joint} outside 1..{self.n}", field=field)
            return int(joint) - 1
        if joint not in self.joint_names:
            raise UnknownNameError("joint", str(joint), self.joint_names, field=field)
        return self.joint_names.index(joint)

    @property
    def placeholder_limits(self) -> list[str]:
        """The joints whose file gives equal lower and upper limits: no range (a placeholder)."""
        return [j.name for j, src in zip(self.joints, self.limit_sources, strict=False) if src == "placeholder"]

    @cached_property
    def massless_links(self) -> list[str]:
        """The links (bodies) moved by a joint that carry no mass: the robot file has no
        `<inertial>` for them (nor for anything fixed to them)."""
        out = []
        for j in self.joints:
            if self.model.inertias[j.pin_id].mass <= 0.0:
                body = next((f.name for f in self.model.frames if f.parentJoint == j.pin_id
                             and f.type == pin.FrameType.BODY), self.model.names[j.pin_id])
                out.append(body)
        return out

    @cached_property
    def bounds(self) -> JointBounds:
        """The joint bounds and the limit tests (`planner.model.limits`)."""
        return JointBounds(self.lower, self.upper)

    # ---- coordinates -----------------------------------------------------
    @cached_property
    def S(self) -> np.ndarray:
        """q = S theta (identity for relative coordinates)."""
        if self.coordinates == "relative":
            return np.eye(self.n)
        return np.eye(self.n) - np.eye(self.n, k=-1)

    @cached_property
    def S_inv(self) -> np.ndarray:
        if self.coordinates == "relative":
            return np.eye(self.n)
        return np.tril(np.ones((self.n, self.n)))

    def theta(self, q: np.ndarray) -> np.ndarray:
        """User angles from model coordinates (works on (n,) and (N, n))."""
        return np.asarray(q) @ self.S_inv.T

    def q_from_theta(self, theta: np.ndarray) -> np.ndarray:
        return np.asarray(theta) @ self.S.T

    @cached_property
    def periodic(self) -> np.ndarray:
        """True for unbounded revolute joints: the same configuration exists every 2 pi."""
        return np.array([j.kind != "prismatic" and not np.isfinite(self.lower[j.idx_v])
                         and not np.isfinite(self.upper[j.idx_v]) for j in self.joints], dtype=bool)

    def centred(self, q: np.ndarray) -> np.ndarray:
        """The same configuration with every revolute joint whose limits span more than a turn
        moved by whole turns to nearest the middle of its range (the most room either way)."""
        q = np.array(q, dtype=float)
        for j in self.joints:
            i = j.idx_v
            lo, hi = self.lower[i], self.upper[i]
            if j.kind != "prismatic" and np.isfinite(lo) and np.isfinite(hi) and hi - lo > 2 * np.pi:
                moved = q[..., i] - 2 * np.pi * np.round((q[..., i] - 0.5 * (lo + hi)) / (2 * np.pi))
                q[..., i] = np.where((moved >= lo) & (moved <= hi), moved, q[..., i])
        return q

    def wrap(self, q: np.ndarray, ref: np.ndarray | None = None) -> np.ndarray:
        """q (n or N x n) with every periodic joint in (-pi, pi], or on the turn nearest `ref`."""
        q = np.array(q, dtype=float)
        base = np.zeros(self.n) if ref is None else np.asarray(ref, dtype=float)
        d = q[..., self.periodic] - base[..., self.periodic]
        q[..., self.periodic] = base[..., self.periodic] + np.angle(np.exp(1j * d))
        return q

    def pin_q(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vector for redplan joint vector q (n,)."""
        neutral, plain_q, plain_v, cont_q, cont_v = self._pin_map
        q = np.asarray(q, dtype=float)
        out = neutral.copy()
        out[plain_q] = q[plain_v]
        if len(cont_q):
            out[cont_q] = np.cos(q[cont_v])
            out[cont_q + 1] = np.sin(q[cont_v])
        return out

    def pin_configurations(self, Q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vectors (N x nq) for the rows of Q (N x n): a continuous
        joint's angle as (cos, sin), every other joint's value as it is."""
        neutral, plain_q, plain_v, cont_q, cont_v = self._pin_map
        Q = np.asarray(Q, dtype=float)
        out = np.repeat(neutral[None], len(Q), axis=0)
        out[:, plain_q] = Q[:, plain_v]
        out[:, cont_q] = np.cos(Q[:, cont_v])
        out[:, cont_q + 1] = np.sin(Q[:, cont_v])
        return out

    @cached_property
    def _pin_map(self) -> tuple[np.ndarray, ...]:
        cont = [j for j in self.joints if j.kind == "continuous"]
        plain = [j for j in self.joints if j.kind != "continuous"]
        return (pin.neutral(self.model), np.array([j.idx_q for j in plain], dtype=int),
                np.array([j.idx_v for j in plain], dtype=int), np.array([j.idx_q for j in cont], dtype=int),
                np.array([j.idx_v for j in cont], dtype=int))

    # ---- derived robots ----------------------------------------------------
    def with_coordinates(self, coordinates: Coordinates) -> Robot:
        if coordinates == self.coordinates:
            return self
        if coordinates == "absolute" and not self.planar_chain:
            raise InputError(
                "absolute joint coordinates need a planar serial chain of revolute joints "
                f"about parallel axes; {self.name!r} is not one",
                field="robot.joint_coordinates",
            )
        return replace(self, coordinates=coordinates)

    def with_frame(self, frame: str | None) -> Robot:
        if frame is None:
            return self
        self.frame_id(frame)
        return replace(self, frame=frame)

    def with_limits(
        self,
        position: Mapping[str, Sequence[float]] | None = None,
        *,
        field: str = "robot.joint_limits",
    ) -> Robot:
        """Narrow the position limits (SI units). Must stay inside the model's own."""
        if not position:
            return self
        lower, upper = self.lower.copy(), self.upper.copy()
        for name, (lo, hi) in position.items():
            i = self.joint_index(name, field=f"{field}.{name}")
            if not lo < hi:
                raise InputError(f"lower limit {lo} must be below upper {hi}", field=f"{field}.{name}")
            tol = tolerances.IN_LIMITS
            if lo < self.lower[i] - tol or hi > self.upper[i] + tol:
                raise InputError(
                    f"[{lo:.6g}, {hi:.6g}] lies outside the model's own limits "
                    f"[{self.lower[i]:.6g}, {self.upper[i]:.6g}] (SI units)",
                    field=f"{field}.{name}",
                )
            lower[i], upper[i] = lo, hi
        sources = list(self.limit_sources or ["file"] * self.n)
        for name in position:
            sources[self.joint_index(name)] = "task"
        return replace(self, lower=lower, upper=upper, limit_sources=tuple(sources))

    # ---- numerics (Pinocchio) ---------------------------------------------
    def frame_placement(self, q: np.ndarray, frame: str | None = None) -> pin.SE3:
        data = self.model.createData()
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, data, self.pin_q(q))
        return data.oMf[fid].copy()


# ---------------------------------------------------------------------------
# construction
# ---------------------------------------------------------------------------


def joint_kind(jm: pin.JointModel) -> tuple[JointKind, np.ndarray]:
    short = jm.shortname()
    m = re.fullmatch(r"JointModel(R|P|RUB)([XYZ])", short)
    if m:
        kind = {"R": "revolute", "P": "prismatic", "RUB": "continuous"}[m.group(1)]
        return kind, _AXES[m.group(2)].copy()  # type: ignore[return-value]
    ext = jm.extract()
    if short == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(ext.axis, dtype=float)
    if short == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(ext.axis, dtype=float)
    if short == "JointModelRevoluteUnboundedUnaligned":
        return "continuous", np.asarray(ext.axis, dtype=float)
    raise InputError(
        f"joint type {short} is not supported (only single-DOF revolute, prismatic and "
        "continuous joints; lock the others with robot.lock)",
        field="robot.model",
    )


def _is_planar_chain(model: pin.Model, joints: Sequence[Joint]) -> bool:
    """Serial chain of revolute joints whose world axes stay parallel."""
    if any(j.kind == "prismatic" for j in joints):
        return False
    for k, j in enumerate(joints):
        if model.parents[j.pin_id] != (joints[k - 1].pin_id if k else 0):
            return False
    data = model.createData()
    for trial in range(3):
        qq = pin.randomConfiguration(model) if np.all(np.isfinite(model.upperPositionLimit)) else (
            pin.neutral(model)
        )
        if not np.all(np.isfinite(model.upperPositionLimit)):
            for k, j in enumerate(joints):
                if j.kind != "continuous":
                    qq[j.idx_q] = 3.0 * np.sin(1.7 * trial + 2.3 * k + 0.4)  # spread over (-3, 3)
        pin.forwardKinematics(model, data, qq)
        axes = [data.oMi[j.pin_id].rotation @ j.axis for j in joints]
        if any(abs(abs(float(a @ axes[0])) - 1.0) > tolerances.AXIS_ALIGNED for a in axes):
            return False
    return True


def robot_from_model(
    model: pin.Model,
    *,
    name: str,
    frame: str,
    source: Path | None = None,
    locked: Mapping[str, float] | None = None,
    viscous_friction: np.ndarray | None = None,
) -> Robot:
    """Wrap a Pinocchio model (locked joints already removed)."""
    joints: list[Joint] = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nv == 0:
            continue
        if jm.nv != 1:
            raise InputError(
                f"joint {model.names[jid]!r} has {jm.nv} DOF; only single-DOF joints are supported",
                field="robot.model",
            )
        kind, axis = joint_kind(jm)
        joints.append(Joint(model.names[jid], kind, axis / np.linalg.norm(axis), jid, jm.idx_q, jm.idx_v))
    n = len(joints)
    lower = np.full(n, -np.inf)
    upper = np.full(n, np.inf)
    for j in joints:
        if j.kind != "continuous":
            lo, hi = model.lowerPositionLimit[j.idx_q], model.upperPositionLimit[j.idx_q]
            # URDFs without limits come in as +-huge or 0/0; treat both as unbounded
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo and hi - lo < 1e10:
                lower[j.idx_v], upper[j.idx_v] = lo, hi
    vel = np.array([model.velocityLimit[j.idx_v] for j in joints], dtype=float)
    eff = np.array([model.effortLimit[j.idx_v] for j in joints], dtype=float)
    vel[~(vel > 0) | (vel > 1e10)] = np.inf
    eff[~(eff > 0) | (eff > 1e10)] = np.inf
    fric = (
        np.asarray(viscous_friction, dtype=float)
        if viscous_friction is not None
        else np.array([model.damping[j.idx_v] for j in joints], dtype=float)
    )
    sha = hashlib.sha256(source.read_bytes()).hexdigest() if source is not None else None
    robot = Robot(
        name=name,
        model=model,
        frame=frame,
        joints=tuple(joints),
        lower=lower,
        upper=upper,
        velocity_limit=vel,
        effort_limit=eff,
        viscous_friction=fric,
        source=source,
        sha256=sha,
        planar_chain=_is_planar_chain(model, joints),
        locked=dict(locked or {}),
    )
    robot.frame_id(frame, field="robot.frame")
    return robot
