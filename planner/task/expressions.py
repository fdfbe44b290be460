"""Formulas of t in task files, evaluated safely (no `eval`).

Expressions are parsed with `ast` and evaluated by a small interpreter over
numpy arrays: numbers, t, pi, e, + - * / **, unary minus, and the functions
sin cos tan sqrt exp log atan2 abs. Anything else (attribute access, calls of
other names, subscripts, comprehensions, imports) is rejected before anything
runs.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from typing import Any

import numpy as np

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
