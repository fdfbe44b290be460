"""Robots from their own files: a URDF, or an MJCF through Pinocchio's MJCF reader.

What the file leaves to interpretation is decided here, and said:
- the chain: the joints between `base` (default the model's root) and the task frame
  are planned; every other joint is locked, at its `lock` value, else at the value its
  `<mimic>` leader implies, else at neutral. A mimic joint on the chain whose leader is
  planned is coupled to it (`Robot.couplings`: an exact equality of the plan, so it is not
  a spare joint); one whose leader is locked is locked where the leader implies;
- `tool`: a fixed frame added to the model (the default task frame where it is given);
- `limits: soft` (default): a URDF joint's `<safety_controller>` soft limits narrow its
  position limits; `hard` keeps the `<limit>` ones. Each limit's source is recorded;
- missing or placeholder data is never used as if given: an effort or velocity limit of 0
  (or none) is "not given" (a warning where the file writes 0), a free joint whose lower and
  upper limits are equal has placeholder limits (a task must give its range or lock it), a
  velocity limit above `PLAUSIBLE_SPEED` a warning;
  links without mass are listed (`Robot.massless_links`) for the criteria that need them;
- `payload`: a rigid body fixed to the task frame, part of the model's dynamics.
"""

from __future__ import annotations

import logging
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import InputError, UnknownNameError, shown
from planner.model.robots import Coupling, Robot, joint_kind, robot_from_model

log = logging.getLogger(__name__)

MJCF_SUFFIXES = (".xml", ".mjcf")
PLAUSIBLE_SPEED = 20.0  # rad/s or m/s: a joint velocity limit above this is a placeholder, not a drive's
NO_LIMIT = 1e10  # a URDF without limits comes in as +-huge: beyond this, none was given


@dataclass(frozen=True)
class Tool:
    """A fixed frame `name` at `position` [m] and `rpy` [rad] in the frame `parent`."""

    parent: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "tool"


@dataclass(frozen=True)
class Payload:
    """A rigid body on the task frame: mass [kg], centre of mass [m] and inertia about it
    [kg m^2] (ixx, iyy, izz, ixy, ixz, iyz) in the frame's axes."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FileOptions:
    """The task file's keys for a robot file (SI; paths as given)."""

    base: str | None = None
    tool: Tool | None = None
    limits: str = "soft"
    payload: Payload | None = None
    package_paths: tuple[Path, ...] = ()
    packages: tuple[tuple[str, Path], ...] = ()  # NAME -> the package's own folder
    srdf: Path | None = None


@dataclass(frozen=True)
class FileRequest:
    """How to read one robot file (lock values SI, revolute ones times `lock_angle_scale`)."""

    path: Path
    name: str
    lock: Mapping[str, float] = field(default_factory=dict)
    lock_angle_scale: float = 1.0
    frame: str | None = None
    options: FileOptions = field(default_factory=FileOptions)
    default_frame: str | None = None  # where the caller knows the robot's tool frame
    default_lock: Mapping[str, float] = field(default_factory=dict)  # SI


@dataclass(frozen=True)
class JointFacts:
    """What a URDF says of a joint beyond Pinocchio's model."""

    soft: tuple[float, float] | None = None  # safety_controller soft_lower_limit, soft_upper_limit
    mimic: tuple[str, float, float] | None = None  # leader, multiplier, offset
    effort_zero: bool = False  # effort="0" written
    velocity_zero: bool = False  # velocity="0" written
    range_given: bool = False  # lower and upper written (a URDF without them means no limits)


def file_format(path: Path) -> str:
    """"urdf" or "mjcf", by suffix, else by the root element."""
    if path.suffix.lower() in MJCF_SUFFIXES:
        return "mjcf"
    if path.suffix.lower() == ".urdf":
        return "urdf"
    head = path.read_bytes()[:4096].decode("utf-8", "replace")
    return "mjcf" if "<mujoco" in head else "urdf"


def read_model(path: Path, kind: str) -> pin.Model:
    """The Pinocchio model of the file; InputError (robot.model) where it is not one."""
    try:
        return pin.buildModelFromMJCF(str(path)) if kind == "mjcf" else pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError, IndexError) as exc:
        what = "MJCF" if kind == "mjcf" else "URDF"
        raise InputError(f"cannot read {shown(str(path))} as {what}: {shown(str(exc))}", field="robot.model") from None


def joint_facts(path: Path, kind: str) -> dict[str, JointFacts]:
    """Soft limits, mimic leaders and zero limits of a URDF's joints (nothing for MJCF)."""
    if kind != "urdf":
        return {}
    try:
        root = ET.fromstring(path.read_bytes())
    except ET.ParseError as exc:
        raise InputError(f"cannot read {shown(str(path))} as URDF: {exc}", field="robot.model") from None
    out: dict[str, JointFacts] = {}
    for j in root.iter("joint"):
        name = j.get("name", "")
        sc, mimic, limit = j.find("safety_controller"), j.find("mimic"), j.find("limit")
        soft = None
        if sc is not None and sc.get("soft_lower_limit") is not None and sc.get("soft_upper_limit") is not None:
            soft = (_number(sc.get("soft_lower_limit"), name), _number(sc.get("soft_upper_limit"), name))
        leader = None
        if mimic is not None and mimic.get("joint"):
            leader = (str(mimic.get("joint")), _number(mimic.get("multiplier", "1"), name),
                      _number(mimic.get("offset", "0"), name))
        given = limit is not None and limit.get("lower") is not None and limit.get("upper") is not None
        out[name] = JointFacts(soft, leader, _is_zero(limit, "effort"), _is_zero(limit, "velocity"), given)
    return out


def _number(text: str | None, joint: str) -> float:
    try:
        return float(text or "")
    except ValueError:
        raise InputError(f"joint {joint!r}: {shown(text)} is not a number", field="robot.model") from None


def _is_zero(limit: ET.Element | None, attr: str) -> bool:
    if limit is None or limit.get(attr) is None:
        return False
    try:
        return float(limit.get(attr, "")) == 0.0
    except ValueError:
        return False


def package_dirs(req: FileRequest) -> tuple[str, ...]:
    """Where `package://NAME/...` resolves: the robot file's folder and its parents (a package
    usually holds its urdf/ and meshes/), `package_paths`, then ROS_PACKAGE_PATH."""
    here = req.path.resolve().parent
    ros = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    dirs = [here, here.parent, here.parent.parent, *req.options.package_paths, *ros]
    return tuple(dict.fromkeys(str(d) for d in dirs))


def load_file_robot(req: FileRequest) -> Robot:
    """The robot of one URDF or MJCF file, as the module docstring says."""
    if not req.path.is_file():
        raise InputError(f"robot file {shown(str(req.path))} does not exist", field="robot.model")
    kind = file_format(req.path)
    model = read_model(req.path, kind)
    facts = joint_facts(req.path, kind)
    opt = req.options
    if opt.tool is not None:
        _add_tool(model, opt.tool)
    frame = req.frame or (opt.tool.name if opt.tool else None) or req.default_frame or _last_frame(model)
    fid = _frame(model, frame, "robot.frame")
    chain = _chain(model, fid, opt.base)
    locks = _locks(model, chain, req, facts)
    reduced = _reduced(model, locks)
    if opt.payload is not None:
        _add_payload(reduced, reduced.getFrameId(frame), opt.payload)
    robot = robot_from_model(reduced, name=req.name, frame=frame, source=req.path, locked=locks)
    robot = replace(robot, file_format=kind, package_dirs=package_dirs(req), packages=tuple(
                        (name, str(folder)) for name, folder in opt.packages),
                    srdf=opt.srdf, chain=tuple(robot.joint_names), couplings=couplings(robot, facts))
    return _checked_limits(robot, facts, opt.limits)


def _last_frame(model: pin.Model) -> str:
    return str(model.frames[len(model.frames) - 1].name)


def _frame(model: pin.Model, name: str, field: str) -> int:
    names = [f.name for f in model.frames if f.name != "universe"]
    if name not in names:
        raise UnknownNameError("frame", name, names, field=field)
    return int(model.getFrameId(name))


def _add_tool(model: pin.Model, tool: Tool) -> None:
    parent = model.frames[_frame(model, tool.parent, "robot.tool.parent")]
    here = pin.SE3(pin.rpy.rpyToMatrix(np.asarray(tool.rpy, dtype=float)), np.asarray(tool.position, dtype=float))
    model.addFrame(pin.Frame(tool.name, parent.parentJoint, int(model.getFrameId(tool.parent)),
                             parent.placement * here, pin.FrameType.OP_FRAME))


def _chain(model: pin.Model, fid: int, base: str | None) -> set[int]:
    """Joint ids from the base frame's joint (exclusive) down to the task frame's (inclusive)."""
    stop = 0 if base is None else int(model.frames[_frame(model, base, "robot.base")].parentJoint)
    chain: set[int] = set()
    j = int(model.frames[fid].parentJoint)
    while j != stop:
        if j == 0:
            raise InputError(f"the task frame {model.frames[fid].name!r} is not below {base!r}", field="robot.base")
        chain.add(j)
        j = int(model.parents[j])
    return chain


def _locks(model: pin.Model, chain: set[int], req: FileRequest, facts: Mapping[str, JointFacts]
           ) -> dict[str, float]:
    """The value of every joint off the chain (and of those the task locks), SI."""
    names = list(model.names)
    for jname in req.lock:
        if jname not in names:
            raise UnknownNameError("joint", jname, names[1:], field="robot.lock")
    given = {**dict(req.default_lock), **{k: _scaled(model, k, v, req) for k, v in req.lock.items()}}
    out: dict[str, float] = {}
    for jid in range(1, model.njoints):
        jname = names[jid]
        mimic = facts.get(jname, JointFacts()).mimic
        leader_planned = mimic is not None and model.getJointId(mimic[0]) in chain and mimic[0] not in given
        if jid in chain and jname not in given and (mimic is None or leader_planned):
            continue  # planned (a mimic joint of a planned leader: coupled to it, see `couplings`)
        if jname in given:
            out[jname] = given[jname]
        elif mimic is not None and mimic[0] in given:
            out[jname] = mimic[1] * given[mimic[0]] + mimic[2]
        else:
            out[jname] = float(pin.neutral(model)[model.joints[jid].idx_q]) if model.joints[jid].nq == 1 else 0.0
    if any(model.joints[model.getJointId(k)].nv > 1 for k in out):
        bad = [k for k in out if model.joints[model.getJointId(k)].nv > 1]
        raise InputError(f"joints {', '.join(bad)} are off the planned chain and have several degrees of freedom "
                         "(a floating base?): redplan locks single-DOF joints only; give robot.base",
                         field="robot.base")
    for jname, value in out.items():
        _check_lock(model, jname, value, req.lock_angle_scale if jname in req.lock else 1.0)
    return out


def couplings(robot: Robot, facts: Mapping[str, JointFacts]) -> tuple[Coupling, ...]:
    """The planned joints that mimic a planned leader: q_follower = multiplier q_leader + offset."""
    out = []
    for name in robot.joint_names:
        mimic = facts.get(name, JointFacts()).mimic
        if mimic is not None and mimic[0] in robot.joint_names:
            out.append(Coupling(name, mimic[0], mimic[1], mimic[2]))
    return tuple(out)


def _scaled(model: pin.Model, jname: str, value: float, req: FileRequest) -> float:
    jm = model.joints[model.getJointId(jname)]
    if jm.nv != 1:
        raise InputError(f"only single-DOF joints can be locked, not {jname!r}", field="robot.lock")
    return float(value) * (req.lock_angle_scale if joint_kind(jm)[0] != "prismatic" else 1.0)


def _check_lock(model: pin.Model, jname: str, value: float, unit: float) -> None:
    jm = model.joints[model.getJointId(jname)]
    if jm.nq != 1:
        return  # a continuous joint (cos, sin): any angle
    lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
    if lo < hi and not lo - tolerances.IN_LIMITS <= value <= hi + tolerances.IN_LIMITS:
        raise InputError(f"{jname} locked at {value / unit:.6g} lies outside its limits "
                         f"[{lo / unit:.6g}, {hi / unit:.6g}]", field=f"robot.lock.{jname}")


def locked_configuration(model: pin.Model, locks: Mapping[str, float]) -> np.ndarray:
    """Pinocchio's configuration with the locked joints at their values (a continuous joint's
    angle as its cos, sin pair), neutral elsewhere."""
    q = pin.neutral(model)
    for jname, value in locks.items():
        jm = model.joints[model.getJointId(jname)]
        if jm.nq == 2:
            q[jm.idx_q: jm.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q[jm.idx_q] = value
    return q


def _reduced(model: pin.Model, locks: Mapping[str, float]) -> pin.Model:
    if not locks:
        return model
    return pin.buildReducedModel(model, [model.getJointId(n) for n in locks], locked_configuration(model, locks))


def _add_payload(model: pin.Model, fid: int, payload: Payload) -> None:
    f = model.frames[fid]
    ixx, iyy, izz, ixy, ixz, iyz = payload.inertia
    inertia = pin.Inertia(payload.mass, np.asarray(payload.com, dtype=float),
                          np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
    model.appendBodyToJoint(f.parentJoint, inertia, f.placement)


def _checked_limits(robot: Robot, facts: Mapping[str, JointFacts], limits: str) -> Robot:
    """Soft limits applied, equal limits refused, zero and implausible limits reported."""
    lower, upper = robot.lower.copy(), robot.upper.copy()
    sources = []
    for i, j in enumerate(robot.joints):
        lo, hi = robot.model.lowerPositionLimit[j.idx_q], robot.model.upperPositionLimit[j.idx_q]
        fact = facts.get(j.name, JointFacts())
        if j.kind != "continuous" and fact.range_given and lo == hi:
            sources.append("placeholder")  # equal limits: not a range (`Robot.placeholder_limits`)
            continue
        source = "file" if np.isfinite(lower[i]) else "none"
        if limits == "soft" and fact.soft is not None and np.isfinite(lower[i]):
            lower[i], upper[i] = max(lower[i], fact.soft[0]), min(upper[i], fact.soft[1])
            source = "soft"
        sources.append(source)
    _report_drive_limits(robot, facts)
    return replace(robot, lower=lower, upper=upper, limit_sources=tuple(sources))


def _report_drive_limits(robot: Robot, facts: Mapping[str, JointFacts]) -> None:
    """Warnings, one per kind: limits written as 0 (taken as not given), implausible speeds."""
    for what in ("effort", "velocity"):
        zero = [j.name for j in robot.joints if getattr(facts.get(j.name, JointFacts()), f"{what}_zero")]
        if zero:
            log.warning('%s: %s=\"0\" in the robot file for %s: taken as not given', robot.name, what, ", ".join(zero))
    fast = [f"{j.name} ({robot.velocity_limit[i]:.3g})" for i, j in enumerate(robot.joints)
            if np.isfinite(robot.velocity_limit[i]) and robot.velocity_limit[i] > PLAUSIBLE_SPEED]
    if fast:
        log.warning("%s: velocity limits implausible for a drive (placeholders?): %s; give timing.velocity_limit",
                    robot.name, ", ".join(fast))


def file_geometry(robot: Robot, kind: pin.GeometryType) -> pin.GeometryModel:
    """A file robot's collision or visual geometry (`kind`), locked joints removed as its model
    was; meshes found through `robot.package_dirs`. A mesh that cannot be found is an
    InputError naming it and `robot.package_paths`."""
    assert robot.source is not None
    full = read_model(robot.source, robot.file_format or "urdf")
    try:
        if robot.file_format == "mjcf":
            geom = pin.buildGeomFromMJCF(full, str(robot.source), kind)
        else:
            geom = _urdf_geometry(robot, full, kind)
    except (RuntimeError, ValueError) as exc:
        raise InputError(f"the geometry of {shown(str(robot.source))} cannot be read: {shown(str(exc))}; where a "
                         "mesh is package://NAME/..., give the folder that holds NAME in robot.package_paths "
                         "(or ROS_PACKAGE_PATH)", field="robot.package_paths") from None
    if not robot.locked:
        return geom
    q = locked_configuration(full, robot.locked)
    _, reduced = pin.buildReducedModel(full, geom, [full.getJointId(n) for n in robot.locked], q)
    return reduced



def _urdf_geometry(robot: Robot, full: pin.Model, kind: pin.GeometryType) -> pin.GeometryModel:
    """The URDF's geometry; `package://NAME/` of a package given as NAME -> folder read from that folder."""
    assert robot.source is not None
    if not robot.packages:
        return pin.buildGeomFromUrdf(full, str(robot.source), kind, package_dirs=list(robot.package_dirs))
    text = robot.source.read_text()
    for name, folder in robot.packages:
        text = text.replace(f"package://{name}/", f"{folder}/")
    return pin.buildGeomFromUrdfString(full, text, kind, package_dirs=list(robot.package_dirs))

def locked_summary(robot: Robot) -> Sequence[str]:
    """'name = value' of every locked joint (SI)."""
    return [f"{k} = {v:.6g}" for k, v in robot.locked.items()]
