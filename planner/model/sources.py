"""Where robots come from: a registry of robot sources (`robot.model`).

- `planar`: the patent's planar arms, built in (`planar3r`, `planarNr`);
- `example-robot-data`: robots of that package by name (the optional `[robots]` extra);
- `file`: any URDF or MJCF file, by path (`planner.model.robotfile`).

`load_robot(spec)` asks each source in order whether `spec` is its own; an unknown
name is answered with the names that exist. Adding a source is one `RobotSource`
and one `register_robot_source` call.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from planner.errors import InputError, MissingExtraError, UnknownNameError
from planner.model.robotfile import FileOptions, FileRequest, load_file_robot
from planner.model.robots import Coordinates, Robot, robot_from_model

log = logging.getLogger(__name__)

#: example-robot-data robots: URDF inside the package, default task frame and
#: joints locked by default (grippers and fingers are not part of the arm).
ERD_ROBOTS: dict[str, tuple[str, str, dict[str, float]]] = {
    "panda": (
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    ),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef", {}),
    "talos_left_arm": (
        "talos_data/robots/talos_left_arm.urdf",
        "gripper_left_base_link",
        {"gripper_left_joint": 0.0},
    ),
    "ur3": ("ur_description/urdf/ur3_robot.urdf", "tool0", {}),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", {}),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0", {}),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", {}),
    "z1": ("z1_description/urdf/z1.urdf", "link06", {"jointGripper": 0.0}),
    "double_pendulum": (
        "double_pendulum_description/urdf/double_pendulum.urdf",
        "link2",
        {},
    ),
}

_PLANAR = re.compile(r"^planar(\d+)r?$")

#: the patent's reference arm
PLANAR_LINK_LENGTH = 1.0  # m
PLANAR_LINK_MASS = 10.0  # kg
PLANAR_FRICTION = 30.0  # N m s / rad
GRAVITY = 9.81  # m / s^2


@dataclass(frozen=True)
class LoadRequest:
    """What a task file asks of its robot (SI, except revolute lock values: see `lock_angle_scale`)."""

    spec: str
    lock: Mapping[str, float]
    lengths: Sequence[float] | None
    masses: Sequence[float] | None
    base_dir: Path | None
    lock_angle_scale: float
    frame: str | None = None
    file_options: FileOptions = FileOptions()


@dataclass(frozen=True)
class RobotSource:
    name: str
    names: Callable[[], list[str]]  # what `redplan robots` lists and an unknown name is told
    claims: Callable[[str], bool]
    load: Callable[[LoadRequest], Robot]


ROBOT_SOURCES: list[RobotSource] = []


def register_robot_source(source: RobotSource) -> None:
    ROBOT_SOURCES.append(source)


MAX_PLANAR_LINKS = 64  # the symbolic model grows as n^3


def planar_arm(
    n: int = 3,
    lengths: Sequence[float] | None = None,
    masses: Sequence[float] | None = None,
    friction: float = PLANAR_FRICTION,
) -> Robot:
    """The patent's planar arm family.

    Revolute joints about z in the vertical x-y plane, link i a thin uniform rod
    of length l_i [m] and mass m_i [kg] along its x axis (centre of mass at
    l_i / 2, inertia m_i l_i^2 / 12 about the centre), gravity 9.81 m/s^2 along
    -y, viscous friction `friction` [N m s/rad] at every joint, joints q1..qN,
    frames link1..linkN (at each link's end) and `tip` (end of the last link).
    """
    if not 1 <= n <= MAX_PLANAR_LINKS:
        raise InputError(f"a planar arm has 1 to {MAX_PLANAR_LINKS} links, got {n}", field="robot.model")
    lengths = [PLANAR_LINK_LENGTH] * n if lengths is None else [float(v) for v in lengths]
    masses = [PLANAR_LINK_MASS] * n if masses is None else [float(v) for v in masses]
    if len(lengths) != n or len(masses) != n:
        raise InputError(f"planar{n}r needs {n} link lengths and masses", field="robot.links")
    if min(lengths) <= 0 or min(masses) <= 0:
        raise InputError("link lengths and masses must be positive", field="robot.links")
    model = pin.Model()
    model.name = f"planar{n}r"
    model.gravity = pin.Motion(np.array([0.0, -GRAVITY, 0.0]), np.zeros(3))
    parent = 0
    offset = 0.0
    for i, (length, mass) in enumerate(zip(lengths, masses, strict=True), start=1):
        placement = pin.SE3(np.eye(3), np.array([offset, 0.0, 0.0]))
        jid = model.addJoint(
            parent,
            pin.JointModelRZ(),
            placement,
            f"q{i}",
            np.array([np.inf]),
            np.array([np.inf]),
            np.array([-1e12]),
            np.array([1e12]),
        )
        inertia = np.diag([0.0, mass * length**2 / 12.0, mass * length**2 / 12.0])
        model.appendBodyToJoint(jid, pin.Inertia(mass, np.array([length / 2, 0, 0]), inertia), pin.SE3.Identity())
        model.addFrame(
            pin.Frame(f"link{i}", jid, 0, pin.SE3(np.eye(3), np.array([length, 0, 0])), pin.FrameType.OP_FRAME)
        )
        parent, offset = jid, length
    model.addFrame(
        pin.Frame("tip", parent, 0, pin.SE3(np.eye(3), np.array([lengths[-1], 0, 0])), pin.FrameType.OP_FRAME)
    )
    model.damping = np.full(n, friction)
    return robot_from_model(model, name=f"planar{n}r", frame="tip", viscous_friction=np.full(n, friction))


def erd_root() -> Path:
    """Folder of example-robot-data's robots, or a MissingExtraError."""
    from importlib import metadata  # on first use: `redplan check` of a planar task need not import it

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise MissingExtraError("example-robot-data", "robots", "example-robot-data robots") from exc
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not root.is_dir():
        raise MissingExtraError("example-robot-data", "robots", "example-robot-data robots")
    return root


def _load_planar(req: LoadRequest) -> Robot:
    if req.lock:
        raise InputError("planar arms have no joints to lock", field="robot.lock")
    m = _PLANAR.match(req.spec)
    assert m is not None
    return planar_arm(int(m.group(1)), req.lengths, req.masses)


def _file_request(req: LoadRequest, path: Path, name: str, **defaults: Any) -> FileRequest:
    return FileRequest(path=path, name=name, lock=dict(req.lock), lock_angle_scale=req.lock_angle_scale,
                       frame=req.frame, options=req.file_options, **defaults)


def _load_erd(req: LoadRequest) -> Robot:
    rel, default_frame, default_lock = ERD_ROBOTS[req.spec]
    root = erd_root()
    opt = req.file_options
    opt = replace(opt, package_paths=(*opt.package_paths, root, root.parent, root.parent.parent))
    file = _file_request(replace(req, file_options=opt), root / rel, req.spec, default_frame=default_frame,
                         default_lock=default_lock)
    return load_file_robot(file)


def _load_robot_file(req: LoadRequest) -> Robot:
    path = Path(req.spec)
    if not path.is_absolute() and req.base_dir is not None:
        path = req.base_dir / path
    return load_file_robot(_file_request(req, path, path.stem))


register_robot_source(RobotSource("planar", lambda: ["planar3r", "planar<N>r"], lambda s: bool(_PLANAR.match(s)),
                                  _load_planar))
register_robot_source(RobotSource("example-robot-data", lambda: list(ERD_ROBOTS), lambda s: s in ERD_ROBOTS,
                                  _load_erd))
register_robot_source(RobotSource("file", lambda: ["path/to/robot.urdf", "path/to/robot.xml (MJCF)"],
                                  lambda s: s.lower().endswith((".urdf", ".xml", ".mjcf")) or "/" in s,
                                  _load_robot_file))


def robot_names() -> list[str]:
    return ["planar3r", "planarNr (N >= 1)", *ERD_ROBOTS]


def load_robot(spec: str, *, frame: str | None = None, lock: Mapping[str, float] | None = None,
               coordinates: Coordinates = "relative", lengths: Sequence[float] | None = None,
               masses: Sequence[float] | None = None, base_dir: Path | None = None, lock_angle_scale: float = 1.0,
               **file_options: Any) -> Robot:
    """Load a robot by built-in name, example-robot-data name or robot file (URDF, MJCF).

    `lock` values are in SI units (rad or m), except that revolute ones are multiplied by
    `lock_angle_scale` (pi / 180 for a task file in degrees). Default locks of example-robot-data
    robots (grippers, fingers) are kept unless overridden by name. `file_options`: `base`,
    `tool`, `limits`, `payload`, `package_paths`, `srdf` of a robot file
    (`planner.model.robotfile`).
    """
    req = LoadRequest(spec, dict(lock or {}), lengths, masses, base_dir, lock_angle_scale, frame,
                      FileOptions(**file_options))
    source = next((s for s in ROBOT_SOURCES if s.claims(spec)), None)
    if source is None:
        valid = [n for s in ROBOT_SOURCES if s.name != "file" for n in s.names()]
        raise UnknownNameError("robot", spec, valid, field="robot.model")
    return source.load(req).with_frame(frame).with_coordinates(coordinates)
