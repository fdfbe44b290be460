"""The task file's `environment` section: obstacles and the clearance kept (part of the task
schema, `planner.task.schema`; every key described by the docstring under it)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from planner.task.schema_types import Num, Positive, Strict

SHAPE_KEYS = {"sphere": ("center", "radius"), "box": ("center", "size"), "capsule": ("start", "end", "radius"),
              "cylinder": ("start", "end", "radius"), "mesh": ("file",)}
SHAPE_OPTIONAL = {"box": ("rotation", "rpy"), "mesh": ("position", "rotation", "rpy")}
MAX_LENGTH = 1e6  # m: a coordinate or size beyond this is not a robot cell's


class Obstacle(Strict):
    name: str
    """The obstacle's name (distinct), used in reports."""
    shape: Literal["sphere", "box", "capsule", "cylinder", "mesh"]
    """sphere, box, capsule, cylinder or mesh."""
    center: list[Num] | None = None
    """Centre [m] of a sphere or box (2 values: z = 0)."""
    radius: Positive | None = None
    """Radius [m] of a sphere, capsule or cylinder."""
    size: list[Positive] | None = None
    """Edge lengths [m] of a box."""
    start: list[Num] | None = None
    """First end [m] of a capsule's or cylinder's axis."""
    end: list[Num] | None = None
    """Second end [m] of a capsule's or cylinder's axis."""
    file: str | None = None
    """Mesh file of a mesh obstacle (STL, OBJ, DAE, ...: what coal's mesh loader reads), relative to the task file."""
    position: list[Num] | None = None
    """Position [m] of a mesh obstacle's origin."""
    rotation: list[Num] | None = None
    """Orientation [w, x, y, z] of a box or mesh."""
    rpy: list[Num] | None = None
    """Orientation as roll, pitch, yaw (file angle unit) of a box."""

    @model_validator(mode="after")
    def _keys_of_the_shape(self) -> Obstacle:
        allowed = {"name", "shape", *SHAPE_KEYS[self.shape], *SHAPE_OPTIONAL.get(self.shape, ())}
        extra = [k for k in self.model_fields_set if k not in allowed and getattr(self, k) is not None]
        if extra:
            raise ValueError(f"a {self.shape} takes no {', '.join(sorted(extra))} "
                             f"(it takes {', '.join(sorted(allowed))})")
        if self.rotation is not None and self.rpy is not None:
            raise ValueError("give rotation or rpy, not both")
        if self.rotation is not None and not any(self.rotation):
            raise ValueError("rotation is a quaternion [w, x, y, z] and must not be zero")
        for key in ("center", "start", "end", "position", "size", "radius"):
            v = getattr(self, key)
            if v is not None and max(abs(x) for x in (v if isinstance(v, list) else [v])) > MAX_LENGTH:
                raise ValueError(f"{key} lies beyond {MAX_LENGTH:g} m")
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
    """Clearance [m] kept from every obstacle and between the robot's links."""
    self_collision: bool | None = None  # default: where the robot has link geometry
    """Keep the robot's links apart (default: where the robot has link geometry)."""
    obstacles: list[Obstacle] = Field(default_factory=list)
    """The obstacles."""

    @field_validator("obstacles")
    @classmethod
    def _unique_names(cls, v: list[Obstacle]) -> list[Obstacle]:
        names = [o.name for o in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"obstacle names must be distinct: {', '.join(dup)}")
        return v
