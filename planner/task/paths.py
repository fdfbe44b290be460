"""End-effector paths (design.md §2, §10): expressions, lines, circles, waypoints, points.

A path maps time t in [t0, t1] to the desired task coordinates. `sample_path`
evaluates it at N points and returns `PathSamples` in SI units.

Expressions are parsed with `ast` and evaluated by a small interpreter over
numpy arrays: numbers, t, pi, e, + - * / **, unary minus, and the functions
sin cos tan sqrt exp log atan2 abs. Anything else (attribute access, calls of
other names, subscripts, comprehensions, imports) is rejected before anything
runs; `eval` is never used.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from planner.errors import InputError, shown

_FUNCS: dict[str, Callable[..., Any]] = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "sqrt": np.sqrt,
    "exp": np.exp,
    "log": np.log,
    "atan2": np.arctan2,
    "abs": np.abs,
}
_CONSTS = {"pi": math.pi, "e": math.e}
_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: np.add,
    ast.Sub: np.subtract,
    ast.Mult: np.multiply,
    ast.Div: np.divide,
    ast.Pow: np.power,
}


MAX_EXPRESSION_CHARS = 10_000


class Expression:
    """A formula of t, validated at construction, evaluated on arrays.

    The tree is checked and compiled into a postfix program without recursion, so
    long sums and deep nesting cost time proportional to their length, never a
    `RecursionError`."""

    def __init__(self, text: str, *, field: str) -> None:
        self.text = str(text)
        self.field = field
        if len(self.text) > MAX_EXPRESSION_CHARS:
            raise InputError(f"expression of {len(self.text)} characters; at most {MAX_EXPRESSION_CHARS}",
                             field=field)
        try:
            tree = ast.parse(self.text.strip(), mode="eval")
        except SyntaxError as exc:
            raise InputError(f"syntax error in expression {shown(self.text)}: {exc.msg}", field=field) from None
        except (RecursionError, MemoryError):
            raise InputError(f"expression {shown(self.text)} is nested too deeply", field=field) from None
        self.program = self._compile(tree.body)

    def _fail(self, what: str) -> InputError:
        return InputError(f"{what} in expression {shown(self.text)}", field=self.field)

    def _compile(self, root: ast.AST) -> list[tuple[str, Any]]:
        """Postfix program: ("push", value) | ("t", None) | ("bin", op) | ("neg", None) | ("call", f)."""
        out: list[tuple[str, Any]] = []
        stack: list[tuple[ast.AST, bool]] = [(root, False)]
        while stack:
            node, expanded = stack.pop()
            if isinstance(node, ast.Constant):
                if not isinstance(node.value, (int, float)) or isinstance(node.value, bool):
                    raise self._fail("only numbers are allowed as constants")
                try:
                    out.append(("push", float(node.value)))
                except OverflowError:
                    raise self._fail(f"number {shown(node.value, 40)} is too large") from None
            elif isinstance(node, ast.Name):
                if node.id != "t" and node.id not in _CONSTS:
                    raise self._fail(f"unknown name {node.id!r} (allowed: t, pi, e and functions "
                                     f"{', '.join(_FUNCS)})")
                out.append(("t", None) if node.id == "t" else ("push", _CONSTS[node.id]))
            elif isinstance(node, ast.BinOp):
                if type(node.op) not in _BINOPS:
                    raise self._fail("operator not allowed")
                if expanded:
                    out.append(("bin", _BINOPS[type(node.op)]))
                else:
                    stack += [(node, True), (node.right, False), (node.left, False)]
            elif isinstance(node, ast.UnaryOp):
                if not isinstance(node.op, (ast.USub, ast.UAdd)):
                    raise self._fail("operator not allowed")
                if expanded:
                    if isinstance(node.op, ast.USub):
                        out.append(("neg", None))
                else:
                    stack += [(node, True), (node.operand, False)]
            elif isinstance(node, ast.Call):
                if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCS or node.keywords:
                    raise self._fail(f"function {shown(ast.unparse(node.func), 60)} is not allowed "
                                     f"(allowed: {', '.join(_FUNCS)})")
                want = 2 if node.func.id == "atan2" else 1
                if len(node.args) != want:
                    raise self._fail(f"{node.func.id} takes {want} argument(s)")
                if expanded:
                    out.append(("call", node.func.id))
                else:
                    stack += [(node, True), *((a, False) for a in reversed(node.args))]
            else:
                raise self._fail(f"{type(node).__name__} is not allowed (only arithmetic, t, pi, e and "
                                 "elementary functions)")
        return out

    def _eval(self, t: np.ndarray) -> Any:
        values: list[Any] = []
        for op, arg in self.program:
            if op == "push":
                values.append(arg)
            elif op == "t":
                values.append(t)
            elif op == "neg":
                values.append(-values.pop())
            elif op == "bin":
                b = values.pop()
                values.append(arg(values.pop(), b))
            else:
                f = _FUNCS[arg]
                if arg == "atan2":
                    b = values.pop()
                    values.append(f(values.pop(), b))
                else:
                    values.append(f(values.pop()))
        return values[0]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            out = np.broadcast_to(np.asarray(self._eval(t), dtype=float), t.shape).copy()
        bad = ~np.isfinite(out)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"expression {shown(self.text)} is not finite ({out[i]}) at t = {t.flat[i]:.6g}", field=self.field
            )
        return out


@dataclass(frozen=True)
class PathSamples:
    """The sampled path, SI units. Arrays have N rows."""

    t: np.ndarray  # s
    s: np.ndarray  # path parameter in [0, 1]
    positions: np.ndarray  # N x (number of position coordinates), m
    phi: np.ndarray | None  # N, rad (planar orientation)
    rotations: np.ndarray | None  # N x 3 x 3 (orientation: full)
    directions: np.ndarray | None  # N x 3 unit vectors (orientation: axis)

    @property
    def N(self) -> int:
        return len(self.t)


def quat_wxyz_to_matrix(q: Sequence[float], *, field: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-12:
        raise InputError("a quaternion is four numbers [w, x, y, z], not all zero", field=field)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Roll-pitch-yaw about fixed x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll)), radians."""
    return Rotation.from_euler("xyz", rpy).as_matrix()


def _circle_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = normal / np.linalg.norm(normal)
    ref = np.array([1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.array([0, 1.0, 0])
    u = ref - (ref @ nrm) * nrm
    u /= np.linalg.norm(u)
    return u, np.cross(nrm, u)


def sample_path(
    path: Mapping[str, Any],
    *,
    coordinates: Sequence[str],
    orientation: str,
    samples: int,
    time: tuple[float, float],
    angle_scale: float,
    held_rotation: np.ndarray | None,
    held_direction: np.ndarray | None,
) -> PathSamples:
    """Sample one of the path kinds (already validated by the task schema).

    `angle_scale` converts the file's angle unit to radians (phi, rpy,
    start_angle). `held_rotation` / `held_direction` are the orientation
    targets to hold when the file gives none (the initial configuration's).
    """
    t0, t1 = time
    kind = next(k for k in ("expression", "line", "circle", "waypoints", "point") if path.get(k) is not None)
    pos_coords = [c for c in coordinates if c != "phi"]
    n_pos = len(pos_coords)
    t = np.linspace(t0, t1, samples) if kind != "point" and samples > 1 else np.array([t0])
    s = (t - t0) / (t1 - t0) if t1 > t0 else np.zeros_like(t)
    N = len(t)
    values = np.zeros((N, len(coordinates)))  # in the order of `coordinates`, file units
    rotations: np.ndarray | None = None
    field = f"path.{kind}"

    def vec(v: Sequence[float], name: str, size: int) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        if a.shape != (size,):
            raise InputError(f"expected {size} values (order {list(coordinates)}), got {a.size}",
                             field=f"{field}.{name}")
        return a

    if kind == "expression":
        expr = path["expression"]
        missing = [c for c in coordinates if c not in expr]
        extra = [c for c in expr if c not in coordinates]
        if missing or extra:
            raise InputError(
                f"needs exactly one formula per coordinate {list(coordinates)}; "
                + (f"missing {missing}" if missing else f"not a coordinate: {extra}"),
                field=field,
            )
        for i, c in enumerate(coordinates):
            values[:, i] = Expression(expr[c], field=f"{field}.{c}")(t)
    elif kind == "line":
        start = vec(path["line"]["start"], "start", len(coordinates))
        end = vec(path["line"]["end"], "end", len(coordinates))
        values = start + np.outer(s, end - start)
    elif kind == "point":
        values = vec(path["point"], "point", len(coordinates))[None, :]
    elif kind == "circle":
        c = path["circle"]
        if "phi" in coordinates:
            raise InputError("a circle prescribes positions only; remove 'phi'", field="path.coordinates")
        center = np.asarray(c["center"], dtype=float)
        if center.shape not in ((2,), (3,)):
            raise InputError("center needs 2 or 3 values", field="path.circle.center")
        center3 = np.append(center, 0.0) if center.size == 2 else center
        normal = np.asarray(c.get("normal") or [0, 0, 1], dtype=float)
        if normal.shape != (3,) or np.linalg.norm(normal) == 0:
            raise InputError("normal must be a non-zero 3-vector", field="path.circle.normal")
        radius = float(c["radius"])
        if not radius > 0:
            raise InputError("radius must be positive", field="path.circle.radius")
        u, v = _circle_basis(normal)
        ang = float(c.get("start_angle", 0.0)) * angle_scale + 2 * np.pi * float(c.get("turns", 1.0)) * s
        pts = center3 + radius * (np.outer(np.cos(ang), u) + np.outer(np.sin(ang), v))
        idx = {"x": 0, "y": 1, "z": 2}
        values = pts[:, [idx[k] for k in coordinates]]
    else:  # waypoints
        wps = path["waypoints"]
        tw = np.array([float(w["t"]) for w in wps])
        if len(wps) < 2 or np.any(np.diff(tw) <= 0):
            raise InputError("needs at least two waypoints with strictly increasing t", field=field)
        if tw[0] > t0 + 1e-12 or tw[-1] < t1 - 1e-12:
            raise InputError(f"waypoints span [{tw[0]}, {tw[-1]}] but path.time is [{t0}, {t1}]", field=field)
        P = np.stack([vec(w["position"], f"waypoints[{i}].position", len(coordinates)) for i, w in enumerate(wps)])
        interp = path.get("interpolation", "linear")
        if interp == "cubic" and len(wps) >= 3:
            values = CubicSpline(tw, P, axis=0, bc_type="natural")(t)
        else:
            values = np.stack([np.interp(t, tw, P[:, j]) for j in range(P.shape[1])], axis=1)
        quats = [w.get("quaternion") for w in wps]
        if any(q is not None for q in quats):
            if orientation != "full" or any(q is None for q in quats):
                raise InputError("quaternions need orientation: full and one on every waypoint", field=field)
            Rw = Rotation.from_matrix(
                np.stack([quat_wxyz_to_matrix(q, field=f"{field}[{i}].quaternion") for i, q in enumerate(quats)])
            )
            rotations = Slerp(tw, Rw)(t).as_matrix()

    positions = values[:, [coordinates.index(c) for c in pos_coords]] if n_pos else np.zeros((N, 0))
    phi = values[:, coordinates.index("phi")] * angle_scale if "phi" in coordinates else None

    directions = None
    if orientation == "full" and rotations is None:
        if path.get("rotation") is not None:
            R = quat_wxyz_to_matrix(path["rotation"], field="path.rotation")
        elif path.get("rpy") is not None:
            rpy = np.asarray(path["rpy"], dtype=float)
            if rpy.shape != (3,):
                raise InputError("rpy needs [roll, pitch, yaw]", field="path.rpy")
            R = rpy_to_matrix(rpy * angle_scale)
        elif held_rotation is not None:
            R = held_rotation
        else:
            raise InputError("orientation: full needs rotation or rpy when initial is 'optimal'",
                             field="path.rotation")
        rotations = np.repeat(R[None], N, axis=0)
    elif orientation == "axis":
        if path.get("direction") is not None:
            d = np.asarray(path["direction"], dtype=float)
            if d.shape != (3,) or np.linalg.norm(d) == 0:
                raise InputError("direction must be a non-zero 3-vector", field="path.direction")
        elif held_direction is not None:
            d = held_direction
        else:
            raise InputError("orientation: axis needs direction when initial is 'optimal'", field="path.direction")
        directions = np.repeat((d / np.linalg.norm(d))[None], N, axis=0)
    return PathSamples(t=t, s=s, positions=positions, phi=phi, rotations=rotations, directions=directions)
