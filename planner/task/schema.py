"""The task file: YAML validated by pydantic.

`load_task(path)` returns a `TaskFile`; every mistake becomes an `InputError`
whose field is the dotted path of the key (``redundancy.tasks[0].weights``) and
whose message says what was expected. Unknown keys are errors with a
did-you-mean suggestion. Values keep the file's units here; `planner.task.problem`
converts them to SI.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from planner import tolerances
from planner.errors import InputError, close_matches, shown
from planner.task.environment_schema import Environment, Obstacle
from planner.task.schema_types import ExpressionText, Int, NonNegative, Num, Positive, Strict
from planner.task.yamlsafe import MAX_BYTES, check_values, load_yaml

PATH_KINDS = ("expression", "line", "circle", "waypoints", "point")
MAX_SAMPLES = 100_000  # path samples; the NLP and the report hold a few N x n arrays each
MAX_GRIDPOINTS = 100_000
MAX_STARTS = 10_000
PLAN_SUFFIXES = (".h5", ".hdf5")


class Links(Strict):
    lengths: list[Annotated[Num, Field(gt=0)]] | None = None
    """Link lengths [m] of a built-in planar arm (one per link; default 1 m each)."""
    masses: list[Annotated[Num, Field(gt=0)]] | None = None
    """Link masses [kg] of a built-in planar arm (uniform rods; default 10 kg each)."""


class ToolSpec(Strict):
    parent: str
    """The frame the tool is fixed to."""
    position: tuple[Num, Num, Num] = (0.0, 0.0, 0.0)
    """The tool frame's origin [m] in the parent frame."""
    rpy: tuple[Num, Num, Num] = (0.0, 0.0, 0.0)
    """The tool frame's orientation in the parent frame as roll, pitch, yaw (file angle unit)."""
    name: str = "tool"
    """The tool frame's name (robot.frame names it; the default task frame)."""


class PayloadSpec(Strict):
    mass: Annotated[Num, Field(gt=0)]
    """Mass [kg] of a rigid body fixed to the task frame."""
    com: tuple[Num, Num, Num] = (0.0, 0.0, 0.0)
    """Its centre of mass [m] in the task frame."""
    inertia: tuple[Num, Num, Num, Num, Num, Num] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Its inertia about the centre of mass [kg m^2]: ixx, iyy, izz, ixy, ixz, iyz in the task frame's axes."""


class RobotSpec(Strict):
    model: str
    """planar3r or planarNr (built in), an example-robot-data name (panda, ur5, ...), or a path to a URDF file."""
    link_radius: Annotated[Num, Field(gt=0)] = 0.05  # m, the built-in planar arms' link capsules
    """Radius [m] of a built-in planar arm's link capsules (collision geometry)."""
    frame: str | None = None
    """The task frame (a frame of the model); default: the robot's end effector."""
    joint_coordinates: Literal["relative", "absolute"] = "relative"
    """relative (the model's joints) or absolute (each planar link's angle from the base x-axis)."""
    lock: dict[str, Num] = Field(default_factory=dict)
    """Joints held fixed, name -> value (file angle unit); they are not planned."""
    joint_limits: dict[str, tuple[Num, Num]] = Field(default_factory=dict)
    """Joint limits that replace the model's, name -> [lower, upper] (file angle unit)."""
    links: Links | None = None
    """Link lengths and masses of a built-in planar arm."""
    package_paths: list[str] | dict[str, str] = Field(default_factory=list)
    """Folders that hold the packages a robot file's package://NAME/... meshes name; or a mapping
    NAME -> the package's own folder, where that folder is not named NAME (relative to the task file)."""
    base: str | None = None
    """The frame the planned chain starts from; the joints above it are locked (default: the model's root)."""
    tool: ToolSpec | None = None
    """A fixed tool frame added to the robot."""
    srdf: str | None = None
    """The SRDF whose disabled collision pairs are not checked (default: found beside the robot file)."""
    limits: Literal["soft", "hard"] = "soft"
    """soft: a URDF joint's safety_controller soft limits where given; hard: its limit tags."""
    payload: PayloadSpec | None = None
    """A rigid body fixed to the task frame (dynamics, gravity and torques)."""


class Line(Strict):
    start: list[Num]
    """First point, in the order of path.coordinates."""
    end: list[Num]
    """Last point, reached at constant speed over path.time."""


class Circle(Strict):
    center: list[Num]
    """Centre [m] (2 or 3 values)."""
    radius: Num
    """Radius [m]."""
    normal: list[Num] = Field(default_factory=lambda: [0.0, 0.0, 1.0])
    """Normal of the circle's plane (right-handed sense of travel)."""
    start_angle: Num = 0.0
    """Angle of the first point (file angle unit), from the plane's first axis."""
    turns: Num = 1.0
    """Turns travelled over path.time."""


class Waypoint(Strict):
    t: Num
    """Time [s] of the waypoint."""
    position: list[Num]
    """Position, in the order of path.coordinates."""
    quaternion: list[Num] | None = None
    """Orientation [w, x, y, z] (with orientation: full; slerp between waypoints)."""


class TolerancePosition(Strict):
    box: tuple[NonNegative, NonNegative, NonNegative] | None = None
    """Half-widths [m] along the tolerance frame's x, y, z (0: that axis exact)."""
    radius: NonNegative | None = None
    """A ball of this radius [m] about the target instead of a box."""

    @model_validator(mode="after")
    def _one(self) -> TolerancePosition:
        if (self.box is None) == (self.radius is None):
            raise ValueError("give exactly one of box, radius")
        return self


class Tolerance(Strict):
    frame: Literal["target", "world"] = "target"
    """Axes of the position box: target (the desired pose's) or world."""
    position: TolerancePosition | None = None
    """How far the task frame's origin may be from the target."""
    about_axis: tuple[Num, Num] | None = None
    """[lo, hi]: the rotation about the task axis (`axis`) allowed (file angle unit; a turn or more: free)."""
    cone: NonNegative | None = None
    """The largest angle between the task axis and its target direction (file angle unit)."""

    @model_validator(mode="after")
    def _ordered(self) -> Tolerance:
        if self.about_axis is not None and self.about_axis[0] > self.about_axis[1]:
            raise InputError(f"about_axis [lo, hi] needs lo <= hi, got {list(self.about_axis)}",
                             field="path.tolerance.about_axis")
        return self


class PathSpec(Strict):
    coordinates: list[Literal["x", "y", "z", "phi"]]
    """Task position rows: any of x, y, z of the task frame's origin (world), or phi for a planar arm."""
    orientation: Literal["none", "full", "axis"] = "none"
    """none, full (3 rows) or axis (2 rows: the frame's `axis` along `direction`)."""
    axis: Literal["x", "y", "z"] = "z"
    """The task frame's axis that orientation: axis points along direction."""
    time: tuple[Num, Num] = (0.0, 1.0)
    """[t0, t1] [s], the path's time range."""
    samples: Int = Field(100, ge=1, le=MAX_SAMPLES)
    """Samples along the path (the plan's resolution)."""
    repeat: Int = Field(1, ge=1, le=1000)  # the path run this many times (closed paths)
    """A closed path run this many times."""
    expression: dict[str, ExpressionText] | None = None
    """Formulas of t per coordinate (x, y, z, phi), e.g. "sqrt(2) + sin(0.5*t)"."""
    line: Line | None = None
    """A straight line at constant speed."""
    circle: Circle | None = None
    """A circle (or arc of several turns)."""
    waypoints: list[Waypoint] | None = None
    """Timed waypoints, interpolated by `interpolation`."""
    point: list[Num] | None = None
    """One fixed target (a single optimal configuration, no timing)."""
    interpolation: Literal["linear", "cubic"] = "linear"
    """Between waypoints: linear or cubic (spline)."""
    rotation: list[Num] | None = None
    """Target orientation [w, x, y, z] for orientation: full."""
    rpy: list[Num] | None = None
    """Target orientation as roll, pitch, yaw (file angle unit) for orientation: full."""
    direction: list[Num] | None = None
    """Target direction [dx, dy, dz] (world) of the frame's axis for orientation: axis."""
    tolerance: Tolerance | None = None
    """The region around each target the task frame may use (tolerated rows become bounds)."""

    @field_validator("coordinates")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("coordinates must not repeat")
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> PathSpec:
        given = [k for k in PATH_KINDS if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of {', '.join(PATH_KINDS)} (got {given or 'none'})")
        if given[0] != "point" and not self.time[1] > self.time[0]:
            raise InputError(f"time range [{self.time[0]}, {self.time[1]}] must be increasing (t1 > t0)",
                             field="path.time")
        if self.rotation is not None and not any(self.rotation):
            raise InputError("a quaternion [w, x, y, z] must not be zero", field="path.rotation")
        if not self.coordinates and self.orientation == "none":
            raise ValueError("coordinates is empty and orientation is none: nothing to track")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in PATH_KINDS if getattr(self, k) is not None)


class Initial(Strict):
    angles: list[Num] | None = None
    """The initial configuration (file angle unit; absolute link angles with joint_coordinates: absolute)."""
    optimal: bool = False
    """Start at the top criterion's best optimum at the path's first point (initial: optimal is short for it)."""
    tolerance: Num = Field(tolerances.DEFAULT_START_TOLERANCE, gt=0)
    """How far [m or rad] the given start may be from the path's first point."""
    starts: Int = Field(48, ge=1, le=MAX_STARTS)
    """Random starts of the optimal-start search."""
    search: Literal["batched", "per-start"] = "batched"  # per-start: one Ipopt solve per start (reference)
    """batched (all starts at once) or per-start (one Ipopt solve per start, the reference)."""
    reuse: bool = True
    """Start from the search's answer of an earlier run of the same task (kept on disk, checked); false: search."""

    @model_validator(mode="after")
    def _one(self) -> Initial:
        if (self.angles is None) == (not self.optimal):
            raise ValueError("give either angles: [...] or optimal: true (or write initial: optimal)")
        return self


class TaskEntry(BaseModel):
    """One additional task; keys other than the listed ones are criterion parameters."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    criterion: str
    """The criterion's name (redplan criteria lists them with their parameters)."""
    priority: Int = Field(1, ge=1)
    """Priority level (1 = highest); levels are optimised lexicographically."""
    weight: Num = Field(1.0, gt=0)
    """Weight within its level."""
    scale: Num | None = Field(None, gt=0)
    """Divides the criterion (default: its value at the start, 1 where that is 0)."""
    sense: Literal["min", "max", "track"] | None = None
    """min, max or track (the criterion's default where omitted)."""

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class Redundancy(Strict):
    method: Literal["stationarity", "minimize"] = "stationarity"
    """stationarity (configuration control, N_e dL/dq = 0) or minimize (the integral of the criteria)."""
    form: Literal["auto", "cofactor", "multiplier"] = "auto"
    """auto, cofactor (r = 1) or multiplier: how stationarity is written."""
    search: Literal["local", "global", "branch"] = "local"  # branch: local, never the global search
    """local (the start's branch; a costly detour compared with global), global (dynamic programming,
    r = 1) or branch (the start's branch only)."""
    slack: Num = Field(tolerances.DEFAULT_SLACK, ge=0)
    """Relative slack a lower priority level may cost a higher one's optimum."""
    smoothness: Num = Field(tolerances.DEFAULT_SMOOTHNESS, ge=0)
    """Weight of the smoothness term sum |dq/ds|^2."""
    max_step: Num | None = Field(None, gt=0)  # file's angle unit, per sample; None: auto
    """Largest joint step between neighbouring samples (file angle unit); default 995 deg over the path."""
    cyclic: bool = False  # a closed path's plan ends where it starts
    """A closed path's plan ends where it starts."""
    tasks: list[TaskEntry] = Field(min_length=1)
    """The additional tasks: criteria to keep optimal or track, with priorities and weights."""


class Timing(Strict):
    method: Literal["toppra", "path", "none"] = "toppra"
    """toppra (time-optimal under the limits), path (the path's own time law) or none."""
    velocity_limit: list[Num] | None = None
    """Joint velocity limits [rad/s or m/s], one per model joint; default: the robot file's."""
    acceleration_limit: list[Num] | None = None
    """Joint acceleration limits [rad/s^2 or m/s^2], one per model joint."""
    torque_limit: list[Num] | None = None
    """Joint torque limits [N m or N], one per model joint; default: the robot file's."""
    dt: Num = Field(0.01, gt=0)
    """Sampling period [s] of the exported trajectory."""
    payload: Num | None = Field(None, ge=0)  # kg at the task frame origin
    """Point mass [kg] at the task frame for the inverse dynamics."""
    gridpoints: Int | None = Field(None, ge=10, le=MAX_GRIDPOINTS)
    """TOPP-RA grid points (default: from the path's samples)."""
    tcp_speed: Num | None = Field(None, gt=0)
    """Largest speed [m/s] of the task frame's origin."""
    tcp_angular_speed: Num | None = Field(None, gt=0)
    """Largest angular speed of the task frame [rad/s or deg/s: the file's angle unit]."""
    tcp_acceleration: Num | None = Field(None, gt=0)
    """Largest acceleration [m/s^2] of the task frame's origin."""
    feed: Num | None = Field(None, gt=0)
    """Process speed [m/s]: the task frame's origin moves at it wherever every limit allows it."""
    duration: Num | None = Field(None, gt=0)
    """Target duration [s]: the time-optimal law slowed to it (exit 1 where the limits need longer)."""
    jerk_limit: list[Num] | None = None
    """Joint jerk limits [rad/s^3 or m/s^3], one per model joint: a path-preserving, jerk-limited time law."""


class Segment(Strict):
    """One segment of a program: a Cartesian segment (`path`) or a joint move (`move: joint`)."""

    name: str
    """The segment's name (distinct), used in reports, the plan's /program table and the exports."""
    path: PathSpec | None = None
    """A Cartesian segment's path: every key of the task file's `path` (its time range its own)."""
    move: Literal["joint"] | None = None
    """joint: a move in joint space from where the previous segment ends (around the obstacles)."""
    to: Literal["optimal"] | list[Num] = "optimal"
    """Where a joint move ends: optimal (the next Cartesian segment's optimal start) or the angles [...]."""
    speed: Positive | None = None
    """The tool's speed [m/s]: a Cartesian segment's process speed (its feed), a joint move's largest TCP speed."""
    blend: NonNegative = 0.0
    """Radius [m] of the blend into the next Cartesian segment (0: the two join at rest)."""
    approach: Positive | None = None
    """Length [m] of a straight approach along the tool axis, generated before the segment."""
    retreat: Positive | None = None
    """Length [m] of a straight retreat along the tool axis, generated after the segment."""
    time_budget: Positive = 10.0
    """Seconds the joint move's sampling-based planner may take (exit 1 where it finds no path)."""

    @model_validator(mode="after")
    def _one_kind(self) -> Segment:
        if (self.path is None) == (self.move is None):
            raise ValueError("give exactly one of path (a Cartesian segment) or move: joint")
        cartesian = ("blend", "approach", "retreat")
        joint = ("to", "time_budget")
        wrong = [k for k in (joint if self.path is not None else cartesian) if k in self.model_fields_set]
        if wrong:
            kind = "a Cartesian segment" if self.path is not None else "a joint move"
            raise ValueError(f"{kind} takes no {', '.join(wrong)}")
        return self


class TaskFile(Strict):
    name: str | None = None
    """The task's name (plan files and reports)."""
    description: str | None = None
    """Free text."""
    angle_unit: Literal["deg", "rad"] = "deg"
    """deg or rad: the unit of every angle in the file (timing limits are always SI)."""
    robot: RobotSpec
    """The robot."""
    path: PathSpec
    """The end-effector path (or `program`)."""
    program: list[Segment] | None = Field(None, min_length=1)
    """Instead of `path`: a job of several segments planned as one plan (Cartesian segments and joint moves)."""
    initial: Initial
    """The initial configuration: angles, or optimal."""
    redundancy: Redundancy
    """What the spare degrees of freedom achieve."""
    timing: Timing = Field(default_factory=lambda: Timing())
    """The time law and its limits."""
    environment: Environment | None = None
    """Obstacles and the clearance kept."""
    output: str | None = None
    """The plan file (.h5), relative to the task file."""

    @model_validator(mode="before")
    @classmethod
    def _program_or_path(cls, data: Any) -> Any:
        # `path` is the first Cartesian segment's in a program (`planner.task.program` plans them all)
        if not isinstance(data, dict) or data.get("program") is None:
            return data
        if "path" in data:
            raise InputError("give path (one path) or program (a job of segments), not both", field="program")
        segments = data["program"] if isinstance(data["program"], list) else []
        first = next((g["path"] for g in segments if isinstance(g, dict) and isinstance(g.get("path"), dict)), None)
        if first is None:
            raise InputError("a program needs at least one Cartesian segment (one with a path)", field="program")
        return {**data, "path": first}

    @field_validator("program")
    @classmethod
    def _distinct_names(cls, v: list[Segment] | None) -> list[Segment] | None:
        names = [g.name for g in v or []]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"segment names must be distinct: {', '.join(dup)}")
        return v

    @field_validator("initial", mode="before")
    @classmethod
    def _optimal_shorthand(cls, v: Any) -> Any:
        return {"optimal": True} if v == "optimal" else v

    @field_validator("output")
    @classmethod
    def _plan_suffix(cls, v: str | None) -> str | None:
        # a task file is often someone else's: its output can only name a plan file
        if v is not None and not v.lower().endswith(PLAN_SUFFIXES):
            raise ValueError(f"must name a plan file ending in {' or '.join(PLAN_SUFFIXES)}, got {shown(v)}")
        return v


def task_schema() -> dict[str, Any]:
    """The task file's JSON Schema (draft 2020-12), from the pydantic model: what `redplan schema`
    prints, for editors that validate YAML, every key described by the docstring under it here
    (read from this module's source when a schema is asked for, not when a task is read). It
    also admits the shorthand `initial: optimal` and a criterion's own parameters beside
    `criterion` in `redundancy.tasks`."""
    schema = TaskFile.model_json_schema()
    docs = _attribute_docs()
    for name, node in [("TaskFile", schema), *schema["$defs"].items()]:
        for key, prop in node.get("properties", {}).items():
            if key in docs.get(name, {}):
                prop["description"] = docs[name][key]
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "redplan task file"
    initial = schema["properties"]["initial"]
    schema["properties"]["initial"] = {"description": initial.pop("description", ""),
                                       "anyOf": [initial, {"const": "optimal"}]}
    schema["required"] = [k for k in schema["required"] if k != "path"]
    schema["oneOf"] = [{"required": ["path"]}, {"required": ["program"]}]
    entry = schema["$defs"]["TaskEntry"]
    entry["description"] = ("One additional task; keys other than the listed ones are the criterion's parameters "
                            "(redplan criteria lists them).")
    return schema


def _attribute_docs() -> dict[str, dict[str, str]]:
    """Class name -> field name -> the string literal under the field in the schema's sources
    (this module and `planner.task.environment_schema`)."""
    out: dict[str, dict[str, str]] = {}
    for source in (Path(__file__), Path(__file__).with_name("environment_schema.py")):
        out.update(_docs_of(ast.parse(source.read_text())))
    return out


def _docs_of(tree: ast.Module) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        pairs = zip(node.body[:-1], node.body[1:], strict=True)
        out[node.name] = {a.target.id: inspect.cleandoc(b.value.value) for a, b in pairs
                          if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                          and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                          and isinstance(b.value.value, str)}
    return out


# ---------------------------------------------------------------------------

_MODELS: dict[str, type[BaseModel]] = {
    "": TaskFile, "robot": RobotSpec, "robot.links": Links, "robot.tool": ToolSpec, "robot.payload": PayloadSpec,
    "path": PathSpec, "path.line": Line,
    "path.circle": Circle, "path.waypoints": Waypoint, "initial": Initial, "redundancy": Redundancy,
    "redundancy.tasks": TaskEntry, "timing": Timing, "environment": Environment, "environment.obstacles": Obstacle,
    "program": Segment, "program.path": PathSpec, "program.path.line": Line, "program.path.circle": Circle,
    "program.path.waypoints": Waypoint,
}


def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif str(part).startswith("function-") or part in ("tagged-union",):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def _message(err: dict[str, Any]) -> tuple[str, str]:
    loc = tuple(p for p in err["loc"] if not str(p).startswith("function-"))
    field = _dotted(loc)
    kind = err["type"]
    if kind == "extra_forbidden":
        parent = ".".join(str(p) for p in loc[:-1] if not isinstance(p, int))
        model = _MODELS.get(parent)
        valid = list(model.model_fields) if model else []
        close = close_matches(str(loc[-1]), valid)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        return field, f"unknown key {loc[-1]!r}.{hint} Valid keys: {', '.join(valid)}"
    if kind == "missing":
        return field, "this key is required"
    msg = err["msg"]
    if "input" in err and kind not in ("value_error",):
        msg += f" (got {shown(err['input'])})"
    return field, msg.removeprefix("Value error, ")


def parse_task(data: Any, *, source: str = "task file") -> TaskFile:
    if not isinstance(data, dict):
        raise InputError(f"{source} must be a YAML mapping of keys (robot, path, ...)")
    check_values(data)
    try:
        return TaskFile.model_validate(data)
    except ValidationError as exc:
        errs = [_message(dict(e)) for e in exc.errors()]
        if data.get("program") is not None:  # `path` repeats the first segment's errors
            errs = [e for e in errs if not e[0].startswith("path")] or errs
        field, msg = errs[0]
        more = "".join(f"\n  {f}: {m}" for f, m in errs[1:6])
        raise InputError(msg + more, field=field or None) from None


def read_task_text(path: Path) -> str:
    """The text of a task file: a regular file of UTF-8 text, of reasonable size."""
    name = shown(str(path))
    if not path.exists():
        raise InputError(f"task file {name} does not exist", field="TASK")
    if path.is_dir():
        raise InputError(f"{name} is a folder, not a task file", field="TASK")
    if not path.is_file():
        raise InputError(f"{name} is not a regular file (a device, pipe or socket)", field="TASK")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise InputError(f"{name} has {size} bytes; a task file has at most {MAX_BYTES}", field="TASK")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {name}: {exc.strerror}", field="TASK") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{name} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})",
                         field="TASK") from None


def load_task(path: str | Path) -> tuple[TaskFile, str]:
    """Read and validate a task file; returns the model and the file's text."""
    path = Path(path)
    text = read_task_text(path)
    return parse_task(load_yaml(text, source=str(path)), source=str(path)), text
