"""The task file (design.md §10): YAML validated by pydantic.

`load_task(path)` returns a `TaskFile`; every mistake becomes an `InputError`
whose field is the dotted path of the key (``redundancy.tasks[0].weights``) and
whose message says what was expected. Unknown keys are errors with a
did-you-mean suggestion. Values keep the file's units here; `planner.task.problem`
converts them to SI.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from planner.errors import InputError, close_matches, shown
from planner.task.yamlsafe import MAX_BYTES, check_values, load_yaml

PATH_KINDS = ("expression", "line", "circle", "waypoints", "point")
MAX_SAMPLES = 100_000  # path samples; the NLP and the report hold a few N x n arrays each
MAX_GRIDPOINTS = 100_000
MAX_STARTS = 10_000
PLAN_SUFFIXES = (".h5", ".hdf5")


def _not_bool(v: Any) -> Any:
    if isinstance(v, bool):
        raise ValueError(f"expected a number, got {v}")
    return v


def _expression_text(v: Any) -> Any:
    # a constant coordinate may be written as a number
    return repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


Num = Annotated[float, BeforeValidator(_not_bool)]
Int = Annotated[int, BeforeValidator(_not_bool)]
ExpressionText = Annotated[str, BeforeValidator(_expression_text)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Links(Strict):
    lengths: list[Annotated[Num, Field(gt=0)]] | None = None
    masses: list[Annotated[Num, Field(gt=0)]] | None = None


class RobotSpec(Strict):
    model: str
    link_radius: Annotated[Num, Field(gt=0)] = 0.05  # m, the built-in planar arms' link capsules
    frame: str | None = None
    joint_coordinates: Literal["relative", "absolute"] = "relative"
    lock: dict[str, Num] = Field(default_factory=dict)
    joint_limits: dict[str, tuple[Num, Num]] = Field(default_factory=dict)
    links: Links | None = None


class Line(Strict):
    start: list[Num]
    end: list[Num]


class Circle(Strict):
    center: list[Num]
    radius: Num
    normal: list[Num] = Field(default_factory=lambda: [0.0, 0.0, 1.0])
    start_angle: Num = 0.0
    turns: Num = 1.0


class Waypoint(Strict):
    t: Num
    position: list[Num]
    quaternion: list[Num] | None = None


class PathSpec(Strict):
    coordinates: list[Literal["x", "y", "z", "phi"]]
    orientation: Literal["none", "full", "axis"] = "none"
    axis: Literal["x", "y", "z"] = "z"
    time: tuple[Num, Num] = (0.0, 1.0)
    samples: Int = Field(100, ge=1, le=MAX_SAMPLES)
    repeat: Int = Field(1, ge=1, le=1000)  # the path run this many times (closed paths)
    expression: dict[str, ExpressionText] | None = None
    line: Line | None = None
    circle: Circle | None = None
    waypoints: list[Waypoint] | None = None
    point: list[Num] | None = None
    interpolation: Literal["linear", "cubic"] = "linear"
    rotation: list[Num] | None = None
    rpy: list[Num] | None = None
    direction: list[Num] | None = None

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
            raise ValueError(f"time range [{self.time[0]}, {self.time[1]}] must be increasing (t1 > t0)")
        if not self.coordinates and self.orientation == "none":
            raise ValueError("coordinates is empty and orientation is none: nothing to track")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in PATH_KINDS if getattr(self, k) is not None)


class Initial(Strict):
    angles: list[Num] | None = None
    optimal: bool = False
    tolerance: Num = Field(1e-6, gt=0)
    starts: Int = Field(48, ge=1, le=MAX_STARTS)
    search: Literal["batched", "per-start"] = "batched"  # per-start: one Ipopt solve per start (reference)

    @model_validator(mode="after")
    def _one(self) -> Initial:
        if (self.angles is None) == (not self.optimal):
            raise ValueError("give either angles: [...] or optimal: true (or write initial: optimal)")
        return self


class TaskEntry(BaseModel):
    """One additional task; keys other than the listed ones are criterion parameters."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    criterion: str
    priority: Int = Field(1, ge=1)
    weight: Num = Field(1.0, gt=0)
    scale: Num | None = Field(None, gt=0)
    sense: Literal["min", "max", "track"] | None = None

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class Redundancy(Strict):
    method: Literal["stationarity", "minimize"] = "stationarity"
    form: Literal["auto", "cofactor", "multiplier"] = "auto"
    search: Literal["local", "global", "branch"] = "local"  # branch: local, never the global search
    slack: Num = Field(1e-6, ge=0)
    smoothness: Num = Field(1e-3, ge=0)
    max_step: Num | None = Field(None, gt=0)  # file's angle unit, per sample; None: auto
    cyclic: bool = False  # a closed path's plan ends where it starts (design.md §15)
    tasks: list[TaskEntry] = Field(min_length=1)


class Timing(Strict):
    method: Literal["toppra", "path", "none"] = "toppra"
    velocity_limit: list[Num] | None = None
    acceleration_limit: list[Num] | None = None
    torque_limit: list[Num] | None = None
    dt: Num = Field(0.01, gt=0)
    payload: Num | None = Field(None, ge=0)  # kg at the task frame origin
    gridpoints: Int | None = Field(None, ge=10, le=MAX_GRIDPOINTS)


Positive = Annotated[Num, Field(gt=0)]
SHAPE_KEYS = {"sphere": ("center", "radius"), "box": ("center", "size"), "capsule": ("start", "end", "radius"),
              "cylinder": ("start", "end", "radius"), "mesh": ("file",)}


class Obstacle(Strict):
    name: str
    shape: Literal["sphere", "box", "capsule", "cylinder", "mesh"]
    center: list[Num] | None = None
    radius: Positive | None = None
    size: list[Positive] | None = None
    start: list[Num] | None = None
    end: list[Num] | None = None
    file: str | None = None
    position: list[Num] | None = None
    rotation: list[Num] | None = None
    rpy: list[Num] | None = None

    @model_validator(mode="after")
    def _keys_of_the_shape(self) -> Obstacle:
        missing = [k for k in SHAPE_KEYS[self.shape] if getattr(self, k) is None]
        if missing:
            raise ValueError(f"a {self.shape} needs {', '.join(missing)}")
        for key, sizes in (("center", (2, 3)), ("start", (2, 3)), ("end", (2, 3)), ("size", (3,)),
                           ("position", (3,)), ("rotation", (4,)), ("rpy", (3,))):
            v = getattr(self, key)
            if v is not None and len(v) not in sizes:
                raise ValueError(f"{key} needs {' or '.join(map(str, sizes))} values, got {len(v)}")
        return self


class Environment(Strict):
    margin: Annotated[Num, Field(ge=0)] = 0.01  # m, the clearance kept
    self_collision: bool | None = None  # default: where the robot has link geometry
    obstacles: list[Obstacle] = Field(default_factory=list)

    @field_validator("obstacles")
    @classmethod
    def _unique_names(cls, v: list[Obstacle]) -> list[Obstacle]:
        names = [o.name for o in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"obstacle names must be distinct: {', '.join(dup)}")
        return v


class TaskFile(Strict):
    name: str | None = None
    description: str | None = None
    angle_unit: Literal["deg", "rad"] = "deg"
    robot: RobotSpec
    path: PathSpec
    initial: Initial
    redundancy: Redundancy
    timing: Timing = Field(default_factory=lambda: Timing())
    environment: Environment | None = None
    output: str | None = None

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


# ---------------------------------------------------------------------------

_MODELS: dict[str, type[BaseModel]] = {
    "": TaskFile, "robot": RobotSpec, "robot.links": Links, "path": PathSpec, "path.line": Line,
    "path.circle": Circle, "path.waypoints": Waypoint, "initial": Initial, "redundancy": Redundancy,
    "redundancy.tasks": TaskEntry, "timing": Timing, "environment": Environment, "environment.obstacles": Obstacle,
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
